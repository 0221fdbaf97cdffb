//! `sono-control`: the hard real-time process. It owns the CAN bus, configures the CiA 402
//! drives and the force/torque sensor, and runs the hybrid force/position loop at 1 kHz:
//! read feedback -> estimate -> control law -> safety shaping -> IK -> set-points -> SYNC.
//!
//! | module | owns | real-time |
//! |---|---|---|
//! | [`settings`] | config -> parameter structs of the pure crates | start-up only |
//! | [`controller`] | the per-tick logic, no I/O | RT-safe |
//! | [`events`] | lock-free log queue | RT-safe push |
//! | [`stats`] | fixed loop-timing histograms | RT-safe record |
//! | [`fault_report`] | last 1000 ticks before a fault | RT-safe offer, non-RT write |
//! | [`run`] | threads, bus, the loop's cycle and timing, systemd | the loop thread |
//! | [`bridge`] | client IPC ports, lock-free queues to the loop | RT-safe queue ends |
//! | [`rt_alloc`] | the global allocator: the loop's small blocks from a pool, counted | RT-safe |

pub mod bridge;
pub mod controller;
pub mod events;
pub mod fault_report;
pub mod rt_alloc;
pub mod run;
pub mod settings;
pub mod signals;
pub mod stats;

pub use controller::Controller;
pub use run::{Options, RtMode, run};
pub use settings::Settings;
