"""The wire messages of ``ipc-types`` (generated into :mod:`sono_rig._wire` from the Rust
types by ``sono-ipc layout --python``), and the checks that tie them to the Rust layout.

Each structure names its iceoryx2 type (``type_name()``, as the Rust ``#[type_name]``), so a
service opened from Python is the very service the Rust processes use. :func:`check_layout`
compares what ctypes made of the generated definitions (sizes, alignments, field offsets and
sizes), the enums, the constants and the topics' QoS with the JSON ``sono-ipc layout`` prints;
the tests run it and also compare ``_wire.py`` with a fresh generation
(``hil-tests/e2e/tests/python_client.rs``): a change to a message on either side breaks a test,
not an experiment.
"""

import ctypes
import json
import sys
from typing import Any

from . import _wire
from ._wire import *  # noqa: F401,F403  (the messages, enums, constants, TOPICS)
from ._wire import CAN_BUSES, TOPICS, WIRE_VERSION

_PRIMITIVE = {"u8": 1, "u16": 2, "u32": 4, "u64": 8, "f32": 4, "f64": 8}


def frame_problem(f) -> str | None:
    """What makes a CanWireFrame invalid (as ``CanWireFrame::validate``), or None."""
    if f.header.wire_version != WIRE_VERSION:
        return f"wire version {f.header.wire_version}, expected {WIRE_VERSION}"
    if f.can_id > 0x7FF:
        return f"can_id {f.can_id:#x} is not an 11-bit identifier"
    if f.dlc > 8:
        return f"dlc {f.dlc} above 8"
    if f.bus >= CAN_BUSES:
        return f"bus {f.bus} beyond the {CAN_BUSES} buses of a plan"
    return None


def check_layout(rust: dict[str, Any]) -> list[str]:
    """Differences between the ctypes definitions and the Rust layout document (``sono-ipc
    layout`` parsed from JSON); empty when they agree."""
    problems = []
    for name, value in rust.get("constants", {}).items():
        if getattr(_wire, name, None) != value:
            problems.append(f"{name}: Rust {value}, Python {getattr(_wire, name, None)}")
    sizes = dict(_PRIMITIVE)
    for m in rust.get("messages", []):
        sizes[m["name"]] = m["size"]
        py = getattr(_wire, m["name"], None)
        if py is None:
            problems.append(f"{m['name']}: in Rust, not in Python")
            continue
        if ctypes.sizeof(py) != m["size"]:
            problems.append(f"{m['name']}: size Rust {m['size']}, Python {ctypes.sizeof(py)}")
        if ctypes.alignment(py) != m["align"]:
            problems.append(f"{m['name']}: alignment Rust {m['align']}, Python {ctypes.alignment(py)}")
        if m["type_name"] is not None and (not hasattr(py, "type_name") or py.type_name() != m["type_name"]):
            problems.append(f"{m['name']}: iceoryx2 type name Rust {m['type_name']}")
        ours = [(f[0], getattr(py, f[0]).offset, getattr(py, f[0]).size) for f in py._fields_]
        theirs = [(f["name"], f["offset"], sizes.get(f["type"], -1) * f["count"]) for f in m["fields"]]
        if ours != theirs:
            problems.append(f"{m['name']}: fields (name, offset, size) Rust {theirs}, Python {ours}")
    for e in rust.get("enums", []):
        py = getattr(_wire, e["name"], None)
        theirs = [(v["name"], v["code"]) for v in e["variants"]]
        ours = [(v.name, v.value) for v in py] if py is not None else None
        if ours != theirs:
            problems.append(f"enum {e['name']}: Rust {theirs}, Python {ours}")
    bits = {b["bit"]: b["name"] for b in rust.get("fault_bits", [])}
    if bits != _wire.FAULT_BITS:
        problems.append(f"FAULT_BITS: Rust {bits}, Python {_wire.FAULT_BITS}")
    for t in rust.get("topics", []):
        py = TOPICS.get(t["name"])
        if py is None:
            problems.append(f"topic {t['name']}: in Rust, not in Python")
            continue
        if py.message.__name__ != t["message"] or py.qos != t["qos"] or py.wakeup != t["wakeup"]:
            problems.append(f"topic {t['name']}: Rust {t}, Python {py}")
    if len(rust.get("topics", [])) != len(TOPICS):
        problems.append(f"topics: Rust {[t['name'] for t in rust.get('topics', [])]}, Python {list(TOPICS)}")
    return problems


def main() -> int:
    """``sono-ipc layout | python -m sono_rig.messages``: exit 1 and list the differences."""
    problems = check_layout(json.load(sys.stdin))
    for p in problems:
        print(p, file=sys.stderr)
    if not problems:
        print(f"layouts agree: {len(TOPICS)} topics")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
