"""Where the scorer's quality peaks, against where q* peaks, on the paper's phantoms: through each
phantom's optimum (x*, y*, f*), along force (10-20 N), x and y (+-12 mm) with the other two
held, the mean q of the shipped ONNX files (and of any checkpoints given) over several render
seeds per point, beside the true q*. A scan can return the best pose only as well as the
scorer's own peak matches the true one: this measures that bias, which no amount of Bayesian
optimisation removes (the position and force accuracies of Table II).

    .venv-train/bin/python models/usqnet/peak_bias.py [--hil target/release/sono-hil]
        [--seeds 8] [--checkpoint NAME=/work/data/usqnet-runs5/ms.pt ...]

The peak of a curve is the vertex of a parabola fitted to its 5 grid points around the grid
maximum (the grid maximum itself where that parabola opens upward); the q* row shows what that
estimate makes of the true curve.
"""

import argparse
import json
import os
import subprocess
import tempfile

import numpy as np
import onnxruntime as ort
import torch
from PIL import Image

from data import area_resize
from model import USQNet

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def quality(probs: np.ndarray) -> float:
    return float((probs @ np.arange(1, 6) - 1) / 4)


def peak(forces: np.ndarray, values: list) -> float:
    v = np.asarray(values)
    i = int(np.argmax(v))
    lo, hi = max(0, i - 2), min(len(v), i + 3)
    a, b, _ = np.polyfit(forces[lo:hi], v[lo:hi], 2)
    return float(-b / (2 * a)) if a < 0 else float(forces[i])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--hil", default=os.path.join(ROOT, "target", "release", "sono-hil"))
    ap.add_argument("--seeds", type=int, default=8, help="render seeds per force")
    ap.add_argument("--checkpoint", action="append", default=[],
                    help="NAME=PATH of a train.py checkpoint to score as well (repeatable)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    c = json.load(open(os.path.join(ROOT, "models", "usqnet.json")))
    scorers = {}
    for n in ("usqnet", "usqnet-bp"):
        s = ort.InferenceSession(os.path.join(ROOT, "models", f"{n}.onnx"))

        def run(frame, s=s):
            x = ((frame / 255 - c["mean"]) / c["std"]).astype(np.float32)[None, None]
            logits = s.run([c["output_name"]], {c["input_name"]: x})[0][0]
            p = np.exp(logits - logits.max())
            return quality(p / p.sum())

        scorers[n] = run
    for spec in args.checkpoint:
        name, path = spec.split("=", 1)
        ck = torch.load(path, map_location="cpu", weights_only=False)
        net = USQNet(**ck["config"])
        net.load_state_dict(ck["state"])
        net.eval()

        def run(frame, net=net, m=ck["mean"], sd=ck["std"]):
            x = torch.from_numpy(((frame / 255 - m) / sd).astype(np.float32)[None, None])
            with torch.no_grad():
                return quality(torch.softmax(net(x), 1)[0].numpy())

        scorers[name] = run
    png = os.path.join(tempfile.mkdtemp(), "frame.png")
    print("| phantom | axis | true peak | scorer | peak of mean q | peak - true | accuracy at that peak |")
    print("|---|---|---|---|---|---|---|")
    details = []
    for ph in ("P0", "P1", "P2"):
        toml = os.path.join(ROOT, "hil-tests", "phantoms", f"{ph}.toml")
        t = json.loads(subprocess.check_output([args.hil, "truth", "--phantom", toml, "--json"]))
        axes = {
            "force_n": np.arange(10.0, 20.01, 0.5),
            "x_m": t["x_m"] + np.arange(-0.012, 0.01201, 0.0015),
            "y_m": t["y_m"] + np.arange(-0.012, 0.01201, 0.0015),
        }
        for axis, grid in axes.items():
            curves = {k: [] for k in ["q*", *scorers]}
            for v in grid:
                pose = {"x_m": t["x_m"], "y_m": t["y_m"], "force_n": t["force_n"], axis: v}
                acc = {k: [] for k in curves}
                for seed in range(args.seeds):
                    out = subprocess.check_output(
                        [args.hil, "render", "--phantom", toml, "--x", str(pose["x_m"]),
                         "--y", str(pose["y_m"]), "--force", str(pose["force_n"]),
                         "--seed", str(100 + seed), "--out", png]).decode()
                    acc["q*"].append(float(out.split("q* = ")[1].split(",")[0]))
                    frame = area_resize(np.asarray(Image.open(png).convert("L")),
                                        c["input_width"], c["input_height"])
                    for k, run in scorers.items():
                        acc[k].append(run(frame))
                for k in curves:
                    curves[k].append(float(np.mean(acc[k])))
            for k, v in curves.items():
                p = peak(grid, v)
                err = p - t[axis]
                if axis == "force_n":
                    cells = f"{t[axis]:.2f} N | {k} | {p:.2f} N | {err:+.2f} N | " \
                            f"{100 * (1 - abs(err) / t[axis]):.1f} % (force)"
                else:
                    cells = f"{1000 * t[axis]:.1f} mm | {k} | {1000 * p:.1f} mm | " \
                            f"{1000 * err:+.1f} mm | {100 * (1 - abs(err) / 0.15):.2f} % (position, this axis)"
                print(f"| {ph} | {axis} | {cells} |", flush=True)
            details.append((ph, axis, grid, curves))
    print()
    for ph, axis, grid, curves in details:
        print(f"{ph}, mean q along {axis}:", " ".join(f"{g:.4g}" for g in grid))
        for k, v in curves.items():
            print(f"  {k:10s} " + " ".join(f"{x:.3f}" for x in v))

if __name__ == "__main__":
    main()
