"""The checks the Rust clients make before they send (``ipc-types``' ``validate`` methods), for
what Python sends. Each returns None for a message that passes, or the reason it does not, worded
as the Rust ``ValidationError``; the receiving process checks again whatever it gets.

The tests hold these to the Rust ones: ``sono-ipc check`` gives the Rust verdict on the same
bytes (``hil-tests/e2e/tests/python_client.rs``).
"""

import math
import tomllib
from dataclasses import dataclass

from . import _wire as w


class CheckError(ValueError):
    """A message that would be refused, and why."""


def raise_if(problem: str | None) -> None:
    if problem is not None:
        raise CheckError(problem)


@dataclass(frozen=True)
class TargetLimits:
    """Where a target may send the probe (``[safety]`` of the deployment file)."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    force_n: tuple[float, float]
    max_speed_m_s: float

    @classmethod
    def from_config(cls, path: str) -> "TargetLimits":
        """From a deployment file's ``[safety]`` (as ``Config::target_limits``)."""
        with open(path, "rb") as f:
            s = tomllib.load(f)["safety"]
        return cls(
            tuple(s["workspace_x_m"]),
            tuple(s["workspace_y_m"]),
            (s["force_min_n"], s["force_max_n"]),
            s["max_speed_m_s"],
        )

    @classmethod
    def shipped(cls) -> "TargetLimits":
        """The shipped ``config/sono.toml``'s limits."""
        return cls((0.0, 0.15), (0.0, 0.15), (8.0, 20.0), 0.1)


def _finite(field: str, v: float) -> str | None:
    return None if math.isfinite(v) else f"{field} is not finite"


def _in_range(field: str, v: float, lo: float, hi: float) -> str | None:
    return _finite(field, v) or (None if lo <= v <= hi else f"{field} = {v} is outside [{lo}, {hi}]")


def _code(field: str, v: int, enum) -> str | None:
    return None if v in {m.value for m in enum} else f"{field} = {v} is not a known code"


def _flag(field: str, v: int) -> str | None:
    return None if v in (0, 1) else f"{field} = {v} is not a known code"


def _version(h: w.Header) -> str | None:
    if h.wire_version != w.WIRE_VERSION:
        return f"wire version {h.wire_version}, expected {w.WIRE_VERSION}"
    return None


def _limits(lim: TargetLimits, x: float, y: float, f: float, speed: float) -> str | None:
    return (
        _in_range("x_m", x, *lim.x_m)
        or _in_range("y_m", y, *lim.y_m)
        or _in_range("force_n", f, *lim.force_n)
        or (
            None
            if speed == 0.0
            else _in_range("max_speed_m_s", speed, w.MIN_MOVE_SPEED_M_S, lim.max_speed_m_s)
        )
    )


def probe_target(t: w.ProbeTarget, limits: TargetLimits) -> str | None:
    """``ProbeTarget::validate``."""
    problem = _version(t.header) or _limits(limits, t.x_m, t.y_m, t.force_n, t.max_speed_m_s)
    if problem:
        return problem
    problem = _flag("has_orientation", t.has_orientation)
    if problem or not t.has_orientation:
        return problem
    q = list(t.orientation_wxyz)
    for c in q:
        if not math.isfinite(c):
            return "orientation_wxyz is not finite"
    return _in_range("orientation_wxyz norm", math.sqrt(sum(c * c for c in q)), 0.999, 1.001)


def control_command(c: w.ControlCommand, limits: TargetLimits | None = None) -> str | None:
    """``ControlCommand::validate``: a Goto's arguments as a target's."""
    problem = _version(c.header) or _code("kind", c.kind, w.CommandKind)
    if problem or c.kind != w.CommandKind.Goto:
        return problem
    return _limits(limits or TargetLimits.shipped(), c.x_m, c.y_m, c.force_n, c.max_speed_m_s)


def text(s) -> str:
    """A FixedStr's text ('' when its bytes are not valid)."""
    n = s.len
    if n > len(s.bytes):
        return ""
    try:
        return bytes(s.bytes[:n]).decode("utf-8")
    except UnicodeDecodeError:
        return ""


def _text_ok(s) -> bool:
    if s.len > len(s.bytes):
        return False
    try:
        bytes(s.bytes[: s.len]).decode("utf-8")
        return True
    except UnicodeDecodeError:
        return False


def set_text(s, value: str, field: str) -> None:
    """Writes ``value`` into a FixedStr; :class:`CheckError` when it does not fit (Rust's
    ``FixedStr::new`` would cut it short; a client should not send what it did not mean)."""
    data = value.encode("utf-8")
    if len(data) > len(s.bytes):
        raise CheckError(f"{field}: {len(data)} bytes, at most {len(s.bytes)}")
    s.len = len(data)
    for i, b in enumerate(data):
        s.bytes[i] = b


def scan_command(c: w.ScanCommand) -> str | None:
    """``ScanCommand::validate``."""
    problem = _version(c.header) or _code("kind", c.kind, w.ScanCommandKind)
    if problem:
        return problem
    if c.kind == w.ScanCommandKind.Start:
        problem = _code("prior", c.prior, w.PriorKind) or _code("vars", c.vars, w.SearchVars)
        if problem:
            return problem
        if c.vars == w.SearchVars.Xy:
            problem = _in_range("fixed_force_n", c.fixed_force_n, 0.0, 100.0)
            if problem:
                return problem
        problem = _in_range("max_evals", float(c.max_evals), 1.0, 500.0)
        if problem:
            return problem
    for field in ("demos_path", "demos_csv", "subject"):
        if not _text_ok(getattr(c, field)):
            return f"{field} is not valid UTF-8 text of at most its capacity"
    return None


def quality_score(s: w.QualityScore) -> str | None:
    """``QualityScore::validate``."""
    problem = _version(s.header) or _in_range("q", s.q, 0.0, 1.0)
    if problem:
        return problem
    for p in s.probs:
        problem = _in_range("probs", p, 0.0, 1.0)
        if problem:
            return problem
    problem = _code("method", s.method, w.QualityMethod)
    if problem:
        return problem
    if s.method == w.QualityMethod.Learned:
        problem = _in_range("sum of probs", sum(s.probs), 0.999, 1.001)
        if problem:
            return problem
    problem = _flag("settled_at_capture", s.settled_at_capture)
    if problem:
        return problem
    for v in s.region_pos_m:
        if not math.isfinite(v):
            return "region_pos_m is not finite"
    return _finite("contact_force_n", s.contact_force_n)
