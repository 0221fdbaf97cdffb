"""A scorer of your own: scores every live frame with a Python function and publishes it as the
frame's quality, in place of (not beside) ``sono-scorer``; the planner's scan then runs on it.

    python clients/python/examples/custom_scorer.py --namespace sono

The function here is a plain image statistic, to start from: the bladder is dark (anechoic) in
B-mode, so the score is how much of the image's central band is dark, against a threshold set
by the bright tissue around it. Replace ``score`` with yours; it gets the frame's pixels as a
numpy ``(height, width)`` uint8 array straight from shared memory (no copy: do not keep it).
"""

import argparse
import json
import signal
import sys

import numpy as np

from sono_rig import Rig


def score(image: np.ndarray) -> float:
    """Quality in [0, 1] of one grey-level B-mode frame."""
    h, w = image.shape
    band = image[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4]
    bright = float(np.percentile(image, 90))
    if bright <= 0:
        return 0.0
    dark = float(np.mean(band < 0.25 * bright))
    return min(1.0, dark / 0.5)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--namespace", default="sono")
    ap.add_argument("--json", action="store_true", help="print each published score as a JSON line")
    args = ap.parse_args()
    running = [True]
    signal.signal(signal.SIGTERM, lambda *_: running.__setitem__(0, False))
    signal.signal(signal.SIGINT, lambda *_: running.__setitem__(0, False))
    with Rig(args.namespace, name=f"custom-scorer") as rig:
        print(json.dumps({"scoring": args.namespace}), flush=True)
        frames = rig.subscription("frames")
        while running[0]:
            frame = frames.next(timeout=0.2)
            if frame is None:
                continue
            try:
                q = score(frame.image())
            except ValueError as e:  # an impossible frame: say so, score the next one
                print(f"custom_scorer: {e}", file=sys.stderr)
                continue
            s = rig.publish_quality(frame, q)
            if args.json:
                print(json.dumps({"frame_seq": s.frame_seq, "q": s.q, "settled": s.settled_at_capture}), flush=True)
            del frame  # releases the sample
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
