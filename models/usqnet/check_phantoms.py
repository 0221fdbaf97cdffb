"""Scores the shipped ONNX files on the paper's phantoms P0-P2 (not in the training data): 40
frames each (half near the optimum, half uniform over the region and 8-20 N), rendered by
`sono-hil render`, and prints Spearman(q, q*), mean |q - q*| and 5-class accuracy.

    .venv-train/bin/python models/usqnet/check_phantoms.py [/work/target-hil/release/sono-hil]
"""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import onnxruntime as ort
from PIL import Image

from data import area_resize
from train import spearman

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def main():
    hil = sys.argv[1] if len(sys.argv) > 1 else "/work/target-hil/release/sono-hil"
    c = json.load(open(os.path.join(ROOT, "models", "usqnet.json")))
    sess = {n: ort.InferenceSession(os.path.join(ROOT, "models", f"{n}.onnx"))
            for n in ("usqnet", "usqnet-bp")}
    rng = np.random.default_rng(7)
    png = os.path.join(tempfile.mkdtemp(), "frame.png")
    for ph in ("P0", "P1", "P2"):
        toml = os.path.join(ROOT, "hil-tests", "phantoms", f"{ph}.toml")
        t = json.loads(subprocess.check_output([hil, "truth", "--phantom", toml, "--json"]))
        qs, qh, hits = [], {k: [] for k in sess}, {k: 0 for k in sess}
        for i in range(40):
            if i % 2:
                x, y, f = rng.uniform(0, 0.15), rng.uniform(0, 0.15), rng.uniform(8, 20)
            else:
                x = np.clip(t["x_m"] + 0.015 * rng.normal(), 0, 0.15)
                y = np.clip(t["y_m"] + 0.015 * rng.normal(), 0, 0.15)
                f = np.clip(t["force_n"] + 3 * rng.normal(), 8, 20)
            out = subprocess.check_output(
                [hil, "render", "--phantom", toml, "--x", str(x), "--y", str(y), "--force", str(f),
                 "--seed", str(i), "--out", png]).decode()
            q = float(out.split("q* = ")[1].split(",")[0])
            qs.append(q)
            p = area_resize(np.asarray(Image.open(png).convert("L")), c["input_width"], c["input_height"])
            xin = ((p / 255 - c["mean"]) / c["std"]).astype(np.float32)[None, None]
            for k, s in sess.items():
                logits = s.run([c["output_name"]], {c["input_name"]: xin})[0][0]
                pr = np.exp(logits - logits.max())
                pr /= pr.sum()
                qh[k].append(float((pr @ np.arange(1, 6) - 1) / 4))
                hits[k] += int(np.argmax(pr) + 1 == 1 + round(4 * q))
        for k in sess:
            v = np.array(qh[k])
            print(f"{ph} {k}: spearman {spearman(v, np.array(qs)):.3f}, "
                  f"mean |q - q*| {np.abs(v - np.array(qs)).mean():.3f}, accuracy {hits[k] / 40:.3f}")


if __name__ == "__main__":
    main()
