"""Prints the held-out table (the paper's Table I for our data) from results/<variant>.json.

    .venv-train/bin/python models/usqnet/report.py [RESULTS_DIR]
"""

import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "results")
    runs = [("ms", "Small ResNet + MS + BP (usqnet.onnx)"), ("bp", "Small ResNet + BP (usqnet-bp.onnx)")]
    res = {k: json.load(open(os.path.join(root, f"{k}.json"))) for k, _ in runs}
    print("| model | metric | q = 1 | q = 2 | q = 3 | q = 4 | q = 5 | accuracy |")
    print("|---|---|---|---|---|---|---|---|")
    for k, title in runs:
        r = res[k]
        for metric in ("precision", "recall"):
            cells = " | ".join(f"{c[metric]:.3f}" for c in r["per_class"])
            acc = f"{r['accuracy']:.3f}" if metric == "precision" else ""
            print(f"| {title if metric == 'precision' else ''} | {metric} | {cells} | {acc} |")
    print()
    print("| model | parameters | accuracy | within one class | Spearman(q, q*) | mean abs(q - q*) | epochs | training wall time |")
    print("|---|---|---|---|---|---|---|---|")
    for k, title in runs:
        r = res[k]
        print(f"| {title} | {r['parameters']} | {r['accuracy']:.4f} | {r['within_one']:.4f} | "
              f"{r['spearman_q']:.4f} | {r['mae_q']:.4f} | {r.get('epochs_total', r['epochs'])} | {r['wall_s']:.0f} s |")
    print()
    for k, title in runs:
        print(f"Confusion matrix, {title} (rows: true quality 1..5, columns: predicted):")
        print()
        print("| true \\ predicted | 1 | 2 | 3 | 4 | 5 |")
        print("|---|---|---|---|---|---|")
        for i, row in enumerate(res[k]["confusion"]):
            print(f"| {i + 1} | " + " | ".join(str(v) for v in row) + " |")
        print()


if __name__ == "__main__":
    main()
