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
    ap.add_argument("--profile", action="store_true", help="per-node times, single thread")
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
    if a.profile:
        profile(a.model, meta["input_name"], inputs, min(a.iters, 100))


def profile(model, name, inputs, runs):
    """onnxruntime's own per-node profile (single thread), summed per node and op type."""
    import tempfile

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.enable_profiling = True
    so.profile_file_prefix = os.path.join(tempfile.mkdtemp(), "ort")
    sess = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    for i in range(runs):
        sess.run(None, {name: inputs[i % len(inputs)]})
    events = json.load(open(sess.end_profiling()))
    per_node, per_kind, fastest = {}, {}, {}
    for e in events:
        if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time"):
            continue
        node = e["name"][: -len("_kernel_time")]
        kind = e["args"].get("op_name", "?")
        per_node[(node, kind)] = per_node.get((node, kind), 0) + e["dur"]
        fastest[node] = min(fastest.get(node, e["dur"]), e["dur"])
        per_kind[kind] = per_kind.get(kind, [0, set()])
        per_kind[kind][0] += e["dur"]
        per_kind[kind][1].add(node)
    total = sum(per_node.values())
    print(f"\nprofile: {len(per_node)} nodes, {total / runs / 1e3:.3f} ms per run in kernels")
    print("by op kind:")
    for kind, (d, nodes) in sorted(per_kind.items(), key=lambda kv: -kv[1][0]):
        print(f"  {kind:<24} {d / runs / 1e3:7.3f} ms  {100 * d / total:5.1f} %  ({len(nodes)} nodes)")
    blocks = {}
    for node, d in fastest.items():
        parts = node.split("/")
        if len(parts) > 3 and parts[1] == "body":
            b = f"/body/{parts[2]}"
        elif len(parts) > 2 and parts[0] == "":
            b = f"/{parts[1]}"
        else:
            b = "(other)"
        blocks.setdefault(b, [0, 0])
        blocks[b][0] += d
        blocks[b][1] += 1
    print(f"by block (sum of per-node fastest runs, {sum(fastest.values()) / 1e3:.3f} ms in all):")
    for b in sorted(blocks):
        print(f"  {b:<16} {blocks[b][0] / 1e3:7.3f} ms  ({blocks[b][1]} nodes)")
    print("top nodes:")
    for (node, kind), d in sorted(per_node.items(), key=lambda kv: -kv[1])[:30]:
        print(f"  {d / runs / 1e3:7.3f} ms (fastest {fastest[node] / 1e3:6.3f}) {100 * d / total:5.1f} %  {node} [{kind}]")


if __name__ == "__main__":
    main()
