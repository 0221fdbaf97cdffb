"""python-canopen as the CANopen master of one of our fake drives.

Run by ``hil-tests/e2e/tests/canopen_peers.rs`` against a running ``sono-fake-arm`` (no
controller): python-canopen's ``BaseNode402``, given ``sono-drive.eds``, reads the drive's PDO
configuration over SDO, brings it to Operation enabled through the CiA 402 state machine with
SYNC-driven PDOs, receives its TPDOs, brings it back to Switch on disabled, then waits for the
EMCY of a fault the test injects and clears it. Each step that python-canopen's stack does not
accept raises; the script prints one JSON line of what it saw and exits 0 only when every step
agreed.

    python canopen_master.py --channel NS/can --node 1 --eds sono-drive.eds
"""

import argparse
import json
import signal
import sys
import time

import can
import canopen
from canopen.profiles.p402 import BaseNode402

# sono_rig.can_bus registers interface "sono" with python-can (entry point).

CSP = "CYCLIC SYNCHRONOUS POSITION"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--channel", required=True)
    ap.add_argument("--node", type=int, default=1)
    ap.add_argument("--eds", required=True)
    ap.add_argument("--sync-period-s", type=float, default=0.01)
    ap.add_argument("--emcy-timeout-s", type=float, default=20.0)
    args = ap.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(3))

    seen: dict = {"node": args.node}
    network = canopen.Network()
    network.connect(interface="sono", channel=args.channel, side="master")
    try:
        node = BaseNode402(args.node, args.eds)
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = 1.0

        # NMT: the drive is pre-operational after boot; its heartbeat says so.
        node.nmt.send_command(0x80)  # enter pre-operational
        node.nmt.wait_for_heartbeat(timeout=5)
        seen["nmt_after_preop"] = node.nmt.state

        # Identity as the drive reports it over SDO (expedited and segmented uploads).
        seen["device_type"] = f"{node.sdo[0x1000].raw:#010x}"
        seen["device_name"] = node.sdo[0x1008].raw
        seen["identity"] = [node.sdo[0x1018][sub].raw for sub in range(1, 5)]

        # The PDO configuration, read over SDO by python-canopen (every RPDO and TPDO the EDS
        # declares: COB-ID, transmission type, mapping).
        node.setup_402_state_machine(read_pdos=True)
        seen["rpdo1"] = mapping(node.rpdo[1])
        seen["tpdo1"] = mapping(node.tpdo[1])
        seen["tpdo2"] = mapping(node.tpdo[2])
        seen["enabled_pdos"] = sorted(
            [f"RPDO{n}" for n, m in node.rpdo.map.items() if m.enabled]
            + [f"TPDO{n}" for n, m in node.tpdo.map.items() if m.enabled]
        )

        # Cyclic synchronous position, then operational with SYNC.
        node.op_mode = CSP
        seen["op_mode"] = node.op_mode
        node.sdo[0x1006].raw = int(args.sync_period_s * 1e6)
        node.nmt.state = "OPERATIONAL"
        network.sync.start(args.sync_period_s)
        node.tpdo[1].wait_for_reception(timeout=2)
        position = node.tpdo[1]["Position actual value"].raw
        seen["position_counts"] = position
        # Hold where it is: the set-point is the actual position before enabling.
        node.rpdo[1]["Target position"].raw = position
        node.rpdo[1].start(args.sync_period_s)
        time.sleep(0.1)

        states = []
        node.state = "OPERATION ENABLED"
        states.append(node.state)
        received = count_tpdos(node, 0.5)
        seen["tpdo1_per_s_enabled"] = received
        node.state = "SWITCH ON DISABLED"
        states.append(node.state)
        seen["states"] = states

        # An injected drive fault: the EMCY as python-canopen decodes it, the Fault state,
        # then a fault reset.
        print(json.dumps({"ready_for_fault": True}), flush=True)
        node.emcy.reset()
        err = node.emcy.wait(timeout=args.emcy_timeout_s)
        if err is None:
            raise RuntimeError("no EMCY within the timeout")
        seen["emcy"] = {"code": f"{err.code:#06x}", "register": err.register, "text": str(err)}
        deadline = time.monotonic() + 2
        while not node.is_faulted() and time.monotonic() < deadline:
            time.sleep(0.02)
        seen["faulted"] = node.is_faulted()
        node.reset_from_fault()
        seen["after_reset"] = node.state
        node.rpdo[1].stop()
        network.sync.stop()
        node.nmt.state = "PRE-OPERATIONAL"
        print(json.dumps(seen), flush=True)
        return 0
    except Exception as e:
        seen["error"] = f"{type(e).__name__}: {e}"
        try:
            seen["statusword_at_error"] = f"{node.statusword:#06x}"
        except Exception:
            pass
        print(json.dumps(seen), flush=True)
        return 1
    finally:
        network.disconnect()


def mapping(pdo) -> dict:
    return {
        "cob_id": f"{pdo.cob_id:#05x}",
        "enabled": pdo.enabled,
        "trans_type": pdo.trans_type,
        "map": [f"{v.index:#06x}:{v.subindex:02x}/{v.length}" for v in pdo.map],
    }


def count_tpdos(node, seconds: float) -> float:
    n = [0]

    def count(_map) -> None:
        n[0] += 1

    node.tpdo[1].add_callback(count)
    time.sleep(seconds)
    node.tpdo[1].callbacks.remove(count)
    return n[0] / seconds


if __name__ == "__main__":
    raise SystemExit(main())
