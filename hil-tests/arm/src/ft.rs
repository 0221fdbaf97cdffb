//! The fake force/torque sensor node: one [`FtSample`] per SYNC (two frames, layout in
//! `sono_canopen::ft_sensor`), tare by SDO write 0x2100:01, heartbeat, seeded noise, a constant
//! zero offset (what a tare removes) and injected force spikes.
//!
//! The sensor frame is the tool frame: Fz is the contact force along the probe axis, positive
//! when pressing. What it measures is set by the arm each cycle ([`FakeFtSensor::set_wrench`]);
//! the reading is `true + offset + noise + spike - bias`, where the bias is the reading at the
//! last tare (0 after "clear bias").
//!
//! Object dictionary: 0x1000 device type (ro u32), 0x1001 error register (ro u8), 0x1017
//! producer heartbeat (rw u16, ms), 0x2100:00 (ro u8 = 1), 0x2100:01 tare (wo u8: 1 tare,
//! 0 clear bias).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sono_canopen::frame::CobKind;
use sono_canopen::ft_sensor::{FtSample, FtStatus, TARE_INDEX, TARE_SUB, TareCommand};
use sono_canopen::heartbeat::HeartbeatProducer;
use sono_canopen::nmt::{NmtAction, NmtCommand, NmtRequest, NmtSlave, NmtState};
use sono_canopen::sdo::{AbortCode, ObjectDictionary, SdoServer};
use sono_canopen::{CanFrame, NodeId};

/// Device type 0x1000 of the sensor (generic I/O profile number 0, vendor specific).
pub const FT_DEVICE_TYPE: u32 = 0x0000_0000;

/// Parameters of the fake sensor; units in the names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FtParams {
    /// CANopen node id.
    pub node: NodeId,
    /// Producer heartbeat time at reset, ms (0: none until 0x1017 is written).
    pub heartbeat_ms: u16,
    /// Standard deviation of the force noise per axis, N.
    pub force_noise_n: f64,
    /// Standard deviation of the torque noise per axis, N m.
    pub torque_noise_nm: f64,
    /// Constant zero offset of the force reading, N (removed by a tare).
    pub force_offset_n: [f64; 3],
    /// Constant zero offset of the torque reading, N m.
    pub torque_offset_nm: [f64; 3],
    /// Seed of the noise generator: equal seeds give equal readings.
    pub seed: u64,
    /// Enter NMT operational by itself after boot-up (a self-starting node, as F/T sensors
    /// are usually set up: the controller's start-up plan only covers the drives).
    pub auto_start: bool,
}

impl FtParams {
    /// Defaults for `node`: 0.02 N / 0.001 N m noise, no offset, seed 1, no heartbeat,
    /// self-starting.
    pub fn new(node: NodeId) -> Self {
        Self {
            node,
            heartbeat_ms: 0,
            force_noise_n: 0.02,
            torque_noise_nm: 0.001,
            force_offset_n: [0.0; 3],
            torque_offset_nm: [0.0; 3],
            seed: 1,
            auto_start: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct FtObjects {
    producer_heartbeat_ms: u16,
    heartbeat_changed: bool,
    tare: Option<TareCommand>,
}

impl ObjectDictionary for FtObjects {
    fn read(&self, index: u16, sub: u8, buf: &mut [u8]) -> Result<usize, AbortCode> {
        let bytes: &[u8] = match (index, sub) {
            (0x1000, 0) => &FT_DEVICE_TYPE.to_le_bytes(),
            (0x1001, 0) => &[0],
            (0x1017, 0) => &self.producer_heartbeat_ms.to_le_bytes(),
            (TARE_INDEX, 0) => &[1],
            (TARE_INDEX, TARE_SUB) => return Err(AbortCode::WriteOnly),
            (0x1000 | 0x1001 | 0x1017 | TARE_INDEX, _) => return Err(AbortCode::NoSuchSubIndex),
            _ => return Err(AbortCode::NoSuchObject),
        };
        let dst = buf.get_mut(..bytes.len()).ok_or(AbortCode::OutOfMemory)?;
        dst.copy_from_slice(bytes);
        Ok(bytes.len())
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), AbortCode> {
        match (index, sub) {
            (0x1017, 0) => {
                let b: [u8; 2] = data.try_into().map_err(|_| AbortCode::LengthMismatch)?;
                self.producer_heartbeat_ms = u16::from_le_bytes(b);
                self.heartbeat_changed = true;
                Ok(())
            }
            (TARE_INDEX, TARE_SUB) => {
                self.tare = Some(TareCommand::from_write(data)?);
                Ok(())
            }
            (0x1000 | 0x1001, 0) | (TARE_INDEX, 0) => Err(AbortCode::ReadOnly),
            (0x1000 | 0x1001 | 0x1017 | TARE_INDEX, _) => Err(AbortCode::NoSuchSubIndex),
            _ => Err(AbortCode::NoSuchObject),
        }
    }
}

/// One fake force/torque sensor node.
#[derive(Debug, Clone)]
pub struct FakeFtSensor {
    params: FtParams,
    nmt: NmtSlave,
    sdo: SdoServer<8>,
    od: FtObjects,
    hb: HeartbeatProducer,
    rng: ChaCha8Rng,
    force_noise_n: f64,
    true_force_n: [f64; 3],
    true_torque_nm: [f64; 3],
    bias: Option<([f64; 3], [f64; 3])>,
    spike_n: f64,
    spike_until_us: u64,
    seq: u8,
    last_reading: ([f64; 3], [f64; 3]),
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl FakeFtSensor {
    /// A powered-on sensor; the first [`poll`](Self::poll) sends its boot-up message.
    pub fn new(params: FtParams) -> Self {
        Self {
            nmt: NmtSlave::new(params.node),
            sdo: SdoServer::new(params.node, 1_000_000),
            od: FtObjects {
                producer_heartbeat_ms: params.heartbeat_ms,
                heartbeat_changed: false,
                tare: None,
            },
            hb: HeartbeatProducer::new(params.node, params.heartbeat_ms),
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            force_noise_n: params.force_noise_n,
            true_force_n: [0.0; 3],
            true_torque_nm: [0.0; 3],
            bias: None,
            spike_n: 0.0,
            spike_until_us: 0,
            seq: 0,
            last_reading: ([0.0; 3], [0.0; 3]),
            params,
        }
    }

    /// The node id.
    pub fn node(&self) -> NodeId {
        self.params.node
    }

    /// NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt.state()
    }

    /// Sets the true wrench on the sensor (sensor = tool frame), N and N m. RT-safe.
    pub fn set_wrench(&mut self, force_n: [f64; 3], torque_nm: [f64; 3]) {
        self.true_force_n = force_n;
        self.true_torque_nm = torque_nm;
    }

    /// Sets the force noise standard deviation, N (fault injection). RT-safe.
    pub fn set_force_noise_n(&mut self, std_n: f64) {
        self.force_noise_n = if std_n.is_finite() {
            std_n.max(0.0)
        } else {
            0.0
        };
    }

    /// The force noise standard deviation now in use, N.
    pub fn force_noise_n(&self) -> f64 {
        self.force_noise_n
    }

    /// Adds `extra_n` to the measured Fz until `until_us` (fault injection). RT-safe.
    pub fn spike(&mut self, extra_n: f64, until_us: u64) {
        self.spike_n = extra_n;
        self.spike_until_us = until_us;
    }

    /// Whether a tare is applied.
    pub fn bias_active(&self) -> bool {
        self.bias.is_some()
    }

    /// The last reading sent (force N, torque N m), after bias removal.
    pub fn last_reading(&self) -> ([f64; 3], [f64; 3]) {
        self.last_reading
    }

    fn gauss(&mut self) -> f64 {
        // Box-Muller; 1 - u keeps the logarithm finite.
        let u: f64 = self.rng.random();
        let v: f64 = self.rng.random();
        (-2.0 * (1.0 - u).ln()).sqrt() * (core::f64::consts::TAU * v).cos()
    }

    /// The raw reading (before bias removal) at `now_us`.
    fn raw(&mut self, now_us: u64) -> ([f64; 3], [f64; 3]) {
        let fn_ = self.force_noise_n;
        let tn = self.params.torque_noise_nm;
        let fnoise = [fn_ * self.gauss(), fn_ * self.gauss(), fn_ * self.gauss()];
        let tnoise = [tn * self.gauss(), tn * self.gauss(), tn * self.gauss()];
        let mut f = add(add(self.true_force_n, self.params.force_offset_n), fnoise);
        if now_us < self.spike_until_us {
            f[2] += self.spike_n;
        }
        let t = add(
            add(self.true_torque_nm, self.params.torque_offset_nm),
            tnoise,
        );
        (f, t)
    }

    /// Takes in any frame; appends the frames to send to `out`. RT-safe when `out` has room.
    pub fn on_frame(&mut self, frame: &CanFrame, now_us: u64, out: &mut Vec<CanFrame>) {
        match frame.kind() {
            CobKind::Nmt => match self.nmt.on_frame(frame) {
                Some(NmtAction::ResetNode) => {
                    self.bias = None;
                    self.od.producer_heartbeat_ms = self.params.heartbeat_ms;
                    self.boot(now_us, out);
                }
                Some(NmtAction::ResetCommunication) => {
                    self.od.producer_heartbeat_ms = self.params.heartbeat_ms;
                    self.boot(now_us, out);
                }
                _ => {}
            },
            CobKind::Sync if self.nmt.pdo_allowed() => {
                let (f, t) = self.raw(now_us);
                let (f, t) = match self.bias {
                    Some((bf, bt)) => (sub(f, bf), sub(t, bt)),
                    None => (f, t),
                };
                self.last_reading = (f, t);
                let status = if self.bias.is_some() {
                    FtStatus(FtStatus::BIAS_ACTIVE)
                } else {
                    FtStatus(0)
                };
                out.extend(
                    FtSample {
                        force_n: f,
                        torque_nm: t,
                        seq: self.seq,
                        status,
                    }
                    .encode(self.params.node),
                );
                self.seq = self.seq.wrapping_add(1);
            }
            CobKind::SdoRx(n) if n == self.params.node && self.nmt.sdo_allowed() => {
                if let Some(resp) = self.sdo.on_frame(&mut self.od, frame, now_us) {
                    out.push(resp);
                }
                if core::mem::take(&mut self.od.heartbeat_changed) {
                    self.hb.set_period_ms(self.od.producer_heartbeat_ms, now_us);
                }
                match self.od.tare.take() {
                    Some(TareCommand::Tare) => self.bias = Some(self.raw(now_us)),
                    Some(TareCommand::ClearBias) => self.bias = None,
                    None => {}
                }
            }
            _ => {}
        }
    }

    /// Boot-up, heartbeat and SDO timeouts at `now_us`. RT-safe when `out` has room.
    pub fn poll(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        if self.nmt.state() == NmtState::BootUp {
            self.boot(now_us, out);
        }
        if let Some(f) = self.hb.poll(now_us, self.nmt.state()) {
            out.push(f);
        }
        if let Some(f) = self.sdo.poll(now_us) {
            out.push(f);
        }
    }

    fn boot(&mut self, now_us: u64, out: &mut Vec<CanFrame>) {
        out.push(self.nmt.boot());
        self.hb = HeartbeatProducer::new(self.params.node, self.od.producer_heartbeat_ms);
        self.hb.set_period_ms(self.od.producer_heartbeat_ms, now_us);
        if self.params.auto_start {
            self.nmt
                .on_frame(&NmtRequest::to_node(NmtCommand::Start, self.params.node).encode());
        }
    }
}
