"""Inference time of candidate architectures, tract against onnxruntime, before training any.

Timing does not depend on the weights: each candidate is built with random weights (fixed
seed), exported exactly as `export.py` exports the shipped networks, given a sidecar, and timed
by the scorer's own `infer_bench` (tract, through `sono_scorer::Model::load`) and by
`daemon/scorer/bench/ort_bench.py` (onnxruntime), single thread, in alternation, `--rounds`
times. Prints min and median per candidate and the tract / onnxruntime ratio by min.

    cargo build --release --workspace --examples
    .venv-train/bin/python models/usqnet/arch_speed.py --ort-python /work/venv-scorer/bin/python

Needs torch (the training venv) and, for `--ort-python`, an interpreter with onnxruntime.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import subprocess
import tempfile

import torch

from export import export
from model import USQNet, parameter_count

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

# name -> USQNet keyword arguments
CANDIDATES = {
    "shipped MS+BP w20": dict(width=20, multiscale=True),
    "shipped BP w16": dict(width=16, multiscale=False),
    "MS+BP w16": dict(width=16, multiscale=True),
    "MS+BP w24": dict(width=24, multiscale=True),
    "MS+BP w32": dict(width=32, multiscale=True),
    "MS+BP w20 patch stem": dict(width=20, multiscale=True, stem="patch"),
    "MS+BP w32 patch stem": dict(width=32, multiscale=True, stem="patch"),
    "MS+BP w32 patch stem, stages 1-1-1": dict(
        width=32, multiscale=True, stem="patch", stages=(1, 1, 1)
    ),
}

LINE = re.compile(r"min\s+([0-9.]+)\s+p10\s+[0-9.]+\s+median\s+([0-9.]+)")


def timing(output: str, label: str) -> tuple[float, float]:
    for line in output.splitlines():
        if line.startswith(label):
            m = LINE.search(line)
            if m:
                return float(m.group(1)), float(m.group(2))
    raise RuntimeError(f"no {label!r} line in:\n{output}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--ort-python", default="python3", help="an interpreter with onnxruntime")
    ap.add_argument("--bench", default=os.path.join(ROOT, "target/release/examples/infer_bench"))
    ap.add_argument("--iters", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", nargs="*", help="candidate names (default: all)")
    args = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, kwargs in CANDIDATES.items():
            if args.only and name not in args.only:
                continue
            net = USQNet(reduce_to=32, **{"stages": (2, 2, 2), **kwargs}).eval()
            path = os.path.join(tmp, "candidate.onnx")
            export(net, path)
            with open(path, "rb") as fh:
                digest = hashlib.sha256(fh.read()).hexdigest()
            sidecar = {
                "name": "candidate", "input_name": "frame", "output_name": "logits",
                "input_width": 128, "input_height": 128, "resize": "area", "mean": 0.187,
                "std": 0.247, "classes": 5, "sha256": digest, "trained_on": "untrained",
                "accuracy": 0.0,
            }
            with open(os.path.join(tmp, "candidate.json"), "w") as fh:
                json.dump(sidecar, fh)
            missing = os.path.join(tmp, "no-reference.json")
            tract, ort = [], []
            for _ in range(args.rounds):
                out = subprocess.run(
                    [args.bench, "--model", path, "--reference", missing, "--iters",
                     str(args.iters)], capture_output=True, text=True, check=True).stdout
                tract.append(timing(out, "tract inference, 1 thread"))
                out = subprocess.run(
                    [args.ort_python, os.path.join(ROOT, "daemon/scorer/bench/ort_bench.py"),
                     "--model", path, "--reference", missing, "--iters", str(args.iters)],
                    capture_output=True, text=True, check=True).stdout
                ort.append(timing(out, "onnxruntime inference, 1 thread"))
            t_min, o_min = min(t[0] for t in tract), min(o[0] for o in ort)
            t_med, o_med = min(t[1] for t in tract), min(o[1] for o in ort)
            rows.append((name, parameter_count(net), t_min, t_med, o_min, o_med, t_min / o_min))
            print(f"{name}: tract {t_min:.3f}/{t_med:.3f} ms, ort {o_min:.3f}/{o_med:.3f} ms, "
                  f"{t_min / o_min:.2f}x", flush=True)
    print("\n| candidate | parameters | tract min | tract median | ort min | ort median | ratio (min) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, n, tm, td, om, od, r in rows:
        print(f"| {name} | {n} | {tm:.3f} ms | {td:.3f} ms | {om:.3f} ms | {od:.3f} ms | {r:.2f}x |")


if __name__ == "__main__":
    main()
