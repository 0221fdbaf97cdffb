"""Eclipse Cyclone DDS (PyPI ``cyclonedds``) as a ROS 2 peer of ``sono-ros2-bridge``: subscribes
to the bridge's topics with the ROS 2 type names and decodes them with its own CDR, then sends an
EStop the ROS way. Prints one JSON line per topic (what it got), then ``{"estop_sent": ...}``.

Run by ``hil-tests/e2e/tests/ros2_bridge.rs``:

    python ros2_peer.py --domain D --seconds 4 [--estop]
"""

import argparse
import json
import time
from dataclasses import dataclass

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


def ros(package: str, name: str) -> str:
    return f"{package}::msg::dds_::{name}_"


@dataclass
class Time(IdlStruct, typename=ros("builtin_interfaces", "Time")):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename=ros("std_msgs", "Header")):
    stamp: Time
    frame_id: str


@dataclass
class Vector3(IdlStruct, typename=ros("geometry_msgs", "Vector3")):
    x: float64
    y: float64
    z: float64


@dataclass
class Point(IdlStruct, typename=ros("geometry_msgs", "Point")):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename=ros("geometry_msgs", "Quaternion")):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename=ros("geometry_msgs", "Pose")):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename=ros("geometry_msgs", "PoseStamped")):
    header: Header
    pose: Pose


@dataclass
class Wrench(IdlStruct, typename=ros("geometry_msgs", "Wrench")):
    force: Vector3
    torque: Vector3


@dataclass
class WrenchStamped(IdlStruct, typename=ros("geometry_msgs", "WrenchStamped")):
    header: Header
    wrench: Wrench


@dataclass
class Transform(IdlStruct, typename=ros("geometry_msgs", "Transform")):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename=ros("geometry_msgs", "TransformStamped")):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename=ros("tf2_msgs", "TFMessage")):
    transforms: sequence[TransformStamped]


@dataclass
class JointState(IdlStruct, typename=ros("sensor_msgs", "JointState")):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Image(IdlStruct, typename=ros("sensor_msgs", "Image")):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class Float64(IdlStruct, typename=ros("std_msgs", "Float64")):
    data: float64


@dataclass
class String(IdlStruct, typename=ros("std_msgs", "String")):
    data: str


@dataclass
class Empty(IdlStruct, typename=ros("std_msgs", "Empty")):
    structure_needs_at_least_one_member: uint8


RELIABLE = Policy.Reliability.Reliable(duration(seconds=1))
TOPICS = {
    "rt/sono/joint_states": (JointState, Qos(RELIABLE, Policy.History.KeepLast(10))),
    "rt/sono/wrench": (WrenchStamped, Qos(RELIABLE, Policy.History.KeepLast(10))),
    "rt/sono/probe_pose": (PoseStamped, Qos(RELIABLE, Policy.History.KeepLast(10))),
    "rt/tf": (TFMessage, Qos(RELIABLE, Policy.History.KeepLast(100))),
    "rt/sono/image": (Image, Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))),
    "rt/sono/quality": (Float64, Qos(RELIABLE, Policy.History.KeepLast(10))),
    "rt/sono/scan_status": (String, Qos(RELIABLE, Policy.Durability.TransientLocal, Policy.History.KeepLast(1))),
}


def summary(topic: str, m) -> dict:
    if isinstance(m, JointState):
        return {"names": list(m.name), "position": list(m.position), "frame": m.header.frame_id}
    if isinstance(m, WrenchStamped):
        f = m.wrench.force
        return {"force": [f.x, f.y, f.z], "frame": m.header.frame_id}
    if isinstance(m, PoseStamped):
        p, q = m.pose.position, m.pose.orientation
        return {"position": [p.x, p.y, p.z], "quaternion_xyzw": [q.x, q.y, q.z, q.w], "frame": m.header.frame_id,
                "stamp_s": m.header.stamp.sec + m.header.stamp.nanosec * 1e-9}
    if isinstance(m, TFMessage):
        t = m.transforms[0]
        return {"parent": t.header.frame_id, "child": t.child_frame_id,
                "translation": [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]}
    if isinstance(m, Image):
        return {"width": m.width, "height": m.height, "encoding": m.encoding, "step": m.step,
                "bytes": len(m.data), "sum": int(sum(m.data))}
    if isinstance(m, Float64):
        return {"data": m.data}
    if isinstance(m, String):
        return {"data": json.loads(m.data)}
    return {}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--estop", action="store_true", help="send an EStop on /sono/estop at the end")
    args = ap.parse_args()
    dp = DomainParticipant(args.domain)
    readers = {name: DataReader(dp, Topic(dp, name, ty), qos=qos) for name, (ty, qos) in TOPICS.items()}
    estop_topic = Topic(dp, "rt/sono/estop", Empty)
    writer = DataWriter(dp, estop_topic, qos=Qos(RELIABLE, Policy.History.KeepLast(10))) if args.estop else None
    counts = {name: 0 for name in TOPICS}
    last = {}
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        for name, r in readers.items():
            for m in r.take(64):
                counts[name] += 1
                last[name] = m
        time.sleep(0.01)
    now = time.time()
    for name in TOPICS:
        line = {"topic": name, "count": counts[name]}
        if name in last:
            line["last"] = summary(name, last[name])
        print(json.dumps(line), flush=True)
    print(json.dumps({"wall_s": now}), flush=True)
    if writer is not None:
        # Wait until the bridge's reader matched, then send once.
        deadline = time.monotonic() + 10
        while not writer.get_matched_subscriptions() and time.monotonic() < deadline:
            time.sleep(0.05)
        matched = len(writer.get_matched_subscriptions())
        writer.write(Empty(structure_needs_at_least_one_member=0))
        time.sleep(1.0)  # the reliable write is delivered before the writer goes
        print(json.dumps({"estop_sent": matched > 0, "matched": matched}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
