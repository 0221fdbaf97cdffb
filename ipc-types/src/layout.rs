//! The wire layout of every message, as data, for peers in other languages: each type's
//! iceoryx2 type name, size, alignment and fields (offset, element type, count), the wire
//! enums with their codes, the constants and every topic's QoS. `sono-ipc layout` prints it as
//! JSON and as the Python module `clients/python/sono_rig/_wire.py` (generated, checked in, and
//! compared with a fresh generation by the tests), so a change to a message here changes the
//! Python definitions or breaks a test.
//!
//! The field lists are written out below; [`tests`] proves them complete: the fields of each
//! type tile it from offset 0 to its size without a gap, each as large as its element type
//! times its count (every message is laid out without implicit padding).

use core::mem::{align_of, offset_of, size_of};

use crate::{
    CAN_BATCH_FRAMES, CAN_BUSES, CanWireBatch, CanWireFrame, CommandKind, ContactPhase,
    ControlCommand, ControlMode, DEMOS_CSV_BYTES, FRAME_MAX_SIDE, FRAME_PIXEL_CAPACITY, FixedStr,
    FrameSource, Header, LoopStats, MAX_JOINTS, MIN_MOVE_SPEED_M_S, Percentiles, PriorKind,
    ProbeTarget, QUALITY_CLASSES, Qos, QualityMethod, QualityScore, REJECT_REASONS, RejectReason,
    RobotState, ScanCommand, ScanCommandKind, ScanState, ScanStatus, SearchVars, SensorAxes,
    UsFrame, WIRE_VERSION, topics,
};

/// One field of a message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// Its name in Rust (and in every generated definition).
    pub name: &'static str,
    /// Byte offset from the start of the message.
    pub offset: usize,
    /// Element type: a primitive (`u8`, `u16`, `u32`, `u64`, `f64`) or another type of
    /// [`types`] by name.
    pub ty: &'static str,
    /// Elements (1 for a scalar, the length of an array).
    pub count: usize,
}

/// One message type (or a type nested in one).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TypeLayout {
    /// The Rust type's name (`FixedStr<256>` is `FixedStr256`).
    pub name: &'static str,
    /// Its iceoryx2 type name (`#[type_name]`), for the types sent as a sample's payload.
    pub type_name: Option<&'static str>,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// Fields in declaration (and offset) order.
    pub fields: Vec<Field>,
}

/// A wire enum: its name and every variant's name and code.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EnumLayout {
    /// The Rust enum's name.
    pub name: &'static str,
    /// (variant, code), in code order.
    pub variants: Vec<(String, u32)>,
}

/// A topic: its name in the namespace, its message type and the QoS every process opens it
/// with (iceoryx2 refuses to open a service with other settings).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicLayout {
    /// Topic name (`state`, `can/master`, ...).
    pub name: &'static str,
    /// The message type's name (a [`TypeLayout::name`]).
    pub message: &'static str,
    /// Its QoS.
    pub qos: Qos,
    /// Whether publishers wake the topic's listeners (`<ns>/<topic>/event`).
    pub wakeup: bool,
}

/// The size of a primitive element type.
pub fn primitive_size(ty: &str) -> Option<usize> {
    match ty {
        "u8" => Some(1),
        "u16" => Some(2),
        "u32" | "f32" => Some(4),
        "u64" | "f64" => Some(8),
        _ => None,
    }
}

macro_rules! layout {
    ($ty:ty, $name:expr, $type_name:expr, [$($field:ident : $fty:literal $(* $count:expr)?),* $(,)?]) => {
        TypeLayout {
            name: $name,
            type_name: $type_name,
            size: size_of::<$ty>(),
            align: align_of::<$ty>(),
            fields: vec![$(Field {
                name: stringify!($field),
                offset: offset_of!($ty, $field),
                ty: $fty,
                count: 1 $(* 0 + $count)?,
            }),*],
        }
    };
}

fn fixed_str<const N: usize>(name: &'static str) -> TypeLayout {
    // FixedStr's fields are private to its module, which gives their offsets.
    let field = |name, offset, ty, count| Field {
        name,
        offset,
        ty,
        count,
    };
    TypeLayout {
        name,
        type_name: None,
        size: size_of::<FixedStr<N>>(),
        align: align_of::<FixedStr<N>>(),
        fields: vec![
            field("len", FixedStr::<N>::LEN_OFFSET, "u32", 1),
            field("bytes", FixedStr::<N>::BYTES_OFFSET, "u8", N),
        ],
    }
}

/// Every type that travels, nested types first.
pub fn types() -> Vec<TypeLayout> {
    vec![
        layout!(Header, "Header", Some("sono::Header"), [
            wire_version: "u32", reserved: "u32", seq: "u64", stamp_ns: "u64",
        ]),
        layout!(Percentiles, "Percentiles", None, [p50_ns: "u64", p99_ns: "u64", max_ns: "u64"]),
        layout!(LoopStats, "LoopStats", None, [
            ticks: "u64", period_ns: "u64", last_period_ns: "u64", worst_period_ns: "u64",
            late_ticks: "u64", longest_late_run: "u64", wake_latency: "Percentiles",
            compute: "Percentiles", heap_allocations: "u64", states_dropped: "u64",
        ]),
        layout!(RobotState, "RobotState", Some("sono::RobotState"), [
            header: "Header", mode: "u32", phase: "u32", fault_bits: "u32", settled: "u32",
            joint_count: "u32", last_reject_reason: "u32", tool_pos_m: "f64" * 3,
            tool_quat_wxyz: "f64" * 4, region_pos_m: "f64" * 3, force_n: "f64" * 3,
            torque_nm: "f64" * 3, contact_force_n: "f64", sensor_axes_angle_deg: "f64",
            target_seq: "u64", target_x_m: "f64", target_y_m: "f64", target_force_n: "f64",
            joint_pos_rad: "f64" * MAX_JOINTS, joint_vel_rad_s: "f64" * MAX_JOINTS,
            rejected: "u32" * REJECT_REASONS, sensor_axes: "u32", sensor_tares: "u32",
            sensor_tare_failures: "u32", held: "u32", reserved: "u32",
            bus_load_permille: "u16" * 4, loop_stats: "LoopStats",
        ]),
        layout!(UsFrame, "UsFrame", Some("sono::UsFrame"), [
            header: "Header", width: "u32", height: "u32", source: "u32", reserved: "u32",
            pixel_spacing_m: "f64" * 2, gain_db: "f64", state: "RobotState",
            pixels: "u8" * FRAME_PIXEL_CAPACITY,
        ]),
        layout!(ProbeTarget, "ProbeTarget", Some("sono::ProbeTarget"), [
            header: "Header", x_m: "f64", y_m: "f64", force_n: "f64", max_speed_m_s: "f64",
            orientation_wxyz: "f64" * 4, has_orientation: "u32", reserved: "u32",
        ]),
        layout!(ControlCommand, "ControlCommand", Some("sono::ControlCommand"), [
            header: "Header", kind: "u32", reserved: "u32", x_m: "f64", y_m: "f64",
            force_n: "f64", max_speed_m_s: "f64",
        ]),
        layout!(QualityScore, "QualityScore", Some("sono::QualityScore"), [
            header: "Header", frame_seq: "u64", frame_stamp_ns: "u64", q: "f64",
            probs: "f64" * QUALITY_CLASSES, latency_ns: "u64", model_id: "u64", method: "u32",
            settled_at_capture: "u32", region_pos_m: "f64" * 3, contact_force_n: "f64",
        ]),
        fixed_str::<32>("FixedStr32"),
        fixed_str::<128>("FixedStr128"),
        fixed_str::<256>("FixedStr256"),
        fixed_str::<DEMOS_CSV_BYTES>("FixedStr8192"),
        layout!(ScanCommand, "ScanCommand", Some("sono::ScanCommand"), [
            header: "Header", kind: "u32", prior: "u32", vars: "u32", max_evals: "u32",
            fixed_force_n: "f64", deadline_ns: "u64", demos_path: "FixedStr256",
            demos_csv: "FixedStr8192", subject: "FixedStr32", reserved: "u32",
        ]),
        layout!(ScanStatus, "ScanStatus", Some("sono::ScanStatus"), [
            header: "Header", scan_id: "u64", state: "u32", iteration: "u32", max_evals: "u32",
            vars: "u32", best_q: "f64", best_pose: "f64" * 3, current_target: "f64" * 3,
            reason: "FixedStr128", reserved: "u32",
        ]),
        layout!(CanWireFrame, "CanWireFrame", Some("sono::CanWireFrame"), [
            header: "Header", sender_id: "u64", can_id: "u32", dlc: "u8", bus: "u8",
            reserved: "u8" * 2, data: "u8" * 8,
        ]),
        layout!(CanWireBatch, "CanWireBatch", Some("sono::CanWireBatch"), [
            header: "Header", len: "u32", reserved: "u32", frames: "CanWireFrame" * CAN_BATCH_FRAMES,
        ]),
    ]
}

fn wire_enum<E: Copy + core::fmt::Debug + crate::WireEnum>(
    name: &'static str,
    all: &[E],
) -> EnumLayout {
    EnumLayout {
        name,
        variants: all.iter().map(|v| (format!("{v:?}"), v.code())).collect(),
    }
}

/// Every wire enum.
pub fn enums() -> Vec<EnumLayout> {
    vec![
        wire_enum("ControlMode", ControlMode::ALL),
        wire_enum("ContactPhase", ContactPhase::ALL),
        wire_enum("RejectReason", RejectReason::ALL),
        wire_enum("SensorAxes", SensorAxes::ALL),
        wire_enum("CommandKind", CommandKind::ALL),
        wire_enum("FrameSource", FrameSource::ALL),
        wire_enum("QualityMethod", QualityMethod::ALL),
        wire_enum("PriorKind", PriorKind::ALL),
        wire_enum("SearchVars", SearchVars::ALL),
        wire_enum("ScanCommandKind", ScanCommandKind::ALL),
        wire_enum("ScanState", ScanState::ALL),
    ]
}

/// The constants a peer needs, integer ones (name, value).
pub fn integer_constants() -> Vec<(&'static str, u64)> {
    vec![
        ("WIRE_VERSION", u64::from(WIRE_VERSION)),
        ("CAN_BATCH_FRAMES", CAN_BATCH_FRAMES as u64),
        ("CAN_BUSES", CAN_BUSES as u64),
        ("FRAME_MAX_SIDE", u64::from(FRAME_MAX_SIDE)),
        ("FRAME_PIXEL_CAPACITY", FRAME_PIXEL_CAPACITY as u64),
        ("MAX_JOINTS", MAX_JOINTS as u64),
        ("REJECT_REASONS", REJECT_REASONS as u64),
        ("QUALITY_CLASSES", QUALITY_CLASSES as u64),
        ("DEMOS_CSV_BYTES", DEMOS_CSV_BYTES as u64),
    ]
}

/// The constants a peer needs, real ones (name, value).
pub fn real_constants() -> Vec<(&'static str, f64)> {
    vec![("MIN_MOVE_SPEED_M_S", MIN_MOVE_SPEED_M_S)]
}

/// The fault bits of `RobotState::fault_bits` (bit, name).
pub fn fault_bits() -> Vec<(u32, &'static str)> {
    crate::FAULT_BITS.to_vec()
}

/// Every topic.
pub fn topics() -> Vec<TopicLayout> {
    macro_rules! topic {
        ($t:expr, $message:literal) => {
            TopicLayout {
                name: $t.name,
                message: $message,
                qos: $t.qos,
                wakeup: $t.wakeup,
            }
        };
    }
    vec![
        topic!(topics::STATE, "RobotState"),
        topic!(topics::TARGET, "ProbeTarget"),
        topic!(topics::COMMAND, "ControlCommand"),
        topic!(topics::ESTOP, "ControlCommand"),
        topic!(topics::FRAMES, "UsFrame"),
        topic!(topics::QUALITY, "QualityScore"),
        topic!(topics::SCAN_STATUS, "ScanStatus"),
        topic!(topics::SCAN_COMMAND, "ScanCommand"),
        topic!(topics::CAN_FROM_MASTER, "CanWireBatch"),
        topic!(topics::CAN_FROM_DEVICES, "CanWireBatch"),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fields_of_every_type_tile_it_exactly() {
        let all = types();
        let size_of_ty = |ty: &str| {
            primitive_size(ty)
                .or_else(|| all.iter().find(|t| t.name == ty).map(|t| t.size))
                .unwrap_or_else(|| panic!("unknown element type {ty}"))
        };
        for t in &all {
            let mut end = 0;
            for f in &t.fields {
                assert_eq!(
                    f.offset, end,
                    "{}.{}: a gap or an unlisted field before it",
                    t.name, f.name
                );
                end = f.offset + size_of_ty(f.ty) * f.count;
            }
            assert_eq!(
                end, t.size,
                "{}: fields end at {end}, the type is {} bytes",
                t.name, t.size
            );
        }
    }

    #[test]
    fn every_topic_names_a_listed_type_and_nested_types_come_first() {
        let all = types();
        for topic in topics() {
            let t = all.iter().find(|t| t.name == topic.message).unwrap();
            assert!(t.type_name.is_some(), "{} travels as a payload", t.name);
        }
        for (i, t) in all.iter().enumerate() {
            for f in &t.fields {
                if primitive_size(f.ty).is_none() {
                    let j = all.iter().position(|u| u.name == f.ty).unwrap();
                    assert!(j < i, "{} uses {} before it is defined", t.name, f.ty);
                }
            }
        }
    }
}
