"""The wire messages of ``ipc-types`` as ctypes structures.

Each structure names its iceoryx2 type (``type_name()``, as the Rust ``#[type_name]``), so a
service opened from Python is the very service the Rust processes use. The layouts are written
here by hand and checked against the Rust ones: :func:`check_layout` compares sizes,
alignments, field offsets and sizes, constants and QoS with what ``sono-ipc layout`` prints, and
the test suite runs it (``hil-tests/e2e/tests/python_peers.rs``): a change to a message on either
side breaks a test, not an experiment.
"""

import ctypes
from typing import Any

#: ``ipc-types``' WIRE_VERSION: a receiver rejects any other.
WIRE_VERSION = 3
#: Frames one shared-memory CAN sample carries at most.
CAN_BATCH_FRAMES = 32
#: Buses one namespace's CAN services carry (``[arm] interfaces``, at most).
CAN_BUSES = 4


class Header(ctypes.Structure):
    """Common header of every message: wire version, sender's sequence number, send stamp
    (CLOCK_MONOTONIC nanoseconds)."""

    _fields_ = [
        ("wire_version", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "sono::Header"


class CanWireFrame(ctypes.Structure):
    """One classic CAN frame on the shared-memory bus, naming its sender and its bus."""

    _fields_ = [
        ("header", Header),
        ("sender_id", ctypes.c_uint64),
        ("can_id", ctypes.c_uint32),
        ("dlc", ctypes.c_uint8),
        ("bus", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("data", ctypes.c_uint8 * 8),
    ]

    @staticmethod
    def type_name() -> str:
        return "sono::CanWireFrame"

    def problem(self) -> str | None:
        """What makes this frame invalid (as ``CanWireFrame::validate``), or None."""
        if self.header.wire_version != WIRE_VERSION:
            return f"wire version {self.header.wire_version}, expected {WIRE_VERSION}"
        if self.can_id > 0x7FF:
            return f"can_id {self.can_id:#x} is not an 11-bit identifier"
        if self.dlc > 8:
            return f"dlc {self.dlc} above 8"
        if self.bus >= CAN_BUSES:
            return f"bus {self.bus} beyond the {CAN_BUSES} buses of a plan"
        return None


class CanWireBatch(ctypes.Structure):
    """The frames one endpoint sent at once: one shared-memory sample."""

    _fields_ = [
        ("header", Header),
        ("len", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("frames", CanWireFrame * CAN_BATCH_FRAMES),
    ]

    @staticmethod
    def type_name() -> str:
        return "sono::CanWireBatch"


#: The messages :func:`check_layout` checks.
MESSAGES = (Header, CanWireFrame, CanWireBatch)

#: QoS of the topics Python opens (``ipc-types/src/topics.rs``); iceoryx2 refuses to open a
#: service whose settings differ from its creator's.
CAN_QOS = {
    "max_publishers": 8,
    "max_subscribers": 8,
    "subscriber_max_buffer_size": 256,
    "history_size": 0,
    "max_loans": 4,
    "max_nodes": 32,
}
TOPICS = {"can/master": CAN_QOS, "can/devices": CAN_QOS}


def check_layout(rust: dict[str, Any]) -> list[str]:
    """Differences between these definitions and the Rust layout document (``sono-ipc layout``
    parsed from JSON); empty when they agree."""
    problems = []
    if rust.get("wire_version") != WIRE_VERSION:
        problems.append(f"WIRE_VERSION: Rust {rust.get('wire_version')}, Python {WIRE_VERSION}")
    for name, value in {"CAN_BATCH_FRAMES": CAN_BATCH_FRAMES, "CAN_BUSES": CAN_BUSES}.items():
        if rust.get("constants", {}).get(name) != value:
            problems.append(f"{name}: Rust {rust.get('constants', {}).get(name)}, Python {value}")
    ours = {m.type_name(): m for m in MESSAGES}
    theirs = {m["type_name"]: m for m in rust.get("messages", [])}
    for name in sorted(set(ours) | set(theirs)):
        if name not in ours:
            problems.append(f"{name}: in Rust, not in Python")
            continue
        if name not in theirs:
            problems.append(f"{name}: in Python, not in Rust")
            continue
        py, rs = ours[name], theirs[name]
        if ctypes.sizeof(py) != rs["size"]:
            problems.append(f"{name}: size Rust {rs['size']}, Python {ctypes.sizeof(py)}")
        if ctypes.alignment(py) != rs["align"]:
            problems.append(f"{name}: alignment Rust {rs['align']}, Python {ctypes.alignment(py)}")
        py_fields = [(f[0], getattr(py, f[0]).offset, getattr(py, f[0]).size) for f in py._fields_]
        rs_fields = [(f["name"], f["offset"], f["size"]) for f in rs["fields"]]
        if py_fields != rs_fields:
            problems.append(f"{name}: fields (name, offset, size) Rust {rs_fields}, Python {py_fields}")
    rust_topics = {t["name"]: {k: v for k, v in t.items() if k != "name"} for t in rust.get("topics", [])}
    for topic, q in TOPICS.items():
        if rust_topics.get(topic) != q:
            problems.append(f"topic {topic}: QoS Rust {rust_topics.get(topic)}, Python {q}")
    return problems


def main() -> int:
    """``python -m sono_rig.messages < layout.json``: exit 1 and list the differences."""
    import json
    import sys

    problems = check_layout(json.load(sys.stdin))
    for p in problems:
        print(p, file=sys.stderr)
    if not problems:
        print(f"layouts agree: {', '.join(m.type_name() for m in MESSAGES)}, QoS of {', '.join(TOPICS)}")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
