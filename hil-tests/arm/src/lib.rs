//! The HIL world's fake arm: device-side CANopen nodes with joint dynamics and a contact model.
//!
//! What `sono-control` talks to in every hardware-in-the-loop test: six CiA 402 drives in
//! cyclic synchronous position mode and a force/torque sensor node, on any
//! [`sono_canbus::CanBus`]. Everything here is sans-I/O and takes the time as `now_us`; the
//! `sono-fake-arm` binary owns the clock and the bus.
//!
//! | module | owns |
//! |---|---|
//! | [`od`] | a drive's object dictionary (what the start-up plan writes, what can be read) |
//! | [`drive`] | [`FakeDrive`]: NMT, SDO, heartbeat, PDOs on SYNC, CiA 402, protections |
//! | [`dynamics`] | the joint model (first-order lag with a velocity limit, quick-stop ramp) |
//! | [`ft`] | [`FakeFtSensor`]: F/T samples per SYNC, tare, noise, spikes |
//! | [`contact`] | the [`Contact`] trait and the default [`FlatSpring`] |
//! | [`arm`] | [`FakeArm`]: the nodes + kinematics + contact, and the [`WorldView`] |
//! | [`faults`] | [`FaultSwitches`]: run-time fault injection on what the arm sends |
//! | [`ipc`] | the `<ns>/hil/fault` and `<ns>/hil/world` messages of the process |
//! | [`process`] | the process's loop, [`process::run`] |

pub mod arm;
pub mod contact;
pub mod drive;
pub mod dynamics;
pub mod faults;
pub mod ft;
pub mod ipc;
pub mod od;
pub mod process;

pub use arm::{ArmParams, BuildError, FakeArm, SENSOR_SLOT, StepReport, WorldView};
pub use contact::{Contact, FlatSpring};
pub use drive::{DriveFaults, DriveParams, FakeDrive};
pub use dynamics::{JointModel, JointParams};
pub use faults::{FaultSwitches, NodeMask};
pub use ft::{FakeFtSensor, FtParams};
