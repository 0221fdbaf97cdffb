//! `sono-ipc layout`: the wire layout of the messages that peers in other languages read and
//! write (the Python package `clients/python` checks its ctypes definitions against it): each
//! type's iceoryx2 type name, size, alignment and fields (offset, size), and the QoS every
//! process opens its topics with (a service opened with other settings is refused).

use core::mem::{align_of, offset_of, size_of, size_of_val};

use serde_json::{Value, json};
use sono_ipc::types::{
    CAN_BATCH_FRAMES, CAN_BUSES, CanWireBatch, CanWireFrame, Header, Qos, WIRE_VERSION, topics,
};

/// One field: name, offset, size (the size of a value of the field's type, arrays whole).
macro_rules! fields {
    ($ty:ty, $value:expr, [$($field:ident),* $(,)?]) => {{
        let v: $ty = $value;
        vec![$(json!({
            "name": stringify!($field),
            "offset": offset_of!($ty, $field),
            "size": size_of_val(&v.$field),
        })),*]
    }};
}

fn message<T>(type_name: &str, fields: Vec<Value>) -> Value {
    json!({
        "type_name": type_name,
        "size": size_of::<T>(),
        "align": align_of::<T>(),
        "fields": fields,
    })
}

fn qos(name: &str, q: Qos) -> Value {
    json!({
        "name": name,
        "max_publishers": q.max_publishers,
        "max_subscribers": q.max_subscribers,
        "subscriber_max_buffer_size": q.subscriber_max_buffer_size,
        "history_size": q.history_size,
        "max_loans": q.max_loans,
        "max_nodes": q.max_nodes,
    })
}

/// The layout document, as printed.
pub fn document() -> Value {
    let header = Header::new(0, 0);
    let frame = CanWireFrame {
        header,
        sender_id: 0,
        can_id: 0,
        dlc: 0,
        bus: 0,
        reserved: [0; 2],
        data: [0; 8],
    };
    json!({
        "wire_version": WIRE_VERSION,
        "constants": {
            "CAN_BATCH_FRAMES": CAN_BATCH_FRAMES,
            "CAN_BUSES": CAN_BUSES,
        },
        "messages": [
            message::<Header>(
                "sono::Header",
                fields!(Header, header, [wire_version, reserved, seq, stamp_ns]),
            ),
            message::<CanWireFrame>(
                "sono::CanWireFrame",
                fields!(CanWireFrame, frame, [header, sender_id, can_id, dlc, bus, reserved, data]),
            ),
            message::<CanWireBatch>(
                "sono::CanWireBatch",
                fields!(CanWireBatch, CanWireBatch::new(header), [header, len, reserved, frames]),
            ),
        ],
        "topics": [
            qos(topics::CAN_FROM_MASTER.name, topics::CAN_FROM_MASTER.qos),
            qos(topics::CAN_FROM_DEVICES.name, topics::CAN_FROM_DEVICES.qos),
        ],
    })
}

/// Prints [`document`] as JSON.
pub fn run() -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(&document())?);
    Ok(())
}
