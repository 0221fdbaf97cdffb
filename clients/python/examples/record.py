"""Records a scan's frames and robot states to numpy, for analysis in your own tools.

    python clients/python/examples/record.py --namespace sono --seconds 30 --out scan.npz

Writes ``frames`` (N, height, width) uint8, ``frame_seq``, ``frame_stamp_ns``,
``frame_region_pos_m`` (N, 3) and ``frame_force_n`` (the state at capture), and the states at
their own rate: ``state_stamp_ns``, ``region_pos_m`` (M, 3), ``contact_force_n``, ``mode``,
``phase``, ``fault_bits``. Frames of another size than the first are skipped (counted).
"""

import argparse
import time

import numpy as np

from sono_rig import Rig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--namespace", default="sono")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--max-frames", type=int, default=2000, help="memory bound")
    args = ap.parse_args()
    frames, fmeta, states = [], [], []
    skipped = 0
    with Rig(args.namespace, name="record-example") as rig:
        fsub, ssub = rig.subscription("frames"), rig.subscription("state")
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            got = fsub.receive()
            if got is not None and len(frames) < args.max_frames:
                image = got.image()
                if frames and image.shape != frames[0].shape:
                    skipped += 1
                else:
                    m = got.msg
                    frames.append(image.copy())
                    fmeta.append((m.header.seq, m.header.stamp_ns, *m.state.region_pos_m, m.state.contact_force_n))
            while (s := ssub.receive()) is not None:
                m = s.msg
                states.append((m.header.stamp_ns, *m.region_pos_m, m.contact_force_n, m.mode, m.phase, m.fault_bits))
            if got is None:
                time.sleep(0.001)
    fm = np.array(fmeta, dtype=float).reshape(-1, 6)
    st = np.array(states, dtype=float).reshape(-1, 8)
    np.savez_compressed(
        args.out,
        frames=np.array(frames, dtype=np.uint8),
        frame_seq=fm[:, 0].astype(np.uint64),
        frame_stamp_ns=fm[:, 1].astype(np.uint64),
        frame_region_pos_m=fm[:, 2:5],
        frame_force_n=fm[:, 5],
        state_stamp_ns=st[:, 0].astype(np.uint64),
        region_pos_m=st[:, 1:4],
        contact_force_n=st[:, 4],
        mode=st[:, 5].astype(np.uint32),
        phase=st[:, 6].astype(np.uint32),
        fault_bits=st[:, 7].astype(np.uint32),
    )
    print(f"{args.out}: {len(frames)} frames, {len(states)} states ({skipped} frames of another size skipped)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
