"""Starts a scan from Python and waits for its result, as ``sonoctl scan start`` does.

    python clients/python/examples/scan.py --namespace sono --max-evals 20 [--enable]

Needs the planner and a scorer (``sono-scorer`` or a scorer of your own) running and the drives
enabled (``--enable`` enables them first). Prints the result as JSON; exit 0 when the scan is
Done, 1 otherwise.
"""

import argparse
import json
import time

from sono_rig import Rig, _wire as w
from sono_rig.checks import text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--namespace", default="sono")
    ap.add_argument("--max-evals", type=int, default=20)
    ap.add_argument("--zero-prior", action="store_true")
    ap.add_argument("--enable", action="store_true", help="enable the drives first")
    ap.add_argument("--timeout-s", type=float, default=600.0)
    args = ap.parse_args()
    with Rig(args.namespace, name="scan-example") as rig:
        if args.enable:
            rig.send_command(w.CommandKind.Enable)
            end = time.monotonic() + 20
            while (s := rig.state(timeout=1.0)) is None or s.mode != w.ControlMode.Enabled:
                if time.monotonic() > end:
                    print(json.dumps({"error": "the controller did not enable"}))
                    return 1
        started = rig.start_scan(max_evals=args.max_evals, zero_prior=args.zero_prior)
        print(json.dumps({"started": started.scan_id}), flush=True)
        end = rig.wait_scan(started.scan_id, timeout=args.timeout_s)
        result = {
            "scan_id": end.scan_id,
            "state": w.ScanState(end.state).name,
            "evaluations": end.iteration,
            "best_q": end.best_q,
            "returned_pose": list(end.current_target),
            "reason": text(end.reason),
        }
        print(json.dumps(result), flush=True)
        return 0 if end.state == w.ScanState.Done else 1


if __name__ == "__main__":
    raise SystemExit(main())
