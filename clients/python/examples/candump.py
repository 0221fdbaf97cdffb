"""Prints the frames of one of the rig's shared-memory CAN buses, candump style, with python-can.

    python clients/python/examples/candump.py sono/can --seconds 5

The channel is ``<namespace>/can`` (bus 0 of the plan) or ``<namespace>/can1`` .. ``can3``. Any
python-can tool works the same way, given ``interface="sono"``.
"""

import argparse
import time

import can


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("channel", help="<namespace>/can, /can1, /can2 or /can3")
    ap.add_argument("--seconds", type=float, default=10.0, help="how long to listen")
    args = ap.parse_args()
    frames = 0
    try:
        bus = can.Bus(interface="sono", channel=args.channel)
    except (ValueError, OSError) as e:
        print(f"candump.py: {e}")
        return 2
    with bus:
        end = time.monotonic() + args.seconds
        while (left := end - time.monotonic()) > 0:
            msg = bus.recv(timeout=min(left, 0.5))
            if msg is None:
                continue
            frames += 1
            data = " ".join(f"{b:02X}" for b in msg.data)
            print(f"  {args.channel}  {msg.arbitration_id:03X}   [{msg.dlc}]  {data}", flush=True)
        print(f"# {args.channel}: {frames} frames in {args.seconds:g} s, {bus.lost} lost, {bus.invalid} invalid")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
