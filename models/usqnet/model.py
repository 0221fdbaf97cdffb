"""USQNet: the paper's ultrasound image-quality network (ResNet + multi-scale + bilinear pooling).

Architecture (Raina et al., "Expert's ultrasound image quality metric"):

- ResNet stem (7x7/2 conv, BN, ReLU, 3x3/2 max-pool), then bottleneck stages
  (1x1 reduce -> 3x3 stage -> 1x1 expand x4, identity or projection shortcut).
- In the multi-scale variant (MS) the 3x3 conv of every bottleneck is the paper's multi-scale
  block (Res2Net-style): the feature volume is split into 4 equal groups X1..X4 and
      Y1 = X1,  Y2 = C1(X2),  Y3 = C2(Y2 + X3),  Y4 = C3(Y3 + X4)
  with 3x3 convs C_i (each with BN + ReLU); the outputs are concatenated. In the first block of a
  stage that changes resolution or width there is no Y_{i-1} of matching meaning yet, so (as in
  Res2Net's "stage" blocks) Y_i = C_i(X_i) with the stride and Y1 = AvgPool3x3(X1).
- The plain variant ("ResNet + BP", the paper's baseline) keeps a 3x3 conv + BN + ReLU there.
- A 1x1 conv (+ BN + ReLU) reduces the last stage to N' channels; bilinear pooling over the M
  spatial positions, B = X X^T / M + eps I (N' x N'), signed square root, L2 normalisation,
  flatten, and a linear layer to 5 logits (quality classes 1..5). The unit-norm features are
  multiplied by the fixed factor N' (so their entries are O(1) and the head trains at lr 0.005).
  (The paper writes 1/N'; any constant factor cancels in the L2 normalisation, except for the
  relative weight of eps, so we average over positions to keep eps meaningful at any size.)

Width and depth are constructor parameters: `usqnet_resnet50()` is the paper-sized network
(stages [3, 4, 6, 3], width 64: 16 bottleneck blocks), `usqnet_small()` the variant we ship.
"""

from __future__ import annotations

import torch
from torch import nn


def conv_bn_relu(
    cin: int, cout: int, k: int, stride: int = 1, padding: int | None = None
) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2 if padding is None else padding,
                  bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class MultiScale(nn.Module):
    """The paper's multi-scale block in place of a bottleneck's 3x3 conv (scale = 4 splits)."""

    def __init__(self, channels: int, stride: int = 1, stage: bool = False, scale: int = 4):
        super().__init__()
        if channels % scale != 0:
            raise ValueError(f"{channels} channels do not split into {scale} equal groups")
        self.scale = scale
        self.stage = stage or stride != 1
        w = channels // scale
        self.split = w
        self.convs = nn.ModuleList(conv_bn_relu(w, w, 3, stride) for _ in range(scale - 1))
        self.pool = nn.AvgPool2d(3, stride=stride, padding=1) if self.stage else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Static slices (not torch.chunk), so that the exported graph has no shape arithmetic.
        xs = [x[:, i * self.split : (i + 1) * self.split] for i in range(self.scale)]
        ys = [self.pool(xs[0])]
        y = None
        for i, conv in enumerate(self.convs, start=1):
            inp = xs[i] if (self.stage or y is None) else xs[i] + y
            y = conv(inp)
            ys.append(y)
        return torch.cat(ys, dim=1)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, mid: int, stride: int, multiscale: bool, first: bool):
        super().__init__()
        cout = mid * self.expansion
        self.reduce = conv_bn_relu(cin, mid, 1)
        if multiscale:
            self.middle = MultiScale(mid, stride=stride, stage=first)
        else:
            self.middle = conv_bn_relu(mid, mid, 3, stride)
        self.expand = nn.Sequential(nn.Conv2d(mid, cout, 1, bias=False), nn.BatchNorm2d(cout))
        nn.init.zeros_(self.expand[1].weight)  # each block starts as the identity: stabler SGD
        if stride != 1 or cin != cout:
            self.shortcut = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.BatchNorm2d(cout)
            )
        else:
            self.shortcut = nn.Identity()
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.relu(self.expand(self.middle(self.reduce(x))) + self.shortcut(x))


class BilinearPool(nn.Module):
    """B = X X^T / M + eps I over the M positions, signed sqrt, L2 normalisation, flatten."""

    def __init__(self, channels: int, eps: float = 1e-5, scale: float | None = None):
        super().__init__()
        self.eps = eps
        self.scale = scale
        # A constant, not a parameter (and not in the state dict): exports as a plain tensor.
        self.register_buffer("eye", torch.eye(channels), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Python ints, so that a traced export has static shapes (no Shape/Gather ops).
        n, c, h, w = (int(v) for v in x.shape)
        m = h * w
        f = x.reshape(n, c, m)
        b = torch.bmm(f, f.transpose(1, 2)) / m
        b = b + self.eps * self.eye
        # Signed square root; the small offset keeps the gradient finite at 0.
        b = torch.sign(b) * torch.sqrt(torch.abs(b) + 1e-10)
        b = b.reshape(n, c * c)
        b = b / torch.sqrt(torch.sum(b * b, dim=1, keepdim=True) + 1e-12)
        # Unit-norm features have entries of about 1/c: scaled by c (= sqrt of the feature
        # count) they are O(1), so the linear head learns at the paper's lr of 0.005. A fixed
        # factor, equivalent to re-parametrising the head; the features stay on a sphere.
        return b * self.scale if self.scale is not None else b


class USQNet(nn.Module):
    """ResNet bottleneck stages (+ optional multi-scale blocks), 1x1 reduction, bilinear pooling,
    linear head to `classes` logits. Input [N, in_channels, H, W]."""

    def __init__(
        self,
        stages: tuple[int, ...] = (2, 2, 2),
        width: int = 16,
        multiscale: bool = True,
        reduce_to: int = 32,
        in_channels: int = 1,
        classes: int = 5,
        stem: str = "resnet",
    ):
        super().__init__()
        self.config = dict(
            stages=list(stages), width=width, multiscale=multiscale, reduce_to=reduce_to,
            in_channels=in_channels, classes=classes,
        )
        if stem == "resnet":
            # ResNet's: 7x7/2 conv, BN, ReLU, 3x3/2 max-pool (what every shipped file has).
            self.stem = nn.Sequential(
                conv_bn_relu(in_channels, width, 7, stride=2),
                nn.MaxPool2d(3, stride=2, padding=1),
            )
        elif stem == "patch":
            # A 4x4/4 "patchify" conv, BN, ReLU: the same /4 resolution at a fraction of the
            # cost (explored for inference speed in arch_speed.py; not trained).
            self.config["stem"] = stem
            self.stem = conv_bn_relu(in_channels, width, 4, stride=4, padding=0)
        else:
            raise ValueError(f"unknown stem {stem!r} (resnet or patch)")
        blocks = []
        cin = width
        for s, depth in enumerate(stages):
            mid = width * 2**s
            for b in range(depth):
                stride = 2 if (b == 0 and s > 0) else 1
                blocks.append(Bottleneck(cin, mid, stride, multiscale, first=(b == 0)))
                cin = mid * Bottleneck.expansion
        self.body = nn.Sequential(*blocks)
        self.reduce = conv_bn_relu(cin, reduce_to, 1)
        self.pool = BilinearPool(reduce_to, scale=float(reduce_to))
        self.head = nn.Linear(reduce_to * reduce_to, classes)
        for mod in self.modules():
            if isinstance(mod, nn.Conv2d):
                nn.init.kaiming_normal_(mod.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.pool(self.reduce(self.body(self.stem(x)))))


# The shipped size: 128 x 128 input, 3 stages, N' = 32 (trains on 2 CPU cores); width 16 as
# shipped for BP. MS + BP ships at width 20 (`train.py --width 20`), BP's parameter count.
SMALL = dict(stages=(2, 2, 2), width=16, reduce_to=32)


def usqnet_small(multiscale: bool = True) -> USQNet:
    """The shipped size (width 16) of MS + BP, or with `multiscale=False` the shipped "ResNet +
    BP" ablation; the shipped MS + BP is `USQNet(multiscale=True, **{**SMALL, "width": 20})`."""
    return USQNet(multiscale=multiscale, **SMALL)


def usqnet_resnet50(multiscale: bool = True, reduce_to: int = 256) -> USQNet:
    """The paper-sized network: ResNet50 stages [3, 4, 6, 3], width 64 (2048 channels out)."""
    return USQNet(stages=(3, 4, 6, 3), width=64, multiscale=multiscale, reduce_to=reduce_to)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
