"""Exports the trained networks to ONNX with their preprocessing contract and reference data.

    .venv-train/bin/python models/usqnet/export.py --runs /work/data/usqnet-runs --data /work/data/train

Writes, under models/:
- usqnet.onnx (MS + BP) and usqnet-bp.onnx (the "ResNet + BP" ablation): input "frame"
  [1, 1, 128, 128] f32, output "logits" [1, 5], opset 17 (TorchScript exporter, dynamo=False);
- usqnet.json / usqnet-bp.json: the preprocessing contract the Rust scorer reads;
- usqnet-reference.json: 4 held-out inputs (already preprocessed) and the PyTorch logits of
  both networks, plus usqnet-reference/*.png, the raw frames they came from (to test the Rust
  preprocessing end to end).
Then checks the ONNX files with onnx.checker and onnxruntime against PyTorch.
"""

from __future__ import annotations

import argparse
import hashlib
import warnings
import json
import os
import shutil

import numpy as np
import onnx
import onnxruntime as ort
import torch

from data import load_dataset, split_by_variant
from model import USQNet

HERE = os.path.dirname(os.path.abspath(__file__))
MODELS = os.path.dirname(HERE)
W = H = 128


def f32_list(a: np.ndarray) -> list[float]:
    """Shortest decimal that round-trips each value as f32 (compact JSON, exact for Rust f32)."""
    return [float(np.format_float_positional(v, unique=True)) for v in a.astype(np.float32).ravel()]


def load(runs: str, name: str) -> tuple[USQNet, dict]:
    ckpt = torch.load(os.path.join(runs, f"{name}.pt"), map_location="cpu", weights_only=False)
    cfg = dict(ckpt["config"])
    cfg["stages"] = tuple(cfg["stages"])
    net = USQNet(**cfg)
    net.load_state_dict(ckpt["state"])
    return net.eval(), ckpt


def export(net: USQNet, path: str) -> None:
    dummy = torch.zeros(1, 1, H, W)
    # The shapes are static on purpose (the pooling reads them as Python ints): silence the
    # tracer's and the legacy exporter's notices about it.
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    torch.onnx.export(
        net, (dummy,), path, input_names=["frame"], output_names=["logits"],
        opset_version=17, dynamo=False, do_constant_folding=True,
    )
    onnx.checker.check_model(onnx.load(path))


def sha256(path: str) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", default="/work/data/usqnet-runs")
    ap.add_argument("--data", default="/work/data/train")
    ap.add_argument("--models", default=MODELS, help="where the ONNX and JSON files go")
    ap.add_argument("--trained-on", default="sono-hil dataset --n 4000 --seed 1")
    args = ap.parse_args()
    torch.set_num_threads(2)
    models = args.models

    x, labels, q, variants, files = load_dataset(args.data, W, H)
    _, te = split_by_variant(variants, 0.1, seed=0)
    # Four held-out frames of different qualities (classes 1, 3, 4, 5: class 1 is often blank).
    picks = []
    for c in (0, 2, 3, 4):
        picks.append(int(te[np.flatnonzero(labels[te] == c)[0]]))

    ref = {"inputs": None, "logits": {}, "files": [], "labels": [int(labels[i]) + 1 for i in picks],
           "q_true": [float(q[i]) for i in picks]}
    ref_dir = os.path.join(models, "usqnet-reference")
    os.makedirs(ref_dir, exist_ok=True)
    for k, i in enumerate(picks):
        dst = f"ref-{k}.png"
        shutil.copyfile(os.path.join(args.data, files[i]), os.path.join(ref_dir, dst))
        ref["files"].append(f"usqnet-reference/{dst}")

    for name, stem in (("ms", "usqnet"), ("bp", "usqnet-bp")):
        net, ckpt = load(args.runs, name)
        mean, std = ckpt["mean"], ckpt["std"]
        inputs = torch.from_numpy(((x[picks] - mean) / std).astype(np.float32)).unsqueeze(1)
        if ref["inputs"] is None:
            ref["mean"], ref["std"] = mean, std
            ref["inputs"] = [f32_list(inputs[k, 0].numpy()) for k in range(len(picks))]
        else:
            assert (mean, std) == (ref["mean"], ref["std"]), "both networks share one contract"
        # Logits of the exactly-f32 inputs the JSON holds.
        exact = torch.tensor(ref["inputs"], dtype=torch.float32).reshape(-1, 1, H, W)
        with torch.no_grad():
            torch_logits = net(exact).numpy()
        onnx_path = os.path.join(models, f"{stem}.onnx")
        export(net, onnx_path)
        sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
        ort_logits = np.concatenate(
            [sess.run(["logits"], {"frame": exact[k : k + 1].numpy()})[0] for k in range(len(picks))]
        )
        ref_diff = float(np.abs(ort_logits - torch_logits).max())
        # And on 100 more held-out frames.
        more = torch.from_numpy(((x[te[:100]] - mean) / std).astype(np.float32)).unsqueeze(1)
        with torch.no_grad():
            t_more = net(more).numpy()
        o_more = np.concatenate(
            [sess.run(["logits"], {"frame": more[k : k + 1].numpy()})[0] for k in range(len(more))]
        )
        more_diff = float(np.abs(o_more - t_more).max())
        ref["logits"][stem] = [[float(v) for v in row] for row in torch_logits]
        acc = ckpt["metrics"]["accuracy"]
        contract = {
            "name": stem,
            "input_name": "frame",
            "output_name": "logits",
            "input_width": W,
            "input_height": H,
            "resize": "area",
            "mean": mean,
            "std": std,
            "classes": 5,
            "sha256": sha256(onnx_path),
            "trained_on": f"{args.trained_on} ({ckpt['metrics'].get('train_frames', 3600)} "
                          f"training frames; held out: 10 % of the phantom variants)",
            "accuracy": round(acc, 4),
        }
        with open(os.path.join(models, f"{stem}.json"), "w") as fh:
            json.dump(contract, fh, indent=2)
            fh.write("\n")
        print(f"{stem}.onnx: {os.path.getsize(onnx_path)} bytes, sha256 {contract['sha256']}, "
              f"held-out accuracy {acc:.4f}; onnxruntime vs PyTorch max |diff| "
              f"{ref_diff:.2e} (references), {more_diff:.2e} (100 held-out frames)")
        assert ref_diff < 1e-4 and more_diff < 1e-4, "ONNX does not match PyTorch"

    # Keep "logits" as the brief's [[5 floats]...] for the shipped model; the ablation beside it.
    out = {
        "model": "usqnet.onnx",
        "mean": ref["mean"], "std": ref["std"],
        "files": ref["files"], "labels": ref["labels"], "q_true": ref["q_true"],
        "inputs": ref["inputs"],
        "logits": ref["logits"]["usqnet"],
        "logits_bp": ref["logits"]["usqnet-bp"],
        "tolerance": 1e-4,
    }
    ref_path = os.path.join(models, "usqnet-reference.json")
    with open(ref_path, "w") as fh:
        json.dump(out, fh, separators=(",", ":"))
    print(f"usqnet-reference.json: {len(picks)} inputs, {os.path.getsize(ref_path)} bytes")


if __name__ == "__main__":
    main()
