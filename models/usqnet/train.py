"""Trains the MS + BP network and the BP ablation on a `sono-hil dataset` directory and writes
their held-out metrics (the paper's Table I).

    .venv-train/bin/python models/usqnet/train.py --data /work/data/train --out /work/data/usqnet-runs

Per variant: 90:10 split by phantom variant (seed 0), categorical cross-entropy, SGD
(lr 0.005, momentum 0.9, weight decay 0.0005, as in the paper) with a cosine schedule, batch 32,
horizontal flips, fixed seeds, 2 threads. Writes <out>/<variant>.pt (weights, config, mean,
std) and models/usqnet/results/<variant>.json (per-class precision and recall, accuracy,
within-one accuracy, Spearman of q = (sum k p_k - 1) / 4 with q*, confusion matrix).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import time

import numpy as np
import torch
import torch.nn.functional as F

from data import load_dataset, split_by_variant
from model import USQNet, SMALL, parameter_count

HERE = os.path.dirname(os.path.abspath(__file__))


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    def ranks(v):
        order = np.argsort(v, kind="mergesort")
        r = np.empty(len(v))
        r[order] = np.arange(len(v))
        # average ranks of ties
        vals, inv, counts = np.unique(v, return_inverse=True, return_counts=True)
        sums = np.zeros(len(vals))
        np.add.at(sums, inv, r)
        return (sums / counts)[inv]

    ra, rb = ranks(a), ranks(b)
    return float(np.corrcoef(ra, rb)[0, 1])


@torch.no_grad()
def predict(net, x: torch.Tensor, batch: int = 100) -> np.ndarray:
    net.eval()
    out = [F.softmax(net(x[i : i + batch]), dim=1) for i in range(0, len(x), batch)]
    return torch.cat(out).numpy()


def metrics(probs: np.ndarray, labels: np.ndarray, q_true: np.ndarray) -> dict:
    pred = probs.argmax(1)
    k = probs.shape[1]
    conf = np.zeros((k, k), dtype=int)  # rows: true class, columns: predicted
    for t, p in zip(labels, pred):
        conf[t, p] += 1
    per_class = []
    for c in range(k):
        tp = conf[c, c]
        per_class.append(
            dict(
                quality=c + 1,
                precision=float(tp / max(1, conf[:, c].sum())),
                recall=float(tp / max(1, conf[c, :].sum())),
                support=int(conf[c, :].sum()),
            )
        )
    q_hat = (probs @ np.arange(1, k + 1) - 1.0) / (k - 1)
    return dict(
        accuracy=float((pred == labels).mean()),
        within_one=float((np.abs(pred - labels) <= 1).mean()),
        spearman_q=spearman(q_hat, q_true),
        mae_q=float(np.abs(q_hat - q_true).mean()),
        per_class=per_class,
        confusion=conf.tolist(),
        n=int(len(labels)),
    )


def ordinal_targets(q_true: torch.Tensor, k: int = 5) -> torch.Tensor:
    """Soft class targets from q*: the class centres are (c - 1) / (k - 1), and q* between two
    centres splits its weight between them linearly. Their argmax is the hard label
    1 + round(4 q*), and their mean class is exactly 1 + 4 q*, so a network trained on them by
    cross-entropy has q = (sum c p_c - 1) / 4 = q* as its target: it ranks frames within a class
    (the hard labels teach it that a q* = 0.88 frame and a q* = 1.0 frame are the same)."""
    pos = q_true.clamp(0.0, 1.0) * (k - 1)
    lo = pos.floor().clamp(max=k - 2).long()
    frac = (pos - lo).float()
    t = torch.zeros(len(q_true), k)
    t.scatter_(1, lo[:, None], (1.0 - frac)[:, None])
    t.scatter_add_(1, (lo + 1)[:, None], frac[:, None])
    return t


CLASS_POS = torch.arange(1, 6, dtype=torch.float32)


def train_one(name, multiscale, data, args, log):
    x_tr, y_tr, q_tr, x_te, y_te, q_te, mean, std = data
    t_tr = ordinal_targets(q_tr) if args.soft_labels else None
    seed_everything(args.seed)
    net = USQNet(multiscale=multiscale, **{**SMALL, "width": args.width})
    if args.resume:
        # A warm restart (SGDR): the weights of an earlier run, a fresh cosine cycle.
        ckpt = torch.load(os.path.join(args.resume, f"{name}.pt"), map_location="cpu",
                          weights_only=False)
        net.load_state_dict(ckpt["state"])
        log(f"[{name}] resumed from {args.resume}/{name}.pt "
            f"({ckpt['metrics']['epochs']} epochs, held-out acc {ckpt['metrics']['accuracy']:.4f})")
    earlier_epochs = ckpt["metrics"].get("epochs_total", ckpt["metrics"]["epochs"]) if args.resume else 0
    n_params = parameter_count(net)
    opt = torch.optim.SGD(net.parameters(), lr=args.lr, momentum=0.9, weight_decay=5e-4)
    steps_per_epoch = (len(x_tr) + args.batch - 1) // args.batch
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=args.epochs * steps_per_epoch)
    gen = torch.Generator().manual_seed(args.seed)
    log(f"[{name}] {n_params} parameters, {len(x_tr)} train / {len(x_te)} held-out frames")
    t0 = time.time()
    for epoch in range(args.epochs):
        net.train()
        perm = torch.randperm(len(x_tr), generator=gen)
        total, correct, seen = 0.0, 0, 0
        for i in range(0, len(perm), args.batch):
            idx = perm[i : i + args.batch]
            xb, yb = x_tr[idx], y_tr[idx]
            target = t_tr[idx] if t_tr is not None else yb
            flip = torch.rand(len(idx), generator=gen) < 0.5
            xb = torch.where(flip[:, None, None, None], xb.flip(3), xb)
            logits = net(xb)
            loss = F.cross_entropy(logits, target)
            if args.q_weight > 0:
                # The score the scorer publishes, q = (sum c p_c - 1) / 4, regressed on q*
                # directly: cross-entropy fits the shape of p, this its mean, which is what
                # the planner's optimum (and so the returned pose) depends on.
                q_pred = (F.softmax(logits, dim=1) @ CLASS_POS - 1.0) / 4.0
                loss = loss + args.q_weight * F.mse_loss(q_pred, q_tr[idx].float())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
            correct += (logits.argmax(1) == yb).sum().item()
            seen += len(idx)
        m = metrics(predict(net, x_te), y_te.numpy(), q_te)
        log(
            f"[{name}] epoch {epoch + 1}/{args.epochs}: loss {total / seen:.4f}, "
            f"train acc {correct / seen:.4f}, held-out acc {m['accuracy']:.4f}, "
            f"within one {m['within_one']:.4f}, spearman {m['spearman_q']:.4f} "
            f"({time.time() - t0:.0f} s)"
        )
    wall = time.time() - t0
    final = metrics(predict(net, x_te), y_te.numpy(), q_te)
    final.update(
        name=name, multiscale=multiscale, parameters=n_params, epochs=args.epochs,
        resumed_from=args.resume, epochs_total=earlier_epochs + args.epochs,
        batch=args.batch, lr=args.lr, soft_labels=args.soft_labels, q_weight=args.q_weight, train_frames=int(len(x_tr)), wall_s=round(wall, 1), config=net.config,
    )
    os.makedirs(args.out, exist_ok=True)
    torch.save(
        dict(state=net.state_dict(), config=net.config, mean=mean, std=std, metrics=final),
        os.path.join(args.out, f"{name}.pt"),
    )
    return final


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", default="/work/data/train")
    ap.add_argument("--out", default="/work/data/usqnet-runs", help="checkpoints (outside the repo)")
    ap.add_argument("--results", default=os.path.join(HERE, "results"))
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=0.005)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variants", default="ms,bp", help="which to train: ms (MS + BP), bp")
    ap.add_argument("--width", type=int, default=SMALL["width"],
                    help="channels of the stem (the stages widen from it); the shipped size is "
                         "16, and MS + BP at 20 has BP-at-16's parameter count (a multiple of 4: "
                         "the multi-scale block splits into 4 groups)")
    ap.add_argument("--extra-train", action="append", default=[],
                    help="another `sono-hil dataset` directory (other seed, other phantoms) "
                         "added to the training split only; the held-out split and the "
                         "normalisation stay those of --data (repeatable)")
    ap.add_argument("--soft-labels", action="store_true",
                    help="cross-entropy against ordinal soft targets from q* (see "
                         "ordinal_targets) instead of the hard label 1 + round(4 q*)")
    ap.add_argument("--q-weight", type=float, default=0.0,
                    help="add this times the mean squared error of q against q* to the loss "
                         "(0: cross-entropy alone, the paper's)")
    ap.add_argument("--resume", default=None,
                    help="a --out directory of an earlier run: start from its weights")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    os.makedirs(args.results, exist_ok=True)
    logf = open(os.path.join(args.results, "train-log.txt"), "a")

    def log(msg):
        print(msg, flush=True)
        logf.write(msg + "\n")
        logf.flush()

    t0 = time.time()
    x, labels, q, variants, _ = load_dataset(args.data)
    tr, te = split_by_variant(variants, 0.1, seed=0)
    mean = round(float(x[tr].mean()), 3)
    std = round(float(x[tr].std()), 3)
    log(f"data {args.data}: {len(x)} frames, {len(np.unique(variants))} variants, "
        f"mean {mean}, std {std}, loaded in {time.time() - t0:.0f} s; args {vars(args)}")
    xt = torch.from_numpy((x - mean) / std).unsqueeze(1)
    x_tr, y_tr, q_tr = xt[tr], torch.from_numpy(labels[tr]), torch.from_numpy(q[tr])
    for extra in args.extra_train:
        t1 = time.time()
        xe, le, qe, ve, _ = load_dataset(extra)
        x_tr = torch.cat([x_tr, torch.from_numpy((xe - mean) / std).unsqueeze(1)])
        y_tr = torch.cat([y_tr, torch.from_numpy(le)])
        q_tr = torch.cat([q_tr, torch.from_numpy(qe)])
        log(f"extra training data {extra}: {len(xe)} frames, {len(np.unique(ve))} variants, "
            f"loaded in {time.time() - t1:.0f} s")
        del xe
    data = (x_tr, y_tr, q_tr, xt[te], torch.from_numpy(labels[te]), q[te], mean, std)
    for name in args.variants.split(","):
        res = train_one(name, name == "ms", data, args, log)
        res.update(mean=mean, std=std, data=args.data, extra_train=args.extra_train,
                   train_frames=int(len(data[0])),
                   heldout_frames=int(len(te)))
        with open(os.path.join(args.results, f"{name}.json"), "w") as fh:
            json.dump(res, fh, indent=1)
        log(f"[{name}] held-out: accuracy {res['accuracy']:.4f}, within one "
            f"{res['within_one']:.4f}, spearman {res['spearman_q']:.4f}, wall {res['wall_s']} s")
        for c in res["per_class"]:
            log(f"[{name}]   quality {c['quality']}: precision {c['precision']:.3f}, "
                f"recall {c['recall']:.3f} (n = {c['support']})")
    log(f"total wall time {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
