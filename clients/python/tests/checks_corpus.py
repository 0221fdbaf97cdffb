"""Messages for holding :mod:`sono_rig.checks` to the Rust checks: prints ``HEX<TAB>VERDICT``
lines, the message's bytes and what the Python check says of it (``ok`` or the reason).
``hil-tests/e2e/tests/python_client.rs`` gives the same bytes to ``sono-ipc check`` and
compares the verdicts.

    python checks_corpus.py TOPIC COUNT SEED

The values mix ordinary ones with the edges a check can get wrong: exact bounds, just outside,
NaN, infinities, -0.0, unknown codes, other wire versions, text that is not UTF-8 or claims
more bytes than it has.
"""

import ctypes
import math
import random
import sys

from sono_rig import _wire as w
from sono_rig import checks

LIMITS = checks.TargetLimits.shipped()


def edge(rng: random.Random, lo: float, hi: float) -> float:
    """Mostly acceptable (inside, or exactly on a bound); one time in eight something a check
    must refuse or can get wrong."""
    if rng.random() < 0.875:
        return rng.choice([lo, hi, rng.uniform(lo, hi), rng.uniform(lo, hi)])
    choice = rng.randrange(2, 8)
    if choice == 2:
        return math.nextafter(lo, -math.inf)
    if choice == 3:
        return math.nextafter(hi, math.inf)
    if choice == 4:
        return math.nan
    if choice == 5:
        return rng.choice([math.inf, -math.inf])
    if choice == 6:
        return -0.0
    if choice == 7:
        return rng.uniform(lo - (hi - lo), hi + (hi - lo))
    return rng.uniform(lo, hi)


def header(rng: random.Random) -> w.Header:
    return w.Header(wire_version=w.WIRE_VERSION if rng.random() < 0.9 else rng.choice([0, 2, 4, 0xFFFFFFFF]),
                    seq=rng.getrandbits(64), stamp_ns=rng.getrandbits(63))


def code(rng: random.Random, enum) -> int:
    return rng.choice([m.value for m in enum]) if rng.random() < 0.8 else rng.choice([7, 9, 99, 0xFFFFFFFF])


def target(rng: random.Random):
    t = w.ProbeTarget(header=header(rng), x_m=edge(rng, *LIMITS.x_m), y_m=edge(rng, *LIMITS.y_m),
                      force_n=edge(rng, *LIMITS.force_n),
                      max_speed_m_s=0.0 if rng.random() < 0.3 else edge(rng, w.MIN_MOVE_SPEED_M_S, LIMITS.max_speed_m_s))
    t.has_orientation = rng.choice([0, 1, 1, 2])
    norm = edge(rng, 0.999, 1.001)
    q = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(c * c for c in q)) or 1.0
    for i in range(4):
        t.orientation_wxyz[i] = q[i] / n * norm if math.isfinite(norm) else norm
    return t, checks.probe_target(t, LIMITS)


def command(rng: random.Random):
    c = w.ControlCommand(header=header(rng), kind=code(rng, w.CommandKind), x_m=edge(rng, *LIMITS.x_m),
                         y_m=edge(rng, *LIMITS.y_m), force_n=edge(rng, *LIMITS.force_n),
                         max_speed_m_s=0.0 if rng.random() < 0.5 else edge(rng, w.MIN_MOVE_SPEED_M_S, LIMITS.max_speed_m_s))
    if rng.random() < 0.5:
        c.kind = w.CommandKind.Goto
    return c, checks.control_command(c, LIMITS)


def fill_text(rng: random.Random, s) -> None:
    choice = rng.randrange(6)
    data = "démo.csv".encode() if choice < 3 else bytes([0xFF, 0xFE])
    for i, b in enumerate(data[: len(s.bytes)]):
        s.bytes[i] = b
    s.len = len(data) if choice != 5 else len(s.bytes) + 1


def scan_command(rng: random.Random):
    c = w.ScanCommand(header=header(rng), kind=code(rng, w.ScanCommandKind), prior=code(rng, w.PriorKind),
                      vars=code(rng, w.SearchVars), max_evals=rng.choice([0, 1, 20, 500, 501, 0xFFFFFFFF]),
                      fixed_force_n=edge(rng, 0.0, 100.0), deadline_ns=rng.getrandbits(63))
    for field in ("demos_path", "demos_csv", "subject"):
        if rng.random() < 0.2:
            fill_text(rng, getattr(c, field))
    return c, checks.scan_command(c)


def quality(rng: random.Random):
    s = w.QualityScore(header=header(rng), frame_seq=rng.getrandbits(64), q=edge(rng, 0.0, 1.0),
                       method=code(rng, w.QualityMethod), settled_at_capture=rng.choice([0, 1, 1, 3]),
                       contact_force_n=edge(rng, 0.0, 30.0) if rng.random() < 0.2 else 12.0)
    if s.method == w.QualityMethod.Learned and rng.random() < 0.7:
        p = [rng.random() for _ in range(w.QUALITY_CLASSES)]
        total = sum(p)
        p = [x / total for x in p]
    else:
        p = [edge(rng, 0.0, 1.0) if rng.random() < 0.3 else 0.0 for _ in range(w.QUALITY_CLASSES)]
    for i, x in enumerate(p):
        s.probs[i] = x
    for i in range(3):
        s.region_pos_m[i] = edge(rng, -0.1, 0.2) if rng.random() < 0.1 else 0.05
    return s, checks.quality_score(s)


MAKERS = {"target": target, "command": command, "scan/command": scan_command, "quality": quality}


def main() -> int:
    topic, count, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    rng = random.Random(seed)
    for _ in range(count):
        message, problem = MAKERS[topic](rng)
        raw = ctypes.string_at(ctypes.addressof(message), ctypes.sizeof(message))
        print(f"{raw.hex()}\t{problem or 'ok'}")
    # The Python default limits are the shipped config's.
    if checks.TargetLimits.from_config("config/sono.toml") != LIMITS:
        print("TargetLimits.shipped() differs from config/sono.toml's [safety]", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
