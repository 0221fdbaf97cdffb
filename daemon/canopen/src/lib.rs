//! CANopen CiA 301/402 sans-I/O: frame codecs and state machines, time passed in.
//!
//! This crate owns the CAN protocol of the arm: what goes into and comes out of each 11-bit
//! frame, and the state machines that turn received frames and the current time into the next
//! frames to send. It never touches a socket, a thread or a clock: callers pass `now_us`
//! (microseconds on any monotonic clock) and move [`CanFrame`]s to and from their bus. Both sides
//! live here so that the controller (master) and the fake arm (devices) speak exactly the same
//! protocol:
//!
//! | module | master (controller) side | device (fake arm) side |
//! |---|---|---|
//! | [`frame`] | [`CanFrame`], [`NodeId`], COB-ID classification | same |
//! | [`nmt`] | NMT commands, SYNC producer frames | decode NMT / SYNC |
//! | [`emcy`] | decode EMCY | encode EMCY |
//! | [`heartbeat`] | [`heartbeat::HeartbeatConsumer`] | [`heartbeat::HeartbeatProducer`] |
//! | [`pdo`] | encode RPDO1, decode TPDO1/TPDO2, unit scaling | the reverse |
//! | [`sdo`] | [`sdo::SdoClient`] | [`sdo::SdoServer`] over an [`sdo::ObjectDictionary`] |
//! | [`startup`] | per-drive configuration sequence and its driver | (objects it writes) |
//! | [`cia402`] | statusword decoding, controlword generation | drive state machine |
//! | [`ft_sensor`] | decode and pair force/torque frames | encode them, tare command |
//! | [`message`] | one classifier `decode(frame) -> Message` | same |
//!
//! Nothing here panics on any received frame, and nothing on the cyclic path allocates: buffers
//! are fixed arrays sized by const generics. Functions meant for the 1 kHz loop say "RT-safe".

pub mod bus_load;
pub mod cia402;
pub mod emcy;
pub mod error;
pub mod frame;
pub mod ft_sensor;
pub mod heartbeat;
pub mod message;
pub mod nmt;
pub mod pdo;
pub mod sdo;
pub mod startup;

pub use error::{DecodeError, FrameError};
pub use frame::{CanFrame, CobKind, NodeId, PdoNum};
pub use message::{Message, decode};
