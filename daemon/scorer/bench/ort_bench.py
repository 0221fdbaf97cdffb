"""onnxruntime inference time per frame of the scorer's ONNX model, for comparison with tract.

Same file, same inputs (the reference file's preprocessed inputs, cycled) and the same
statistics as `examples/infer_bench.rs`; single thread and onnxruntime's default threads.

    python daemon/scorer/bench/ort_bench.py [--model models/usqnet.onnx]
        [--reference models/usqnet-reference.json] [--iters 300]

Needs numpy and onnxruntime (not part of the build; e.g. a venv outside the repo).
"""

import argparse
import json
import math
import os
import time

import numpy as np
import onnxruntime as ort


def summary(label, times_ns):
    t = sorted(times_ns)
    q = lambda p: t[min(max(math.ceil(p * len(t)), 1), len(t)) - 1] / 1e6
    mean = sum(t) / len(t) / 1e6
    print(
        f"{label:<38} min {t[0] / 1e6:6.3f}  p10 {q(0.1):6.3f}  median {q(0.5):6.3f}"
        f"  p90 {q(0.9):6.3f}  p99 {q(0.99):6.3f}  mean {mean:6.3f} ms  ({len(t)} runs)"
    )


def main():
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..")
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=os.path.join(root, "models/usqnet.onnx"))
    ap.add_argument("--reference", default=os.path.join(root, "models/usqnet-reference.json"))
    ap.add_argument("--iters", type=int, default=300)
    a = ap.parse_args()
    meta = json.load(open(os.path.splitext(a.model)[0] + ".json"))
    h, w = meta["input_height"], meta["input_width"]
    try:
        inputs = json.load(open(a.reference))["inputs"]
    except OSError:
        inputs = [[0.1 * i] * (w * h) for i in range(4)]
    inputs = [np.asarray(x, dtype=np.float32).reshape(1, 1, h, w) for x in inputs]
    print(f"onnxruntime {ort.__version__}, {len(inputs)} reference inputs, {os.cpu_count()} cores")
    for threads in (1, 0):
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        sess = ort.InferenceSession(a.model, so, providers=["CPUExecutionProvider"])
        name = meta["input_name"]
        for i in range(20):
            sess.run(None, {name: inputs[i % len(inputs)]})
        times = []
        for i in range(a.iters):
            t0 = time.perf_counter_ns()
            sess.run(None, {name: inputs[i % len(inputs)]})
            times.append(time.perf_counter_ns() - t0)
        label = "1 thread" if threads == 1 else "default threads"
        summary(f"onnxruntime inference, {label}", times)


if __name__ == "__main__":
    main()
