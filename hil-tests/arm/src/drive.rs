//! One fake CiA 402 joint drive node: NMT slave, SDO server over [`DriveObjects`], heartbeat
//! producer and consumer, RPDO consumer and TPDO producer (CSP on SYNC), the CiA 402 state
//! machine, the joint dynamics and the drive's own protections.
//!
//! Sans-I/O like `sono-canopen`: [`FakeDrive::on_frame`] and [`FakeDrive::poll`] take the
//! current time (`now_us`, any monotonic clock) and push the frames to send into a caller's
//! buffer. Nothing here reads a clock or touches a bus.
//!
//! # Cycle (CSP, CiA 402 with CiA 301 synchronous PDOs)
//! - RPDO1 (controlword, target position) received between SYNCs is latched; at the next SYNC
//!   the controlword is applied to the state machine, then the target becomes the set-point
//!   (transmission type 0-240; 254/255 apply at once).
//! - At every SYNC (every n-th for type n) TPDO1/TPDO2 are sampled and sent, only while NMT is
//!   operational and the PDO is valid.
//! - Between events the joint follows the set-point with the [`crate::dynamics`] model.
//!
//! # Protections (the fake's reaction, checked by the tests)
//! | event | detection | reaction |
//! |---|---|---|
//! | SYNC lost | operational, a SYNC was seen, none for `max(loss_cycles * 0x1006, floor)` | EMCY 0x8250 (flag `SYNC_LOST`), 0x6007 reaction |
//! | RPDO lost | operational, RPDO1's event timer (0x1400:05) set, an RPDO was seen, none for that long | EMCY 0x8250 (flag `RPDO_LOST`), 0x6007 reaction |
//! | controller heartbeat lost | 0x1016:01 set, a heartbeat was seen (CiA 301: the consumer arms on the first one), none for its timeout | EMCY 0x8130, 0x6007 reaction |
//! | following error | enabled, `\|set-point - actual\| > 0x6065` for longer than 0x6066 | EMCY 0x8611, Fault |
//! | set-point jump | enabled, a target more than `max_setpoint_step_rad` from the last set-point | EMCY 0x8612, Fault (target not applied) |
//! | RPDO of the wrong length | any time | EMCY 0x8210 once, frame ignored |
//!
//! 0x6007 reactions: 0 none, 1 fault (fault reaction ramp, then Fault), 2 disable voltage
//! (Switch on disabled, joint held), 3 quick stop (quick-stop ramp at 0x6085 to standstill,
//! then per the quick stop option 0x605A: 1-4 Switch on disabled, 5-8 stay in Quick stop active,
//! holding the joint). The lost-communication flags clear when the traffic comes back; faults
//! clear on a fault-reset edge (EMCY 0x0000 is sent). NMT state is not changed on a heartbeat
//! loss (as with 0x1029 = 1).

use sono_canopen::cia402::{DeviceDrive, DriveState, QuickStopOption, controlword, statusword};
use sono_canopen::emcy::{Emcy, codes};
use sono_canopen::frame::CobKind;
use sono_canopen::heartbeat::{Heartbeat, HeartbeatProducer};
use sono_canopen::nmt::{NmtAction, NmtSlave, NmtState};
use sono_canopen::pdo::PositionScale;
use sono_canopen::sdo::SdoServer;
use sono_canopen::startup::ConsumerEntry;
use sono_canopen::{CanFrame, NodeId};

use crate::dynamics::{JointModel, JointParams};
use crate::od::{DriveObjects, changed};

/// Emergency codes the fake drive sends beyond `sono_canopen::emcy::codes`.
pub mod emcy_codes {
    /// CiA 301: RPDO timeout (also used for a lost SYNC).
    pub const RPDO_TIMEOUT: u16 = 0x8250;
    /// CiA 402: reference limit (a set-point jump beyond what one cycle allows).
    pub const SETPOINT_JUMP: u16 = 0x8612;
}

/// Why a drive is faulted or degraded: bits, several at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct DriveFaults(pub u16);

impl DriveFaults {
    /// Following error beyond 0x6065 for longer than 0x6066 (latched until fault reset).
    pub const FOLLOWING_ERROR: u16 = 1 << 0;
    /// A set-point jump beyond the per-cycle limit (latched).
    pub const SETPOINT_JUMP: u16 = 1 << 1;
    /// No SYNC for the watchdog time (clears at the next SYNC).
    pub const SYNC_LOST: u16 = 1 << 2;
    /// No RPDO for the watchdog time (clears at the next RPDO).
    pub const RPDO_LOST: u16 = 1 << 3;
    /// The controller's heartbeat is overdue (clears at the next one).
    pub const HEARTBEAT_LOST: u16 = 1 << 4;
    /// A fault raised by fault injection (latched).
    pub const INJECTED: u16 = 1 << 5;
    /// An RPDO with the wrong length arrived (clears at the next good one).
    pub const PDO_LENGTH: u16 = 1 << 6;

    /// Whether all bits of `bits` are set.
    pub const fn contains(self, bits: u16) -> bool {
        self.0 & bits == bits
    }

    /// Whether no bit is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
}

/// Parameters of one fake drive; units in the names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveParams {
    /// CANopen node id.
    pub node: NodeId,
    /// Counts per joint revolution.
    pub scale: PositionScale,
    /// Joint position at power-on, rad.
    pub initial_position_rad: f64,
    /// Joint dynamics.
    pub joint: JointParams,
    /// Following error window (0x6065 at reset), rad.
    pub following_error_window_rad: f64,
    /// Following error time out (0x6066 at reset), ms.
    pub following_error_timeout_ms: u16,
    /// Largest set-point change accepted from one SYNC to the next, rad.
    pub max_setpoint_step_rad: f64,
    /// Producer heartbeat time at reset (0x1017 before the start-up writes it), ms; 0: none.
    pub heartbeat_ms: u16,
    /// SYNC watchdog in cycles of 0x1006 (the RPDO's is its event timer, 0x1400:05).
    pub comm_loss_cycles: u32,
    /// Lower bound of the SYNC watchdog, us (a VM-stall margin for HIL runs; 0: none).
    pub comm_timeout_floor_us: u64,
    /// What the drive does at the end of a quick stop at reset (0x605A = 2 or 6 until written).
    pub quick_stop_option: QuickStopOption,
}

impl DriveParams {
    /// Defaults for `node`: joint at 0 rad, [`JointParams::default`], following error
    /// 0.05 rad for 10 ms, set-point steps up to 0.02 rad per cycle (20 rad/s at 1 kHz),
    /// no heartbeat until configured, watchdog 3 cycles, quick stop then Switch on disabled.
    pub fn new(node: NodeId, scale: PositionScale) -> Self {
        Self {
            node,
            scale,
            initial_position_rad: 0.0,
            joint: JointParams::default(),
            following_error_window_rad: 0.05,
            following_error_timeout_ms: 10,
            max_setpoint_step_rad: 0.02,
            heartbeat_ms: 0,
            comm_loss_cycles: 3,
            comm_timeout_floor_us: 0,
            quick_stop_option: QuickStopOption::ThenSwitchOnDisabled,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Consumer {
    entry: ConsumerEntry,
    last_us: Option<u64>,
}

/// One fake CiA 402 drive node.
#[derive(Debug, Clone)]
pub struct FakeDrive {
    params: DriveParams,
    nmt: NmtSlave,
    sdo: SdoServer<64>,
    od: DriveObjects,
    hb: HeartbeatProducer,
    cia: DeviceDrive,
    joint: JointModel,
    last_us: Option<u64>,
    setpoint_counts: i32,
    pending_cw: Option<u16>,
    pending_target: Option<i32>,
    last_sync_us: Option<u64>,
    last_rpdo_us: Option<u64>,
    consumer: Option<Consumer>,
    following_since_us: Option<u64>,
    faults: DriveFaults,
    sync_count: u32,
}

fn rad_per_count(scale: &PositionScale) -> f64 {
    core::f64::consts::TAU / f64::from(scale.counts_per_rev())
}

impl FakeDrive {
    /// A drive that is powered on but not booted yet: the first [`poll`](Self::poll) sends
    /// the boot-up message and enters pre-operational.
    pub fn new(params: DriveParams) -> Self {
        let od = Self::factory_objects(&params);
        Self {
            nmt: NmtSlave::new(params.node),
            sdo: SdoServer::new(params.node, 1_000_000),
            hb: HeartbeatProducer::new(params.node, od.producer_heartbeat_ms),
            od,
            cia: DeviceDrive::new(params.quick_stop_option),
            joint: JointModel::at(params.initial_position_rad),
            last_us: None,
            setpoint_counts: 0,
            pending_cw: None,
            pending_target: None,
            last_sync_us: None,
            last_rpdo_us: None,
            consumer: None,
            following_since_us: None,
            faults: DriveFaults::default(),
            sync_count: 0,
            params,
        }
    }

    fn factory_objects(p: &DriveParams) -> DriveObjects {
        let rpc = rad_per_count(&p.scale);
        let counts = |rad: f64| (rad / rpc).round().clamp(1.0, f64::from(u32::MAX)) as u32;
        DriveObjects::factory(
            p.node,
            p.heartbeat_ms,
            match p.quick_stop_option {
                QuickStopOption::ThenSwitchOnDisabled => 2,
                QuickStopOption::StayInQuickStop => 6,
            },
            counts(p.following_error_window_rad),
            p.following_error_timeout_ms,
            counts(p.joint.quick_stop_decel_rad_s2),
        )
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.params.node
    }

    /// The parameters it was built with (the joint's as last set).
    pub fn params(&self) -> &DriveParams {
        &self.params
    }

    /// Changes the joint's dynamics from now on (a joint that becomes blocked or overloaded).
    pub fn set_joint_params(&mut self, joint: JointParams) {
        self.params.joint = joint;
    }

    /// NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt.state()
    }

    /// CiA 402 state.
    pub fn state(&self) -> DriveState {
        self.cia.state()
    }

    /// The statusword as TPDO1 sends it.
    pub fn statusword(&self) -> u16 {
        self.od.statusword
    }

    /// Actual joint position, rad.
    pub fn position_rad(&self) -> f64 {
        self.joint.pos_rad
    }

    /// Actual joint velocity, rad/s.
    pub fn velocity_rad_s(&self) -> f64 {
        self.joint.vel_rad_s
    }

    /// The set-point the joint follows, rad.
    pub fn setpoint_rad(&self) -> f64 {
        f64::from(self.setpoint_counts) * rad_per_count(&self.params.scale)
    }

    /// Fault and lost-communication flags.
    pub fn faults(&self) -> DriveFaults {
        self.faults
    }

    /// The object dictionary (what the start-up wrote).
    pub fn objects(&self) -> &DriveObjects {
        &self.od
    }

    /// The SYNC / RPDO watchdog time, us, once 0x1006 is set.
    pub fn comm_timeout_us(&self) -> Option<u64> {
        let cycle = u64::from(self.od.cycle_period_us);
        (cycle > 0).then(|| {
            (cycle * u64::from(self.params.comm_loss_cycles)).max(self.params.comm_timeout_floor_us)
        })
    }

    fn counts(&self, rad: f64) -> i32 {
        self.params
            .scale
            .to_counts(rad)
            .unwrap_or(if rad < 0.0 { i32::MIN } else { i32::MAX })
    }

    fn joint_params(&self) -> JointParams {
        JointParams {
            quick_stop_decel_rad_s2: f64::from(self.od.quick_stop_decel)
                * rad_per_count(&self.params.scale),
            ..self.params.joint
        }
    }

    /// Takes in any received frame at `now_us`; frames to send are appended to `out`. RT-safe
    /// when `out` has spare capacity.
    pub fn on_frame(&mut self, frame: &CanFrame, now_us: u64, out: &mut Vec<CanFrame>) {
        self.advance(now_us, out);
        match frame.kind() {
            CobKind::Nmt => self.on_nmt(frame, now_us, out),
            CobKind::Sync => self.on_sync(now_us, out),
            CobKind::SdoRx(n) if n == self.params.node && self.nmt.sdo_allowed() => {
                self.refresh_od();
                if let Some(resp) = self.sdo.on_frame(&mut self.od, frame, now_us) {
                    out.push(resp);
                }
                self.on_od_changed(now_us, out);
            }
            CobKind::Heartbeat(n) => {
                if let Some(c) = &mut self.consumer
                    && c.entry.producer == n
                    && Heartbeat::decode(frame).is_ok()
                {
                    c.last_us = Some(now_us);
                    self.faults.0 &= !DriveFaults::HEARTBEAT_LOST;
                }
            }
            _ => {}
        }
        self.on_rpdo(frame, now_us, out);
        self.refresh_od();
    }

    /// Advances time to `now_us`: boot-up, dynamics, heartbeat, SDO and communication
    /// watchdogs. Call it at least every cycle. RT-safe when `out` has spare capacity.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.nmt.state() == NmtState::BootUp {
            self.boot(now_us, out);
        }
        self.advance(now_us, out);
        if let Some(f) = self.hb.poll(now_us, self.nmt.state()) {
            out.push(f);
        }
        if let Some(f) = self.sdo.poll(now_us) {
            out.push(f);
        }
        self.watchdogs(now_us, out);
        self.refresh_od();
    }

    /// Raises a fault with EMCY `error_code`, as fault injection does. RT-safe.
    pub fn inject_fault(&mut self, error_code: u16, now_us: u64, out: &mut Vec<CanFrame>) {
        self.advance(now_us, out);
        self.fault(DriveFaults::INJECTED, error_code, out);
        self.refresh_od();
    }

    fn boot(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        out.push(self.nmt.boot());
        self.hb = HeartbeatProducer::new(self.params.node, self.od.producer_heartbeat_ms);
        // First heartbeat one period after the boot-up message.
        self.hb.set_period_ms(self.od.producer_heartbeat_ms, now_us);
        self.consumer = None;
        self.last_sync_us = None;
        self.last_rpdo_us = None;
        self.pending_cw = None;
        self.pending_target = None;
    }

    fn on_nmt(&mut self, frame: &CanFrame, now_us: u64, out: &mut Vec<CanFrame>) {
        match self.nmt.on_frame(frame) {
            Some(NmtAction::StateChanged(_)) => {
                // Watchdogs re-arm on the first SYNC / RPDO of the new state.
                self.last_sync_us = None;
                self.last_rpdo_us = None;
                self.pending_cw = None;
                self.pending_target = None;
                self.sync_count = 0;
            }
            Some(NmtAction::ResetNode) => {
                // The application restarts too: power stage off, faults cleared; the joint
                // stays where it physically is.
                self.od = Self::factory_objects(&self.params);
                self.cia = DeviceDrive::new(self.params.quick_stop_option);
                self.faults = DriveFaults::default();
                self.joint.hold();
                self.boot(now_us, out);
            }
            Some(NmtAction::ResetCommunication) => {
                let app = self.od.clone();
                let mut od = Self::factory_objects(&self.params);
                // Keep the application area (0x6000-): only 0x1000-0x1FFF are reset.
                od.abort_connection = app.abort_connection;
                od.controlword = app.controlword;
                od.mode = app.mode;
                od.mode_display = app.mode_display;
                od.following_error_window = app.following_error_window;
                od.following_error_timeout_ms = app.following_error_timeout_ms;
                od.target_position = app.target_position;
                od.quick_stop_decel = app.quick_stop_decel;
                od.quick_stop_option = app.quick_stop_option;
                od.error_code = app.error_code;
                self.od = od;
                self.boot(now_us, out);
            }
            None => {}
        }
    }

    fn on_sync(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if !self.nmt.pdo_allowed() {
            return;
        }
        self.last_sync_us = Some(now_us);
        self.faults.0 &= !DriveFaults::SYNC_LOST;
        if let Some(cw) = self.pending_cw.take() {
            self.apply_controlword(cw, out);
        }
        if let Some(t) = self.pending_target.take() {
            self.apply_target(t, out);
        }
        self.sync_count = self.sync_count.wrapping_add(1);
        self.refresh_od();
        for i in 0..4 {
            let comm = self.od.tpdo_comm[i];
            let t = u32::from(comm.transmission_type);
            let due = match t {
                0 | 1 => true,
                2..=240 => self.sync_count.is_multiple_of(t),
                _ => false,
            };
            if comm.enabled() && due && self.od.tpdo_map[i].count > 0 {
                out.extend(self.tpdo_frame(i));
            }
        }
    }

    fn tpdo_frame(&self, i: usize) -> Option<CanFrame> {
        let mut bytes = [0u8; 8];
        let mut at = 0usize;
        for e in self.od.tpdo_map[i].active() {
            let value: &[u8] = match *e {
                0x6041_0010 => &self.od.statusword.to_le_bytes(),
                0x6061_0008 => &self.od.mode_display.to_le_bytes(),
                0x6064_0020 => &self.od.position_actual.to_le_bytes(),
                0x606C_0020 => &self.od.velocity_actual.to_le_bytes(),
                _ => &[],
            };
            if let Some(dst) = bytes.get_mut(at..at + value.len()) {
                dst.copy_from_slice(value);
                at += value.len();
            }
        }
        let id = u32::from(self.od.tpdo_comm[i].id());
        CanFrame::new(id, bytes.get(..at).unwrap_or(&[])).ok()
    }

    fn on_rpdo(&mut self, frame: &CanFrame, now_us: u64, out: &mut Vec<CanFrame>) {
        if !self.nmt.pdo_allowed() {
            return;
        }
        let Some(i) = (0..4).find(|&i| {
            let c = self.od.rpdo_comm[i];
            c.enabled() && c.id() == frame.id()
        }) else {
            return;
        };
        let map = self.od.rpdo_map[i];
        if usize::from(frame.dlc()) != map.len_bytes() || map.count == 0 {
            if self.faults.0 & DriveFaults::PDO_LENGTH == 0 {
                self.faults.0 |= DriveFaults::PDO_LENGTH;
                self.emcy(codes::PDO_LENGTH, out);
            }
            return;
        }
        self.faults.0 &= !DriveFaults::PDO_LENGTH;
        let d = frame.padded();
        let mut at = 0usize;
        let (mut cw, mut target) = (None, None);
        for e in map.active() {
            let field = d.get(at..).unwrap_or(&[]);
            match (*e, field) {
                (0x6040_0010, [a, b, ..]) => cw = Some(u16::from_le_bytes([*a, *b])),
                (0x607A_0020, [a, b, c, e, ..]) => {
                    target = Some(i32::from_le_bytes([*a, *b, *c, *e]))
                }
                _ => {}
            }
            at += (e & 0xFF) as usize / 8;
        }
        self.last_rpdo_us = Some(now_us);
        self.faults.0 &= !DriveFaults::RPDO_LOST;
        if self.od.rpdo_comm[i].transmission_type <= 240 {
            // Synchronous: latched, applied at the next SYNC (latest wins).
            self.pending_cw = cw.or(self.pending_cw);
            self.pending_target = target.or(self.pending_target);
        } else {
            if let Some(cw) = cw {
                self.apply_controlword(cw, out);
            }
            if let Some(t) = target {
                self.apply_target(t, out);
            }
        }
    }

    fn on_od_changed(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let c = self.od.take_changed();
        if c & changed::HEARTBEAT_PRODUCER != 0 {
            self.hb.set_period_ms(self.od.producer_heartbeat_ms, now_us);
        }
        if c & changed::HEARTBEAT_CONSUMER != 0 {
            self.consumer = self.od.consumer().map(|entry| Consumer {
                entry,
                last_us: None,
            });
            self.faults.0 &= !DriveFaults::HEARTBEAT_LOST;
        }
        if c & changed::QUICK_STOP_OPTION != 0 {
            self.cia
                .set_quick_stop_option(if self.od.quick_stop_option >= 5 {
                    QuickStopOption::StayInQuickStop
                } else {
                    QuickStopOption::ThenSwitchOnDisabled
                });
        }
        if c & changed::CONTROLWORD != 0 {
            self.apply_controlword(self.od.controlword, out);
        }
        if c & changed::TARGET != 0 {
            self.apply_target(self.od.target_position, out);
        }
    }

    fn apply_controlword(&mut self, cw: u16, out: &mut Vec<CanFrame>) {
        self.od.controlword = cw;
        let before = self.cia.state();
        let after = self.cia.on_controlword(cw);
        if before != DriveState::OperationEnabled && after == DriveState::OperationEnabled {
            // Enabling never moves the joint: the set-point starts where the joint is.
            self.setpoint_counts = self.counts(self.joint.pos_rad);
            self.following_since_us = None;
        }
        if before == DriveState::Fault && after == DriveState::SwitchOnDisabled {
            self.faults.0 &= !(DriveFaults::FOLLOWING_ERROR
                | DriveFaults::SETPOINT_JUMP
                | DriveFaults::INJECTED);
            self.od.error_code = codes::NO_ERROR;
            self.od.error_register = 0;
            self.emcy(codes::NO_ERROR, out);
        }
    }

    fn apply_target(&mut self, target: i32, out: &mut Vec<CanFrame>) {
        self.od.target_position = target;
        if self.cia.state() != DriveState::OperationEnabled || self.od.mode_display != 8 {
            return;
        }
        let step_rad = (f64::from(target) - f64::from(self.setpoint_counts)).abs()
            * rad_per_count(&self.params.scale);
        if step_rad > self.params.max_setpoint_step_rad {
            self.fault(DriveFaults::SETPOINT_JUMP, emcy_codes::SETPOINT_JUMP, out);
            return;
        }
        self.setpoint_counts = target;
    }

    fn advance(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let dt_s = match self.last_us {
            Some(last) => now_us.saturating_sub(last) as f64 * 1e-6,
            None => 0.0,
        };
        self.last_us = Some(self.last_us.map_or(now_us, |l| l.max(now_us)));
        let p = self.joint_params();
        match self.cia.state() {
            DriveState::OperationEnabled if self.od.mode_display == 8 => {
                let target = self.setpoint_rad();
                self.joint.follow(target, dt_s, &p);
                self.check_following_error(now_us, out);
            }
            DriveState::QuickStopActive => {
                if self.joint.brake(dt_s, &p) {
                    self.cia.quick_stop_complete();
                }
            }
            DriveState::FaultReactionActive => {
                if self.joint.brake(dt_s, &p) {
                    self.cia.fault_reaction_complete();
                }
            }
            _ => self.joint.hold(),
        }
    }

    fn check_following_error(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        let window_rad =
            f64::from(self.od.following_error_window) * rad_per_count(&self.params.scale);
        if (self.setpoint_rad() - self.joint.pos_rad).abs() <= window_rad {
            self.following_since_us = None;
            return;
        }
        let since = *self.following_since_us.get_or_insert(now_us);
        if now_us.saturating_sub(since) >= u64::from(self.od.following_error_timeout_ms) * 1000 {
            self.following_since_us = None;
            self.fault(DriveFaults::FOLLOWING_ERROR, codes::FOLLOWING_ERROR, out);
        }
    }

    fn watchdogs(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.nmt.pdo_allowed()
            && let Some(timeout) = self.comm_timeout_us()
        {
            let overdue =
                |last: Option<u64>| last.is_some_and(|l| now_us.saturating_sub(l) > timeout);
            if overdue(self.last_sync_us) && self.faults.0 & DriveFaults::SYNC_LOST == 0 {
                self.faults.0 |= DriveFaults::SYNC_LOST;
                self.connection_lost(emcy_codes::RPDO_TIMEOUT, out);
            }
        }
        // RPDO1's deadline, exactly as written to its event timer (0: not monitored).
        let deadline_us = u64::from(self.od.rpdo_comm[0].event_timer_ms) * 1000;
        if self.nmt.pdo_allowed() && deadline_us > 0 {
            let overdue = self
                .last_rpdo_us
                .is_some_and(|l| now_us.saturating_sub(l) > deadline_us);
            if overdue && self.faults.0 & DriveFaults::RPDO_LOST == 0 {
                self.faults.0 |= DriveFaults::RPDO_LOST;
                self.connection_lost(emcy_codes::RPDO_TIMEOUT, out);
            }
        }
        if let Some(c) = self.consumer
            && let Some(last) = c.last_us
            && now_us.saturating_sub(last) > u64::from(c.entry.timeout_ms) * 1000
            && self.faults.0 & DriveFaults::HEARTBEAT_LOST == 0
        {
            self.faults.0 |= DriveFaults::HEARTBEAT_LOST;
            self.connection_lost(codes::HEARTBEAT, out);
        }
    }

    fn connection_lost(&mut self, code: u16, out: &mut Vec<CanFrame>) {
        self.od.error_register |= 0x11; // generic + communication
        self.od.error_code = code;
        self.emcy(code, out);
        match self.od.abort_connection {
            1 => {
                self.cia.fault();
            }
            2 if self.cia.power_enabled() && !self.cia.state().is_fault() => {
                self.cia.on_controlword(controlword::DISABLE_VOLTAGE);
                self.joint.hold();
            }
            3 => self.cia.quick_stop(),
            _ => {}
        }
    }

    fn fault(&mut self, flag: u16, code: u16, out: &mut Vec<CanFrame>) {
        let new = self.faults.0 & flag == 0;
        self.faults.0 |= flag;
        self.cia.fault();
        self.od.error_code = code;
        self.od.error_register |= 0x21; // generic + device profile
        if new {
            self.emcy(code, out);
        }
    }

    fn emcy(&mut self, code: u16, out: &mut Vec<CanFrame>) {
        if !self.nmt.sdo_allowed() {
            return;
        }
        out.push(
            Emcy {
                error_code: code,
                error_register: self.od.error_register,
                manufacturer: [0; 5],
            }
            .encode(self.params.node),
        );
    }

    fn refresh_od(&mut self) {
        let mut flags = statusword::REMOTE;
        if self.cia.state() == DriveState::OperationEnabled && self.od.mode_display == 8 {
            flags |= statusword::FOLLOWS_COMMAND;
            let window_rad =
                f64::from(self.od.following_error_window) * rad_per_count(&self.params.scale);
            let err = (self.setpoint_rad() - self.joint.pos_rad).abs();
            if err <= 0.1 * window_rad {
                flags |= statusword::TARGET_REACHED;
            }
            if err > window_rad {
                flags |= statusword::FOLLOWING_ERROR;
            }
        }
        if self.faults.0 & DriveFaults::FOLLOWING_ERROR != 0 {
            flags |= statusword::FOLLOWING_ERROR;
        }
        if !self.faults.is_empty() {
            flags |= statusword::WARNING;
        }
        self.cia.set_flags(flags);
        self.od.statusword = self.cia.statusword();
        self.od.position_actual = self.counts(self.joint.pos_rad);
        self.od.velocity_actual = self
            .params
            .scale
            .to_counts_per_s(self.joint.vel_rad_s)
            .unwrap_or(0);
    }
}
