"""A python-can interface on the rig's shared-memory CAN buses.

``can.Bus(interface="sono", channel="rig/can")`` (the ``can.interface`` entry point this
package installs) is one endpoint on bus 0 of namespace ``rig``; ``rig/can1`` to ``rig/can3`` are
the other buses of a bus plan (``[arm] interfaces``), the same names ``sono-can`` uses. It speaks
the Rust endpoints' protocol (``daemon/canbus/src/shm.rs``): the namespace's two iceoryx2
services ``can/master`` (the bus master publishes, devices listen) and ``can/devices`` (devices
publish, everyone listens), one :class:`~sono_rig.messages.CanWireBatch` per sample, each frame
naming its sender and its bus.

``side="device"`` (the default: drives, sensors, tools, observers) sends on ``can/devices`` and
hears both directions; ``side="master"`` (a CANopen master, e.g. python-canopen's
``BaseNode402`` driving one of the fake drives) sends on ``can/master`` and hears the devices
only. Like a CAN controller, an endpoint does not receive what it sent itself (python-can's
``receive_own_messages=True`` hands sent frames back, as SocketCAN does).

All buses of a namespace and side opened in one process share one iceoryx2 node and one set of
ports (an endpoint: a namespace has room for 8), so four ``can.Bus`` objects for a four-bus plan
count once. Frames that fail the wire checks (version, identifier, length, bus) are dropped and
counted (``bus.invalid``); a gap in a sender's per-bus sequence numbers is counted as lost
frames (``bus.lost``), as the Rust endpoints do.

Not a real-time path: it polls shared memory every half millisecond while waiting.
"""

import collections
import os
import threading
import time
from typing import Any

import can

from .ipc import Namespace
from ._wire import CAN_BATCH_FRAMES, CAN_BUSES, WIRE_VERSION, CanWireBatch
from .messages import frame_problem

_POLL_S = 0.0005
_MAX_GAP = 1 << 32
_BUS_NAMES = {"can": 0, **{f"can{i}": i for i in range(1, CAN_BUSES)}}
#: Frames a bus queues for a reader that does not read (then the oldest go, counted lost).
QUEUE_FRAMES = 4096


def parse_channel(channel: str) -> tuple[str, int]:
    """``"<namespace>/can"`` -> (namespace, 0); ``can1``..``can3`` -> 1..3."""
    if not isinstance(channel, str) or channel.count("/") != 1:
        raise ValueError(
            f"channel {channel!r}: expected '<namespace>/can' or '<namespace>/can1' to "
            f"'<namespace>/can{CAN_BUSES - 1}'"
        )
    namespace, bus = channel.split("/")
    if bus not in _BUS_NAMES:
        raise ValueError(
            f"channel {channel!r}: bus {bus!r} is not one of {', '.join(_BUS_NAMES)}"
        )
    return namespace, _BUS_NAMES[bus]


class _Endpoint:
    """The ports of one (namespace, side) in this process, shared by its buses."""

    _open: dict[tuple[str, str, str | None], "_Endpoint"] = {}
    _open_lock = threading.Lock()
    _counter = 0

    @classmethod
    def get(cls, namespace: str, side: str, root_dir: str | None) -> "_Endpoint":
        with cls._open_lock:
            key = (namespace, side, root_dir)
            endpoint = cls._open.get(key)
            if endpoint is None:
                cls._counter += 1
                endpoint = cls(namespace, side, root_dir, cls._counter)
                cls._open[key] = endpoint
            endpoint.users += 1
            return endpoint

    def __init__(self, namespace: str, side: str, root_dir: str | None, counter: int):
        if side not in ("device", "master"):
            raise ValueError(f"side {side!r}: expected 'device' or 'master'")
        self.key = (namespace, side, root_dir)
        self.users = 0
        self.lock = threading.Lock()
        # pid << 16 | counter, as the Rust endpoints; 0x8000 up so it never equals theirs.
        self.sender_id = (os.getpid() << 16) | (0x8000 + (counter & 0x7FFF))
        self.ns = Namespace(namespace, f"python-can-{side}-{os.getpid()}-{counter}", root_dir)
        master = self.ns.publish_subscribe("can/master", CanWireBatch)
        devices = self.ns.publish_subscribe("can/devices", CanWireBatch)
        self.publisher = (master if side == "master" else devices).publisher_builder().create()
        self.subscribers = [devices.subscriber_builder().create()]
        if side == "device":
            self.subscribers.append(master.subscriber_builder().create())
        self._services = (master, devices)
        self.queues: dict[int, collections.deque] = {}
        self.batch_seq = 0
        self.frame_seq = [0] * CAN_BUSES
        self.expected: dict[tuple[int, int], int] = {}
        self.invalid = 0
        self.lost = 0

    def register(self, bus: int) -> collections.deque:
        with self.lock:
            return self.queues.setdefault(bus, collections.deque())

    def release(self) -> None:
        with _Endpoint._open_lock:
            self.users -= 1
            if self.users > 0:
                return
            _Endpoint._open.pop(self.key, None)
        with self.lock:
            for port in [self.publisher, *self.subscribers]:
                port.delete()
            self.subscribers = []
            self.queues.clear()
            self.ns = None
            self._services = None

    def send(self, bus: int, can_id: int, data: bytes) -> None:
        with self.lock:
            now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            batch = CanWireBatch()
            batch.header.wire_version = WIRE_VERSION
            batch.header.seq = self.batch_seq
            batch.header.stamp_ns = now
            self.batch_seq += 1
            batch.len = 1
            f = batch.frames[0]
            f.header.wire_version = WIRE_VERSION
            f.header.seq = self.frame_seq[bus]
            f.header.stamp_ns = now
            self.frame_seq[bus] += 1
            f.sender_id = self.sender_id
            f.can_id = can_id
            f.dlc = len(data)
            f.bus = bus
            for i, b in enumerate(data):
                f.data[i] = b
            sample = self.publisher.loan_uninit()
            sample.write_payload(batch).send()

    def poll(self) -> None:
        """Moves every received frame to its bus's queue."""
        with self.lock:
            for sub in self.subscribers:
                while True:
                    sample = sub.receive()
                    if sample is None:
                        break
                    self._take(sample.payload().contents)
                    sample.delete()

    def _take(self, batch: CanWireBatch) -> None:
        if batch.header.wire_version != WIRE_VERSION or batch.len > CAN_BATCH_FRAMES:
            self.invalid += 1
            return
        for i in range(batch.len):
            f = batch.frames[i]
            if frame_problem(f) is not None:
                self.invalid += 1
                continue
            if f.sender_id == self.sender_id:
                continue
            key = (f.sender_id, f.bus)
            expected = self.expected.get(key)
            if expected is not None and 0 < f.header.seq - expected <= _MAX_GAP:
                self.lost += f.header.seq - expected
            self.expected[key] = f.header.seq + 1
            queue = self.queues.get(f.bus)
            if queue is None:
                continue
            if len(queue) >= QUEUE_FRAMES:
                queue.popleft()
                self.lost += 1
            queue.append((f.can_id, bytes(f.data[: f.dlc]), f.header.stamp_ns))


class SonoCanBus(can.BusABC):
    """One bus of a namespace's shared-memory CAN buses, as a python-can bus."""

    def __init__(
        self,
        channel: Any = None,
        side: str = "device",
        root_dir: str | None = None,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ):
        namespace, self._bus = parse_channel(channel)
        self._endpoint = _Endpoint.get(namespace, side, root_dir)
        self._queue = self._endpoint.register(self._bus)
        self._own = collections.deque() if receive_own_messages else None
        self.channel_info = f"sono shared-memory CAN {channel} ({side})"
        self._channel = channel
        super().__init__(channel=channel, **kwargs)

    @property
    def invalid(self) -> int:
        """Frames dropped for failing the wire checks, on this endpoint."""
        return self._endpoint.invalid

    @property
    def lost(self) -> int:
        """Frames known lost (sequence gaps, a full queue), on this endpoint."""
        return self._endpoint.lost

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_extended_id or msg.arbitration_id > 0x7FF:
            raise can.CanOperationError(
                f"{self._channel}: identifier {msg.arbitration_id:#x} is not an 11-bit "
                "identifier (the rig's buses are classic CAN, base frames)"
            )
        if msg.is_fd or msg.is_remote_frame or msg.is_error_frame:
            raise can.CanOperationError(
                f"{self._channel}: only classic data frames are carried (no FD, remote or "
                "error frames)"
            )
        data = bytes(msg.data)
        if len(data) > 8:
            raise can.CanOperationError(f"{self._channel}: {len(data)} data bytes, at most 8")
        self._endpoint.send(self._bus, msg.arbitration_id, data)
        if self._own is not None:
            self._own.append((msg.arbitration_id, data, time.clock_gettime_ns(time.CLOCK_MONOTONIC)))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if self._own:
                return self._message(*self._own.popleft()), False
            self._endpoint.poll()
            if self._queue:
                return self._message(*self._queue.popleft()), False
            if deadline is not None and time.monotonic() >= deadline:
                return None, False
            time.sleep(_POLL_S)

    def _message(self, can_id: int, data: bytes, stamp_ns: int) -> can.Message:
        return can.Message(
            timestamp=stamp_ns / 1e9,
            arbitration_id=can_id,
            is_extended_id=False,
            data=data,
            channel=self._channel,
        )

    def shutdown(self) -> None:
        if self._endpoint is not None:
            self._endpoint.release()
            self._endpoint = None
        super().shutdown()
