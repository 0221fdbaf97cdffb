"""Prints what a running rig publishes, as the Python client gets it: one JSON line per state
and per frame. Reals as their IEEE-754 bits (u64), so that the Rust test compares them exactly.
Run by ``hil-tests/e2e/tests/python_client.rs``.

    python watch.py --namespace NS --seconds 4
"""

import argparse
import json
import struct
import time

from sono_rig import Rig


def bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--namespace", required=True)
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    with Rig(args.namespace, name="py-watch") as rig:
        states, frames = rig.subscription("state"), rig.subscription("frames")
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            busy = False
            while (s := states.receive()) is not None:
                busy = True
                m = s.msg
                print(json.dumps({
                    "state": m.header.seq,
                    "mode": m.mode,
                    "fault_bits": m.fault_bits,
                    "tool_pos_m": [bits(v) for v in m.tool_pos_m],
                    "contact_force_n": bits(m.contact_force_n),
                    "joint_pos_rad": [bits(v) for v in m.joint_pos_rad],
                }))
            f = frames.receive()
            if f is not None:
                busy = True
                image = f.image()
                print(json.dumps({"frame": f.msg.header.seq, "width": f.msg.width,
                                  "height": f.msg.height, "sum": int(image.sum(dtype="uint64"))}))
                del image, f
            if not busy:
                time.sleep(0.0005)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
