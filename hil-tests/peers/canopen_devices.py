"""python-canopen as the drives: one ``LocalNode`` per drive, its object dictionary from an EDS.

Run by ``hil-tests/e2e/tests/canopen_peers.rs`` in place of the fake arm, with the real
controller as the master: python-canopen's SDO server answers the controller's start-up
downloads (and aborts what its object dictionary does not have or does not allow), its NMT
slave takes the controller's NMT commands and produces the heartbeat the controller writes into
0x1017. Each drive sits on its bus of the bus plan (``--node BUS:ID``, BUS the index into
``[arm] interfaces``, i.e. channel ``NS/can``, ``NS/can1``, ...).

On SIGTERM (or after ``--seconds``) it prints one JSON object per line of what each node saw:
every SDO download in order (index, sub-index, value bytes), the NMT commands, its NMT state,
and its PDO configuration read back through its own SDO server (python-canopen's ``PdoMap.read``).

    python canopen_devices.py --namespace NS --eds sono-drive.eds --node 0:1 --node 0:2 ...
        [--eds-for 3=bad.eds]
"""

import argparse
import json
import signal
import sys
import threading

import canopen

CHANNELS = ["can", "can1", "can2", "can3"]
NMT_NAMES = {0x01: "start", 0x02: "stop", 0x80: "enter-pre-operational", 0x81: "reset-node", 0x82: "reset-communication"}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--namespace", required=True)
    ap.add_argument("--eds", required=True)
    ap.add_argument("--node", action="append", required=True, help="BUS:ID")
    ap.add_argument("--eds-for", action="append", default=[], help="ID=EDS, another EDS for one node")
    ap.add_argument("--seconds", type=float, default=120.0)
    args = ap.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    eds_for = {int(k): v for k, v in (e.split("=", 1) for e in args.eds_for)}

    networks: dict[int, canopen.Network] = {}
    nodes = {}
    log = {}
    for spec in args.node:
        bus, node_id = (int(x) for x in spec.split(":"))
        if bus not in networks:
            net = canopen.Network()
            net.connect(interface="sono", channel=f"{args.namespace}/{CHANNELS[bus]}")
            networks[bus] = net
        node = canopen.LocalNode(node_id, eds_for.get(node_id, args.eds))
        entry = {"node": node_id, "bus": bus, "downloads": [], "uploads": [], "nmt": []}
        log[node_id] = entry

        def on_write(index, subindex, od, data, entry=entry):
            entry["downloads"].append([index, subindex, bytes(data).hex()])

        def on_read(index, subindex, od, entry=entry):
            entry["uploads"].append([index, subindex])
            return None  # the stored value answers

        node.add_write_callback(on_write)
        node.add_read_callback(on_read)
        networks[bus].add_node(node)
        nodes[node_id] = node

    def on_nmt(can_id, data, timestamp):
        if len(data) >= 2:
            for node_id, entry in log.items():
                if data[1] in (0, node_id):
                    entry["nmt"].append(NMT_NAMES.get(data[0], f"{data[0]:#04x}"))

    for net in networks.values():
        net.subscribe(0, on_nmt)
    # Power-up as a CANopen device does it: boot-up message, then pre-operational (its
    # heartbeat starts at the EDS's 0x1017 default).
    for node in nodes.values():
        node.network.send_message(0x700 + node.id, [0])
        node.nmt.state = "PRE-OPERATIONAL"
    for entry in log.values():
        entry["uploads"].clear()  # the NMT slave's own read of 0x1017 at power-up
    print(json.dumps({"ready": sorted(nodes)}), flush=True)

    stop.wait(args.seconds)
    for node_id, node in nodes.items():
        entry = log[node_id]
        entry["nmt_state"] = node.nmt.state
        entry["heartbeat_ms"] = node.nmt._heartbeat_time_ms
        # What follows reads through the node's own SDO server (its read callback too).
        entry["uploads_by_peers"] = list(entry["uploads"])
        try:
            entry["rpdo1_event_timer_ms"] = node.sdo[0x1400][5].raw
            node.rpdo.read()
            node.tpdo.read()
            entry["pdos"] = {
                **{f"rpdo{n}": pdo(m) for n, m in node.rpdo.map.items()},
                **{f"tpdo{n}": pdo(m) for n, m in node.tpdo.map.items()},
            }
        except Exception as e:  # a node whose EDS lacks the PDO objects says so
            entry["pdos_error"] = f"{type(e).__name__}: {e}"
        del entry["uploads"]
        print(json.dumps(entry), flush=True)
    for node in nodes.values():
        node.nmt.stop_heartbeat()
    for net in networks.values():
        net.disconnect()
    return 0


def pdo(m) -> dict:
    return {
        "cob_id": m.cob_id,
        "enabled": m.enabled,
        "trans_type": m.trans_type,
        "event_timer": m.event_timer,
        "map": [f"{v.index:#06x}:{v.subindex:02x}/{v.length}" for v in m.map],
    }


if __name__ == "__main__":
    sys.exit(main())
