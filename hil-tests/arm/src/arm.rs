//! The whole fake arm: six [`FakeDrive`]s, a [`FakeFtSensor`], a [`Contact`] model and the
//! arm's kinematics, with fault injection on everything it sends, and the [`WorldView`] that
//! the rest of the HIL world (the image renderer) reads.
//!
//! One world state feeds both: the joint positions the drives report are the positions the
//! forward kinematics turn into the probe tip, the contact force that tip produces is what the
//! F/T sensor measures, and the same tip pose and force are what [`FakeArm::world`] hands to
//! the renderer. Nothing is computed twice.
//!
//! Per frame ([`FakeArm::on_frame`]): every node sees every frame (like a bus). A SYNC first
//! releases delayed feedback, then the drives apply their set-points and sample their TPDOs,
//! then the world (tip, force) is updated from the new joint positions, then the sensor samples
//! it. [`FakeArm::poll`] advances time (heartbeats, watchdogs, dynamics) without a frame.
//! Frames to send collect in an outbox; [`FakeArm::step`] does receive-all / poll / send-all on
//! a [`CanBus`].

use core::time::Duration;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sono_canbus::{BusError, CanBus};
use sono_canopen::cia402::DriveState;
use sono_canopen::frame::{CobKind, PdoNum};
use sono_canopen::nmt::NmtState;
use sono_canopen::pdo::PositionScale;
use sono_canopen::{CanFrame, NodeId};
use sono_motion::kinematics::{DhJoint, JOINTS, JointLimit, JointVector};
use sono_rt_config::Config;

use crate::contact::{Contact, FlatSpring};
use crate::drive::{DriveFaults, DriveParams, FakeDrive};
use crate::faults::{FaultSwitches, MAX_DELAY_CYCLES, NodeMask};
use crate::ft::{FakeFtSensor, FtParams};

/// Node slot of the F/T sensor in [`NodeMask`] and in per-node arrays (drives are 0..6).
pub const SENSOR_SLOT: usize = JOINTS;
/// Most frames one [`FakeArm::step`] takes from the bus before it polls and sends.
pub const MAX_FRAMES_PER_STEP: usize = 4096;
/// Lateral speed at which friction reaches 76 % (tanh(1)) of `mu * F`, m/s: smooths the sign
/// of Coulomb friction so that a resting probe feels none.
const FRICTION_SPEED_M_S: f64 = 0.001;

/// Why an arm cannot be built from a configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// A per-joint list does not have six entries.
    #[error("{key}: expected {JOINTS} entries, got {got}")]
    JointCount {
        /// Config key.
        key: &'static str,
        /// Entries found.
        got: usize,
    },
    /// A node id outside 1..=127.
    #[error("{key}: node id {id} is outside 1..=127")]
    BadNodeId {
        /// Config key.
        key: &'static str,
        /// The id.
        id: u8,
    },
    /// Counts per revolution of 0.
    #[error("arm.counts_per_rev must be positive")]
    ZeroCountsPerRev,
}

/// Everything a [`FakeArm`] is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmParams {
    /// The drives, base to wrist.
    pub drives: [DriveParams; JOINTS],
    /// The F/T sensor.
    pub ft: FtParams,
    /// Kinematics (DH, limits, flange to probe tip).
    pub kinematics: sono_motion::Arm,
    /// Corner of the scan region in the base frame, m: region = base - origin.
    pub region_origin_m: [f64; 3],
    /// Lateral (Coulomb) friction coefficient between probe and surface; Fx/Fy = mu * F.
    pub friction_coeff: f64,
    /// How the F/T sensor is really mounted: its axes in the tool frame (a reading in sensor
    /// axes is `ft_mount⁻¹ *` the force in tool axes). From the config's
    /// `[kinematics] ft_sensor_rpy_deg`; set otherwise to rehearse a sensor mounted other than
    /// the config says.
    pub ft_mount: UnitQuaternion<f64>,
    /// Seed of the fault-injection RNG (frame drops).
    pub fault_seed: u64,
    /// The bus (index into `[arm] interfaces`) of each node: the drives, then the sensor.
    pub node_buses: [usize; JOINTS + 1],
}

fn six<T: Copy>(key: &'static str, v: &[T]) -> Result<[T; JOINTS], BuildError> {
    v.try_into()
        .map_err(|_| BuildError::JointCount { key, got: v.len() })
}

fn node(key: &'static str, id: u8) -> Result<NodeId, BuildError> {
    NodeId::new(id).map_err(|_| BuildError::BadNodeId { key, id })
}

impl ArmParams {
    /// The fake arm a deployment file describes: node ids, counts per revolution and heartbeat
    /// period from `[arm]` (the heartbeat already runs before the start-up writes 0x1017, so a
    /// controller that watches early does not see a silent node), kinematics and the start pose
    /// (`home_joints_rad`) from `[kinematics]`. The rest are the library defaults
    /// ([`DriveParams::new`], [`FtParams::new`], friction 0.1, fault seed 1), the sensor
    /// mounted as `ft_sensor_rpy_deg` says.
    pub fn from_config(cfg: &Config) -> Result<Self, BuildError> {
        let k = &cfg.kinematics;
        let ids = six("arm.drive_node_ids", &cfg.arm.drive_node_ids)?;
        let home = six("kinematics.home_joints_rad", &k.home_joints_rad)?;
        let d = six("kinematics.dh_d_m", &k.dh_d_m)?;
        let a = six("kinematics.dh_a_m", &k.dh_a_m)?;
        let alpha = six("kinematics.dh_alpha_rad", &k.dh_alpha_rad)?;
        let off = six("kinematics.dh_theta_offset_rad", &k.dh_theta_offset_rad)?;
        let lo = six("kinematics.joint_min_rad", &k.joint_min_rad)?;
        let hi = six("kinematics.joint_max_rad", &k.joint_max_rad)?;
        let scale =
            PositionScale::new(cfg.arm.counts_per_rev).map_err(|_| BuildError::ZeroCountsPerRev)?;
        let mut drives = [DriveParams::new(node("arm.drive_node_ids", 1)?, scale); JOINTS];
        for (j, p) in drives.iter_mut().enumerate() {
            *p = DriveParams {
                initial_position_rad: home[j],
                heartbeat_ms: cfg.arm.heartbeat_producer_ms,
                ..DriveParams::new(node("arm.drive_node_ids", ids[j])?, scale)
            };
        }
        let ft = FtParams {
            heartbeat_ms: cfg.arm.heartbeat_producer_ms,
            ..FtParams::new(node("arm.ft_sensor_node_id", cfg.arm.ft_sensor_node_id)?)
        };
        let dh = core::array::from_fn(|i| DhJoint::new(d[i], a[i], alpha[i], off[i]));
        let limits = core::array::from_fn(|i| JointLimit::new(lo[i], hi[i]));
        let tool = Isometry3::from_parts(
            Translation3::from(Vector3::from(k.tool_offset_m)),
            UnitQuaternion::identity(),
        );
        Ok(Self {
            drives,
            ft,
            kinematics: sono_motion::Arm::with_tool(dh, limits, tool),
            region_origin_m: k.region_origin_m,
            friction_coeff: 0.1,
            ft_mount: sono_motion::sensor_axes::mounting(k.ft_sensor_rpy_deg),
            fault_seed: 1,
            node_buses: core::array::from_fn(|slot| {
                let bus = if slot < JOINTS {
                    cfg.arm.drive_buses.get(slot).copied()
                } else {
                    Some(cfg.arm.ft_sensor_bus)
                };
                usize::from(bus.unwrap_or(0))
            }),
        })
    }
}

/// A snapshot of the simulated world: what the arm's nodes report and what the images show.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldView {
    /// Time of the snapshot, us (the arm's clock).
    pub time_us: u64,
    /// Actual joint positions, rad.
    pub joints_rad: [f64; JOINTS],
    /// Actual joint velocities, rad/s.
    pub joint_velocities_rad_s: [f64; JOINTS],
    /// Probe tip position in the region frame, m (z = 0 on the surface, up).
    pub tip_region_m: [f64; 3],
    /// Probe tip velocity, m/s (region = base axes).
    pub tip_velocity_m_s: [f64; 3],
    /// Probe orientation: rotation from tool frame to region (= base) axes, as a unit
    /// quaternion `[w, x, y, z]`; tool z is the probe axis, into the tissue.
    pub tool_quat_wxyz: [f64; 4],
    /// Normal contact force, N (>= 0).
    pub contact_force_n: f64,
    /// Depth of the tip below the surface, m (0 out of contact).
    pub penetration_m: f64,
    /// The true force on the sensor in its own axes (the tool frame turned by
    /// [`ArmParams::ft_mount`]), N (before offset, noise and bias).
    pub sensor_force_n: [f64; 3],
    /// CiA 402 state of each drive.
    pub drive_states: [DriveState; JOINTS],
    /// NMT state of each drive.
    pub drive_nmt: [NmtState; JOINTS],
    /// Fault and lost-communication flags of each drive.
    pub drive_faults: [DriveFaults; JOINTS],
    /// NMT state of the F/T sensor.
    pub sensor_nmt: NmtState,
    /// Whether the sensor has a tare applied.
    pub sensor_bias_active: bool,
}

impl WorldView {
    /// Probe tip in the region frame, m.
    pub fn tip_region_m(&self) -> [f64; 3] {
        self.tip_region_m
    }

    /// Normal contact force, N.
    pub fn contact_force_n(&self) -> f64 {
        self.contact_force_n
    }

    /// Whether the probe touches the surface.
    pub fn in_contact(&self) -> bool {
        self.penetration_m > 0.0
    }

    /// Whether any drive is in Fault or Fault reaction active.
    pub fn any_drive_fault(&self) -> bool {
        self.drive_states.iter().any(|s| s.is_fault())
    }
}

/// What one [`FakeArm::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepReport {
    /// Frames received and processed.
    pub received: usize,
    /// Frames sent.
    pub sent: usize,
    /// Receive or send errors that only reported a loss (overrun, TX full, ...).
    pub bus_reports: usize,
    /// SYNCs among the received frames.
    pub syncs: usize,
}

#[derive(Debug, Clone, Copy)]
struct Delayed {
    release_at_sync: u64,
    frame: CanFrame,
}

/// The fake arm: drives, sensor, contact, kinematics and fault injection.
pub struct FakeArm<C: Contact = FlatSpring> {
    params: ArmParams,
    drives: [FakeDrive; JOINTS],
    ft: FakeFtSensor,
    contact: C,
    faults: FaultSwitches,
    rng: ChaCha8Rng,
    frozen: [[Option<CanFrame>; 4]; JOINTS + 1],
    delayed: std::collections::VecDeque<Delayed>,
    syncs: u64,
    world: WorldView,
    scratch: Vec<CanFrame>,
    outbox: Vec<CanFrame>,
}

impl<C: Contact> core::fmt::Debug for FakeArm<C> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("FakeArm")
            .field("world", &self.world)
            .field("faults", &self.faults)
            .finish()
    }
}

impl FakeArm<FlatSpring> {
    /// The arm of a deployment file, pressing on the default [`FlatSpring`].
    pub fn from_config(cfg: &Config) -> Result<Self, BuildError> {
        Ok(Self::new(
            ArmParams::from_config(cfg)?,
            FlatSpring::default(),
        ))
    }
}

impl<C: Contact> FakeArm<C> {
    /// An arm from its parameters and a contact model. Allocates its buffers (not RT-safe).
    pub fn new(params: ArmParams, contact: C) -> Self {
        let drives = params.drives.map(FakeDrive::new);
        let ft = FakeFtSensor::new(params.ft);
        let q: [f64; JOINTS] = core::array::from_fn(|j| drives[j].position_rad());
        let mut arm = Self {
            rng: ChaCha8Rng::seed_from_u64(params.fault_seed),
            drives,
            ft,
            contact,
            faults: FaultSwitches::default(),
            frozen: [[None; 4]; JOINTS + 1],
            delayed: std::collections::VecDeque::with_capacity(
                (MAX_DELAY_CYCLES as usize + 1) * 2 * (JOINTS + 1),
            ),
            syncs: 0,
            world: WorldView {
                time_us: 0,
                joints_rad: q,
                joint_velocities_rad_s: [0.0; JOINTS],
                tip_region_m: [0.0; 3],
                tip_velocity_m_s: [0.0; 3],
                tool_quat_wxyz: [1.0, 0.0, 0.0, 0.0],
                contact_force_n: 0.0,
                penetration_m: 0.0,
                sensor_force_n: [0.0; 3],
                drive_states: [DriveState::SwitchOnDisabled; JOINTS],
                drive_nmt: [NmtState::BootUp; JOINTS],
                drive_faults: [DriveFaults::default(); JOINTS],
                sensor_nmt: NmtState::BootUp,
                sensor_bias_active: false,
            },
            scratch: Vec::with_capacity(64),
            outbox: Vec::with_capacity(1024),
            params,
        };
        arm.update_world(0);
        arm
    }

    /// The parameters it was built with.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// The drive of joint `joint` (0..6).
    pub fn drive(&self, joint: usize) -> Option<&FakeDrive> {
        self.drives.get(joint)
    }

    /// The drive of joint `joint` (0..6), to change its dynamics (see
    /// [`FakeDrive::set_joint_params`]).
    pub fn drive_mut(&mut self, joint: usize) -> Option<&mut FakeDrive> {
        self.drives.get_mut(joint)
    }

    /// The F/T sensor.
    pub fn sensor(&self) -> &FakeFtSensor {
        &self.ft
    }

    /// The contact model.
    pub fn contact(&self) -> &C {
        &self.contact
    }

    /// The fault switches now in force.
    pub fn faults(&self) -> &FaultSwitches {
        &self.faults
    }

    /// Sets fault switches; they act from the next frame on. Turning the freeze off forgets
    /// the frozen frames; a delay of 0 releases held frames at the next SYNC.
    pub fn faults_mut(&mut self) -> &mut FaultSwitches {
        &mut self.faults
    }

    /// The world now (as of the last frame or poll).
    pub fn world(&self) -> WorldView {
        self.world
    }

    /// Probe tip in the region frame, m.
    pub fn tip_region_m(&self) -> [f64; 3] {
        self.world.tip_region_m
    }

    /// Normal contact force, N.
    pub fn contact_force_n(&self) -> f64 {
        self.world.contact_force_n
    }

    /// Adds `extra_n` to the sensor's Fz for `duration_ms` from `now_us` (fault injection).
    pub fn inject_force_spike(&mut self, extra_n: f64, duration_ms: f64, now_us: u64) {
        let dur_us = if duration_ms.is_finite() {
            (duration_ms.max(0.0) * 1000.0) as u64
        } else {
            0
        };
        self.ft.spike(extra_n, now_us.saturating_add(dur_us));
    }

    /// Raises a fault with EMCY `error_code` on the drive of `joint` (fault injection);
    /// ignored for a joint that does not exist.
    pub fn inject_drive_fault(&mut self, joint: usize, error_code: u16, now_us: u64) {
        let mut scratch = core::mem::take(&mut self.scratch);
        if let Some(d) = self.drives.get_mut(joint) {
            d.inject_fault(error_code, now_us, &mut scratch);
        }
        self.emit(joint, &mut scratch);
        self.scratch = scratch;
        self.update_world(now_us);
    }

    /// Takes in one received frame at `now_us`, every node hearing it (one bus). RT-safe while
    /// the outbox has room (it is emptied by [`drain_outbox`](Self::drain_outbox) or
    /// [`step`](Self::step)).
    pub fn on_frame(&mut self, frame: &CanFrame, now_us: u64) {
        self.on_frame_from(frame, None, now_us);
    }

    /// As [`FakeArm::on_frame`], for a frame that came on bus `bus` of a bus plan: only the
    /// nodes on that bus ([`ArmParams::node_buses`]) hear it (`None`: every node). A SYNC
    /// counts as the cycle's once, on the lowest bus that carries a node.
    pub fn on_frame_from(&mut self, frame: &CanFrame, bus: Option<usize>, now_us: u64) {
        self.apply_switches();
        let hears =
            |slot: usize, params: &ArmParams| bus.is_none_or(|b| params.node_buses[slot] == b);
        let first_bus = self.params.node_buses.iter().copied().min().unwrap_or(0);
        let is_sync = frame.kind() == CobKind::Sync;
        if is_sync && bus.is_none_or(|b| b == first_bus) {
            self.syncs += 1;
            self.release_delayed(false);
        }
        let mut scratch = core::mem::take(&mut self.scratch);
        for j in 0..JOINTS {
            if hears(j, &self.params) {
                self.drives[j].on_frame(frame, now_us, &mut scratch);
                self.emit(j, &mut scratch);
            }
        }
        self.update_world(now_us);
        if hears(SENSOR_SLOT, &self.params) {
            self.ft.on_frame(frame, now_us, &mut scratch);
            self.emit(SENSOR_SLOT, &mut scratch);
        }
        self.scratch = scratch;
    }

    /// Whether a SYNC that came on `bus` is the cycle's (the lowest bus carrying a node; any
    /// SYNC of a single bus, `None`).
    pub fn is_cycle_bus(&self, bus: Option<usize>) -> bool {
        bus.is_none_or(|b| self.params.node_buses.iter().copied().min().unwrap_or(0) == b)
    }

    /// Advances time to `now_us` without a frame: boot-up, heartbeats, watchdogs, dynamics.
    /// Call it at least once per cycle. RT-safe while the outbox has room.
    pub fn poll(&mut self, now_us: u64) {
        self.apply_switches();
        if self.faults.delay_cycles == 0 {
            self.release_delayed(true);
        }
        let mut scratch = core::mem::take(&mut self.scratch);
        for j in 0..JOINTS {
            self.drives[j].poll(now_us, &mut scratch);
            self.emit(j, &mut scratch);
        }
        self.ft.poll(now_us, &mut scratch);
        self.emit(SENSOR_SLOT, &mut scratch);
        self.scratch = scratch;
        self.update_world(now_us);
    }

    /// The frames waiting to be sent, oldest first; they leave the outbox.
    pub fn drain_outbox(&mut self) -> std::vec::Drain<'_, CanFrame> {
        self.outbox.drain(..)
    }

    /// Receives every frame waiting on `bus` (up to [`MAX_FRAMES_PER_STEP`]), processes them
    /// at `now_us`, polls, and sends the outbox. Frames are processed before the watchdogs
    /// run, so a backlog read after a stall of this process refreshes the SYNC time first.
    /// Persistent bus errors are returned; reports (overrun, TX full) are counted.
    pub fn step<B: CanBus + ?Sized>(
        &mut self,
        now_us: u64,
        bus: &mut B,
    ) -> Result<StepReport, BusError> {
        let mut report = StepReport::default();
        while report.received < MAX_FRAMES_PER_STEP {
            match bus.recv_from(Duration::ZERO) {
                Ok(Some((frame, on))) => {
                    report.received += 1;
                    report.syncs +=
                        usize::from(frame.kind() == CobKind::Sync && self.is_cycle_bus(on));
                    self.on_frame_from(&frame, on, now_us);
                }
                Ok(None) => break,
                Err(e) if e.is_report() => report.bus_reports += 1,
                Err(e) => return Err(e),
            }
        }
        self.poll(now_us);
        self.flush(bus, &mut report)?;
        Ok(report)
    }

    /// Sends the outbox on `bus`, then flushes it (a batching shared-memory bus publishes the
    /// step's frames, every bus's, as one sample).
    fn flush<B: CanBus + ?Sized>(
        &mut self,
        bus: &mut B,
        report: &mut StepReport,
    ) -> Result<(), BusError> {
        for frame in self.outbox.drain(..) {
            match bus.send(&frame) {
                Ok(()) => report.sent += 1,
                Err(e) if e.is_report() => report.bus_reports += 1,
                Err(e) => return Err(e),
            }
        }
        match bus.flush() {
            Ok(()) => Ok(()),
            Err(e) if e.is_report() => {
                report.bus_reports += 1;
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    fn apply_switches(&mut self) {
        let noise = self
            .faults
            .ft_noise_n
            .unwrap_or(self.params.ft.force_noise_n);
        if self.ft.force_noise_n() != noise {
            self.ft.set_force_noise_n(noise);
        }
        if !self.faults.freeze_feedback {
            self.frozen = [[None; 4]; JOINTS + 1];
        }
    }

    fn release_delayed(&mut self, all: bool) {
        while let Some(d) = self.delayed.front().copied() {
            if !all && d.release_at_sync > self.syncs {
                break;
            }
            self.delayed.pop_front();
            if !self.dropped() {
                self.outbox.push(d.frame);
            }
        }
    }

    fn dropped(&mut self) -> bool {
        let p = self.faults.drop_fraction;
        p > 0.0 && self.rng.random::<f64>() < p
    }

    /// Passes the frames a node produced through the fault filters into the outbox.
    fn emit(&mut self, slot: usize, frames: &mut Vec<CanFrame>) {
        let f = self.faults;
        for mut frame in frames.drain(..) {
            if !f.nodes.has(slot) {
                self.outbox.push(frame);
                continue;
            }
            let kind = frame.kind();
            if f.mute || (f.stop_heartbeats && matches!(kind, CobKind::Heartbeat(_))) {
                continue;
            }
            let tpdo = match kind {
                CobKind::Tpdo(p, _) => Some(p),
                _ => None,
            };
            if let Some(p) = tpdo {
                if f.freeze_feedback
                    && let Some(slot_frames) = self.frozen.get_mut(slot)
                {
                    let i = match p {
                        PdoNum::Pdo1 => 0,
                        PdoNum::Pdo2 => 1,
                        PdoNum::Pdo3 => 2,
                        PdoNum::Pdo4 => 3,
                    };
                    frame = *slot_frames[i].get_or_insert(frame);
                }
                if f.delay_cycles > 0 {
                    self.delayed.push_back(Delayed {
                        release_at_sync: self.syncs
                            + u64::from(f.delay_cycles.min(MAX_DELAY_CYCLES)),
                        frame,
                    });
                    continue;
                }
            }
            if self.dropped() {
                continue;
            }
            self.outbox.push(frame);
        }
    }

    fn update_world(&mut self, now_us: u64) {
        let q: [f64; JOINTS] = core::array::from_fn(|j| self.drives[j].position_rad());
        let qd: [f64; JOINTS] = core::array::from_fn(|j| self.drives[j].velocity_rad_s());
        let qv = JointVector::from_column_slice(&q);
        let kin = &self.params.kinematics;
        let pose = kin.forward(&qv);
        let jac = kin.jacobian(&qv);
        let v = jac * JointVector::from_column_slice(&qd);
        let o = self.params.region_origin_m;
        let t = pose.translation.vector;
        let tip = [t.x - o[0], t.y - o[1], t.z - o[2]];
        let vel = [v[0], v[1], v[2]];
        let force = self.contact.force_n(tip, vel);
        let penetration = self.contact.penetration_m(tip);
        // Force the probe applies to the tissue, region axes: -F along z (pressing down), and
        // friction dragging the surface along the lateral motion.
        let lateral = (vel[0] * vel[0] + vel[1] * vel[1]).sqrt();
        let mut applied = Vector3::new(0.0, 0.0, -force);
        if force > 0.0 && lateral > 0.0 {
            let mag = self.params.friction_coeff * force * (lateral / FRICTION_SPEED_M_S).tanh();
            applied.x = mag * vel[0] / lateral;
            applied.y = mag * vel[1] / lateral;
        }
        // The sensor sits between the arm and the probe: it reads what the probe exerts on the
        // tissue less what a hand pushes the probe with.
        let [push_x, push_y] = self.faults.hand_push_n;
        let read = applied - Vector3::new(push_x, push_y, 0.0);
        let in_tool = pose.rotation.inverse_transform_vector(&read);
        let in_sensor = self.params.ft_mount.inverse_transform_vector(&in_tool);
        let sensor_force = [in_sensor.x, in_sensor.y, in_sensor.z];
        self.ft.set_wrench(sensor_force, [0.0; 3]);
        let quat = pose.rotation.quaternion();
        self.world = WorldView {
            time_us: now_us,
            joints_rad: q,
            joint_velocities_rad_s: qd,
            tip_region_m: tip,
            tip_velocity_m_s: vel,
            tool_quat_wxyz: [quat.w, quat.i, quat.j, quat.k],
            contact_force_n: force,
            penetration_m: penetration,
            sensor_force_n: sensor_force,
            drive_states: core::array::from_fn(|j| self.drives[j].state()),
            drive_nmt: core::array::from_fn(|j| self.drives[j].nmt_state()),
            drive_faults: core::array::from_fn(|j| self.drives[j].faults()),
            sensor_nmt: self.ft.nmt_state(),
            sensor_bias_active: self.ft.bias_active(),
        };
    }
}

impl<C: Contact> FakeArm<C> {
    /// Which node slot (0..6 drive, 6 sensor) has node id `node`.
    pub fn slot_of(&self, node: NodeId) -> Option<usize> {
        if node == self.ft.node() {
            return Some(SENSOR_SLOT);
        }
        self.drives.iter().position(|d| d.node() == node)
    }

    /// A mask with the slots of the given node ids (unknown ids are ignored).
    pub fn mask_of(&self, nodes: &[NodeId]) -> NodeMask {
        NodeMask(
            nodes
                .iter()
                .filter_map(|n| self.slot_of(*n))
                .fold(0u8, |m, s| m | (1 << s)),
        )
    }
}
