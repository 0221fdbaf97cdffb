"""A Python client of a running rig: subscribe to what it publishes, send what a client may send.

    from sono_rig import Rig
    with Rig("sono") as rig:
        state = rig.state(timeout=2.0)            # the newest RobotState (a copy)
        for frame in rig.frames(timeout=5.0):     # UsFrames, as they come
            image = frame.image()                 # numpy (height, width) uint8, no copy
            ...
        rig.publish_quality(frame, q=0.7)          # a scorer of your own
        rig.start_scan(max_evals=20)               # the planner's scan; rig.wait_scan()

Everything goes over the rig's own shared memory (iceoryx2 0.10.0's Python bindings), with the
message layouts generated from the Rust types (:mod:`sono_rig._wire`). What Python sends is
checked first as the Rust clients check it (:mod:`sono_rig.checks`), and again by the receiving
process; nothing here is near the 1 kHz loop, which reads its commands through a bridge thread
and a wait-free ring.
"""

import ctypes
import os
import time
from typing import Iterator

import iceoryx2 as iox2

from . import _wire as w
from . import checks
from .ipc import IpcError, Namespace

#: How often the waiting calls look at shared memory.
POLL_S = 0.001


def _now_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class Received:
    """One received sample, zero-copy: ``msg`` is the message in shared memory, valid while
    this object lives (``copy()`` for one that outlives it)."""

    def __init__(self, sample, message_type):
        self._sample = sample
        self.msg = sample.payload().contents
        self._type = message_type

    def copy(self):
        """A copy of the message in this process's memory."""
        out = self._type()
        ctypes.memmove(ctypes.addressof(out), ctypes.addressof(self.msg), ctypes.sizeof(out))
        return out

    def image(self):
        """A frame's pixels as a numpy ``(height, width)`` uint8 array over the shared memory
        (no copy; it keeps this sample alive). Only for frames."""
        import numpy as np

        m = self.msg
        n = m.width * m.height
        if not (0 < m.width <= w.FRAME_MAX_SIDE and 0 < m.height <= w.FRAME_MAX_SIDE):
            raise ValueError(f"frame {m.header.seq}: impossible size {m.width} x {m.height}")
        pixels = (ctypes.c_uint8 * n).from_address(ctypes.addressof(m) + w.UsFrame.pixels.offset)
        pixels._owner = self  # the array keeps the sample
        return np.ctypeslib.as_array(pixels).reshape(m.height, m.width)


class Subscription:
    """A subscriber of one topic. Messages of another wire version are skipped and counted."""

    def __init__(self, rig: "Rig", topic: str):
        t = w.TOPICS[topic]
        self.topic = topic
        self._type = t.message
        self._service = rig._service(topic)
        self._port = (
            self._service.subscriber_builder().buffer_size(t.qos["subscriber_max_buffer_size"]).create()
        )
        self.invalid = 0

    def receive(self) -> Received | None:
        """The next message, or None when none is waiting."""
        while True:
            sample = self._port.receive()
            if sample is None:
                return None
            got = Received(sample, self._type)
            if got.msg.header.wire_version != w.WIRE_VERSION:
                self.invalid += 1
                continue
            return got

    def next(self, timeout: float | None = None) -> Received | None:
        """Waits up to ``timeout`` seconds (None: for ever) for the next message."""
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            got = self.receive()
            if got is not None:
                return got
            if end is not None and time.monotonic() >= end:
                return None
            time.sleep(POLL_S)

    def latest(self, timeout: float | None = None) -> Received | None:
        """The newest message waiting (older ones dropped), else the next within ``timeout``."""
        newest = None
        while (got := self.receive()) is not None:
            newest = got
        return newest if newest is not None else self.next(timeout)

    def close(self) -> None:
        self._port.delete()


class Publication:
    """A publisher of one topic; wakes the topic's listeners as the Rust publishers do."""

    def __init__(self, rig: "Rig", topic: str):
        t = w.TOPICS[topic]
        self.topic = topic
        self._type = t.message
        self._seq = 0
        service = rig._service(topic)
        self._port = (
            service.publisher_builder()
            .max_loaned_samples(t.qos["max_loans"])
            .backpressure_strategy(iox2.BackpressureStrategy.DiscardData)
            .create()
        )
        self._notifier = rig._event(topic).notifier_builder().create() if t.wakeup else None

    def next_header(self) -> w.Header:
        """A header of this wire version, the next sequence number, stamped now."""
        h = w.Header(wire_version=w.WIRE_VERSION, seq=self._seq, stamp_ns=_now_ns())
        self._seq += 1
        return h

    def publish(self, message) -> None:
        self._port.loan_uninit().write_payload(message).send()
        if self._notifier is not None:
            self._notifier.notify()

    def close(self) -> None:
        self._port.delete()
        if self._notifier is not None:
            self._notifier.delete()


class Rig:
    """A client of the rig in ``namespace`` (the deployment's ``[ipc] namespace``)."""

    def __init__(self, namespace: str = "sono", name: str | None = None, root_dir: str | None = None):
        self.ns = Namespace(namespace, name or f"python-{os.getpid()}", root_dir)
        self._services = {}
        self._events = {}
        self._subs: dict[str, Subscription] = {}
        self._pubs: dict[str, Publication] = {}

    # -- services ------------------------------------------------------------------------
    def _service(self, topic: str):
        if topic not in self._services:
            self._services[topic] = self.ns.publish_subscribe(topic, w.TOPICS[topic].message)
        return self._services[topic]

    def _event(self, topic: str):
        if topic not in self._events:
            self._events[topic] = self.ns.event(topic)
        return self._events[topic]

    def subscription(self, topic: str) -> Subscription:
        """This client's subscriber of ``topic`` (a key of ``_wire.TOPICS``), made once."""
        if topic not in self._subs:
            self._subs[topic] = Subscription(self, topic)
        return self._subs[topic]

    def publication(self, topic: str) -> Publication:
        """This client's publisher of ``topic``, made once."""
        if topic not in self._pubs:
            self._pubs[topic] = Publication(self, topic)
        return self._pubs[topic]

    # -- what the rig publishes ----------------------------------------------------------
    def state(self, timeout: float | None = 2.0) -> w.RobotState | None:
        """The controller's newest RobotState (a copy), or None if none came within
        ``timeout``."""
        got = self.subscription("state").latest(timeout)
        return None if got is None else got.copy()

    def frames(self, timeout: float | None = None) -> Iterator[Received]:
        """Frames as they arrive (zero-copy samples; ``.image()`` for numpy); ends when none
        came for ``timeout`` seconds."""
        sub = self.subscription("frames")
        while (got := sub.next(timeout)) is not None:
            yield got

    def qualities(self, timeout: float | None = None) -> Iterator[w.QualityScore]:
        """Quality scores as they arrive (copies)."""
        sub = self.subscription("quality")
        while (got := sub.next(timeout)) is not None:
            yield got.copy()

    def scan_status(self, timeout: float | None = 2.0) -> w.ScanStatus | None:
        """The planner's newest ScanStatus (a copy)."""
        got = self.subscription("scan/status").latest(timeout)
        return None if got is None else got.copy()

    # -- what a client sends -------------------------------------------------------------
    def publish_quality(
        self,
        frame: Received,
        q: float,
        method: int = w.QualityMethod.Segmentation,
        probs: tuple[float, ...] = (0.0,) * w.QUALITY_CLASSES,
        model_id: int = 0,
    ) -> w.QualityScore:
        """Publishes the quality of ``frame`` as a scorer does, with the frame's capture pose
        and force; checked as ``QualityScore::validate`` (:class:`ValueError` otherwise)."""
        pub = self.publication("quality")
        f = frame.msg
        s = w.QualityScore(
            header=pub.next_header(),
            frame_seq=f.header.seq,
            frame_stamp_ns=f.header.stamp_ns,
            q=q,
            latency_ns=max(0, _now_ns() - f.header.stamp_ns),
            model_id=model_id,
            method=int(method),
            settled_at_capture=f.state.settled,
            contact_force_n=f.state.contact_force_n,
        )
        for i, p in enumerate(probs):
            s.probs[i] = p
        for i in range(3):
            s.region_pos_m[i] = f.state.region_pos_m[i]
        checks.raise_if(checks.quality_score(s))
        pub.publish(s)
        return s

    def send_target(
        self,
        x_m: float,
        y_m: float,
        force_n: float,
        max_speed_m_s: float = 0.0,
        limits: checks.TargetLimits | None = None,
    ) -> w.ProbeTarget:
        """Sends a probe target (region x, y and contact force), checked as
        ``ProbeTarget::validate`` against ``limits`` (default: the shipped config's safety
        limits; pass :func:`checks.TargetLimits.from_config` for a deployment's)."""
        pub = self.publication("target")
        t = w.ProbeTarget(header=pub.next_header(), x_m=x_m, y_m=y_m, force_n=force_n,
                          max_speed_m_s=max_speed_m_s)
        t.orientation_wxyz[0] = 1.0
        checks.raise_if(checks.probe_target(t, limits or checks.TargetLimits.shipped()))
        pub.publish(t)
        return t

    def send_command(self, kind: int, x_m: float = 0.0, y_m: float = 0.0, force_n: float = 0.0,
                     max_speed_m_s: float = 0.0) -> w.ControlCommand:
        """Sends a ControlCommand (``_wire.CommandKind``); an EStop goes on the estop topic."""
        topic = "estop" if kind == w.CommandKind.EStop else "command"
        pub = self.publication(topic)
        c = w.ControlCommand(header=pub.next_header(), kind=int(kind), x_m=x_m, y_m=y_m,
                             force_n=force_n, max_speed_m_s=max_speed_m_s)
        checks.raise_if(checks.control_command(c))
        pub.publish(c)
        return c

    def start_scan(
        self,
        max_evals: int,
        zero_prior: bool = False,
        vars: int = w.SearchVars.Xyf,
        fixed_force_n: float = 0.0,
        demos_csv: str = "",
        subject: str = "",
        wait_s: float = 10.0,
    ) -> w.ScanStatus:
        """Asks the planner for a scan and waits until it runs (or refused it:
        :class:`RuntimeError` with its reason). ``demos_csv``: demonstrations sent inline
        (default: the planner's configured file). A request not taken within ``wait_s`` is
        never started later (it carries that deadline)."""
        pub = self.publication("scan/command")
        c = w.ScanCommand(
            header=w.Header(wire_version=w.WIRE_VERSION, seq=_now_ns(), stamp_ns=_now_ns()),
            kind=int(w.ScanCommandKind.Start),
            prior=int(w.PriorKind.Zero if zero_prior else w.PriorKind.Expert),
            vars=int(vars),
            max_evals=max_evals,
            fixed_force_n=fixed_force_n,
            deadline_ns=_now_ns() + int(wait_s * 1e9),
        )
        checks.set_text(c.demos_csv, demos_csv, "demos_csv")
        checks.set_text(c.subject, subject, "subject")
        checks.raise_if(checks.scan_command(c))
        before = self.scan_status(timeout=3.0)
        if before is None:
            raise RuntimeError("no scan status: is the planner running in this namespace?")
        pub.publish(c)
        # Taken when the status shows a new scan (or says why not), as `sonoctl scan start`.
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            s = self.scan_status(timeout=0.1)
            if s is None:
                continue
            reason = checks.text(s.reason)
            newer = s.header.stamp_ns > c.header.stamp_ns
            if newer and reason.startswith(("Start rejected", "command rejected")):
                raise RuntimeError(f"the planner refused the scan: {reason}")
            if (s.scan_id != before.scan_id or newer) and s.state != w.ScanState.Idle:
                if s.state == w.ScanState.Aborted:
                    raise RuntimeError(f"the planner refused the scan: {reason}")
                return s
        raise RuntimeError(f"the planner did not take the scan within {wait_s} s (it will not start it later)")

    def stop_scan(self) -> None:
        """Asks the planner to stop the running scan."""
        pub = self.publication("scan/command")
        c = w.ScanCommand(
            header=w.Header(wire_version=w.WIRE_VERSION, seq=_now_ns(), stamp_ns=_now_ns()),
            kind=int(w.ScanCommandKind.Stop),
            deadline_ns=_now_ns() + 10_000_000_000,
        )
        pub.publish(c)

    def wait_scan(self, scan_id: int, timeout: float | None = None) -> w.ScanStatus:
        """Waits until scan ``scan_id`` is no longer running; returns its last status."""
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            s = self.scan_status(timeout=0.5)
            if s is not None and s.scan_id == scan_id and s.state != w.ScanState.Running:
                return s
            if end is not None and time.monotonic() >= end:
                raise TimeoutError(f"scan {scan_id} still running after {timeout} s")

    def close(self) -> None:
        for p in [*self._subs.values(), *self._pubs.values()]:
            p.close()
        self._subs.clear()
        self._pubs.clear()
        self._services.clear()
        self._events.clear()

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["Rig", "Received", "Subscription", "Publication", "IpcError"]
