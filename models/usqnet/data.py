"""The data set written by `sono-hil dataset` and the preprocessing contract shared with the Rust
scorer (models/usqnet.json): area resize of the u8 frame to input_width x input_height, then
x = (p / 255 - mean) / std."""

from __future__ import annotations

import csv
import os
import re

import numpy as np
from PIL import Image


def area_resize(frame: np.ndarray, width: int, height: int) -> np.ndarray:
    """Box (area) average of a u8 [H, W] frame to [height, width] float32 in 0..255. Integer
    factors only (256 -> 128 is exact 2 x 2 averaging), which is what the contract ships."""
    h, w = frame.shape
    if h % height or w % width:
        raise ValueError(f"{w}x{h} does not area-resize exactly to {width}x{height}")
    fy, fx = h // height, w // width
    f = frame.astype(np.float32).reshape(height, fy, width, fx)
    return f.mean(axis=(1, 3), dtype=np.float32)


def load_dataset(root: str, width: int = 128, height: int = 128):
    """Frames resized to [N, height, width] float32 in 0..1, labels 0..4, q*, and variant ids
    (from the `<index>_v<variant>.png` names)."""
    with open(os.path.join(root, "labels.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    x = np.empty((len(rows), height, width), dtype=np.float32)
    labels = np.empty(len(rows), dtype=np.int64)
    q = np.empty(len(rows), dtype=np.float64)
    variants = np.empty(len(rows), dtype=np.int64)
    for i, r in enumerate(rows):
        img = np.asarray(Image.open(os.path.join(root, r["file"])).convert("L"))
        x[i] = area_resize(img, width, height) / 255.0
        labels[i] = int(r["label"]) - 1
        q[i] = float(r["q_true"])
        m = re.search(r"_v(\d+)\.png$", r["file"])
        variants[i] = int(m.group(1)) if m else i
    return x, labels, q, variants, [r["file"] for r in rows]


def split_by_variant(variants: np.ndarray, test_fraction: float = 0.1, seed: int = 0):
    """90:10 split of the frames with a fixed seed, by phantom variant: every held-out frame
    comes from a phantom the network never saw (each variant has equally many frames per
    label, so both parts stay balanced)."""
    ids = np.unique(variants)
    rng = np.random.default_rng(seed)
    rng.shuffle(ids)
    n_test = max(1, int(round(test_fraction * len(ids))))
    test_ids = set(ids[:n_test].tolist())
    is_test = np.array([v in test_ids for v in variants])
    return np.flatnonzero(~is_test), np.flatnonzero(is_test)
