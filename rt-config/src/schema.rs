//! The deployment file's schema: one section per process. Every field carries its unit in its
//! name and is required unless its type is `Option`; `config/sono.toml` documents each key.

use documented::DocumentedFields;
use serde::{Deserialize, Serialize};

/// The whole deployment file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// IPC namespace and files.
    pub ipc: Ipc,
    /// Logging and where reports go.
    pub logging: Logging,
    /// The 1 kHz controller (`sono-control`).
    pub control: Control,
    /// The arm's CAN bus and CANopen nodes.
    pub arm: Arm,
    /// The arm's geometry and the region frame.
    pub kinematics: Kinematics,
    /// Limits the controller enforces whatever it is asked.
    pub safety: Safety,
    /// The frame source.
    pub imaging: Imaging,
    /// The image-quality scorer (`sono-scorer`).
    pub scorer: Scorer,
    /// The Bayesian-optimisation planner (`sono-planner`).
    pub planner: Planner,
}

/// `[ipc]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Ipc {
    /// Namespace of every service: `[a-z0-9_-]{1,32}`. Two deployments with different
    /// namespaces never see each other.
    pub namespace: String,
    /// Directory for iceoryx2's non-shared-memory files; absent = iceoryx2's `/tmp/iceoryx2/`.
    pub root_dir: Option<String>,
}

/// `[logging]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Logging {
    /// `error`, `warn`, `info`, `debug` or `trace`: the least severe log line the daemons
    /// write (to stderr, the journal under systemd); `SONO_LOG` overrides it.
    pub level: String,
    /// Directory where the controller writes fault reports (last ticks of state).
    pub fault_report_dir: String,
}

/// `[control]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Control {
    /// Loop and SYNC rate, Hz (1000 for the paper's rig).
    pub rate_hz: f64,
    /// Targets older than this on arrival are rejected, milliseconds (1..=1000).
    pub target_max_age_ms: f64,
    /// Commands older than this on arrival are rejected, milliseconds (1..=1000).
    pub command_max_age_ms: f64,
    /// Real-time set-up of the loop thread.
    pub realtime: Realtime,
    /// x, y position control.
    pub xy: Xy,
    /// Force control along the probe axis.
    pub force: Force,
    /// Contact cycle: approach, ramp, retract.
    pub phases: Phases,
    /// When the probe counts as settled.
    pub settle: Settle,
    /// Differential inverse kinematics.
    pub ik: Ik,
    /// Hand guiding (`sonoctl hand-guide`): x, y follow a hand's push on the probe.
    pub hand_guide: HandGuide,
}

/// `[control.realtime]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Realtime {
    /// SCHED_FIFO priority of the loop thread, 1..=99.
    pub priority: i32,
    /// CPUs the loop thread may run on (isolate them on a real robot PC).
    pub cpus: Vec<usize>,
    /// Lock all current and future memory (mlockall).
    pub lock_memory: bool,
    /// Stack bytes to touch at start so the loop never page-faults on its stack.
    pub prefault_stack_bytes: usize,
    /// Timer slack of the loop thread, nanoseconds (1 = tightest).
    pub timer_slack_ns: u64,
    /// The loop sleeps until this long before each deadline, then spins on the clock to it,
    /// microseconds (0 = sleep to the deadline). Keeps a VM's vCPU from halting just before
    /// the tick; costs this much CPU per period.
    #[serde(default)]
    pub spin_us: u64,
}

/// `[control.xy]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Xy {
    /// Largest x, y speed of the probe, m/s.
    pub max_speed_m_s: f64,
    /// Largest x, y acceleration, m/s^2.
    pub max_accel_m_s2: f64,
}

/// `[control.force]`: admittance PI, velocity along the probe axis from the force error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Force {
    /// Proportional gain, (m/s) per N of force error.
    pub kp_m_s_per_n: f64,
    /// Integral gain, (m/s) per (N s).
    pub ki_m_s_per_n_s: f64,
    /// Anti-windup clamp of the integral, N s.
    pub integral_limit_n_s: f64,
    /// Largest speed along the probe axis under force control, m/s.
    pub max_speed_m_s: f64,
}

/// `[control.phases]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Phases {
    /// Speed toward the surface until contact, m/s.
    pub approach_speed_m_s: f64,
    /// Force that counts as contact, N.
    pub contact_force_n: f64,
    /// Rate of the force set-point ramp from contact to target, N/s.
    pub force_ramp_rate_n_s: f64,
    /// Speed away from the surface when retracting, m/s.
    pub retract_speed_m_s: f64,
    /// Height above the surface a retract ends at, m.
    pub retract_height_m: f64,
}

/// `[control.settle]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Settle {
    /// x, y error below which the position counts as reached, m.
    pub pos_tolerance_m: f64,
    /// Force error below which the force counts as reached, N.
    pub force_tolerance_n: f64,
    /// How long both must hold before `settled` is reported, s.
    pub settle_time_s: f64,
}

/// `[control.hand_guide]`: from Hold in contact, x, y speed = gain x (push - deadband) along the
/// lateral force a hand puts on the probe (read by the force/torque sensor), pressing on with
/// the target force.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct HandGuide {
    /// x, y speed per newton of push beyond the deadband, (m/s)/N.
    pub gain_m_s_per_n: f64,
    /// Lateral push below which the probe stays put, N: above the sensor's noise and bias and
    /// the probe's friction on the tissue.
    pub deadband_n: f64,
    /// Highest hand-guided x, y speed, m/s (at most control.xy.max_speed_m_s).
    pub max_speed_m_s: f64,
    /// Refuse hand guiding until sliding friction has confirmed the F/T sensor's mounting
    /// (slides in contact in more than one direction since the controller started, e.g.
    /// `sonoctl check-sensor`); false: refuse only once it has found the mounting wrong.
    pub require_sensor_check: bool,
}

/// `[control.ik]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Ik {
    /// Damping lambda of the damped least-squares solution, m (rad for rotation).
    pub damping: f64,
    /// Iterations of the full-pose solve at start-up.
    pub max_iterations: u32,
    /// Position tolerance of the full-pose solve, m.
    pub pos_tolerance_m: f64,
    /// Orientation tolerance of the full-pose solve, rad.
    pub rot_tolerance_rad: f64,
    /// Largest joint step per iteration or tick, rad.
    pub max_step_rad: f64,
}

/// Which CAN bus implementation the controller uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BusKind {
    /// The user-space shared-memory bus of the HIL world.
    Shm,
    /// A SocketCAN interface (`can0`, `vcan0`).
    Socketcan,
}

/// `[arm]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Arm {
    /// `shm` (HIL world) or `socketcan`.
    pub bus: BusKind,
    /// The CAN buses, one name each (1..=4): SocketCAN interface names for `bus = "socketcan"`,
    /// labels of the simulated buses for `shm`. The cycle is split over them by
    /// `drive_buses` and `ft_sensor_bus`; SYNC and the controller's heartbeat go on every one.
    pub interfaces: Vec<String>,
    /// Bit rate of every bus, bit/s (classic CAN: at most 1000000). `config check` refuses a
    /// plan whose cycle takes more than 80 % of a bus at worst-case bit stuffing.
    pub bitrate_bps: u32,
    /// Which bus (index into `interfaces`) each drive is on, base to wrist.
    pub drive_buses: Vec<u8>,
    /// Which bus (index into `interfaces`) the force/torque sensor is on.
    pub ft_sensor_bus: u8,
    /// Each drive sends its velocity (TPDO2) every this many SYNCs (TPDO transmission type,
    /// 1..=240); the controller needs it for the published state only.
    pub velocity_every_syncs: u8,
    /// CANopen node id of each joint's drive, base to wrist, 1..=126 (127 is the controller's own).
    pub drive_node_ids: Vec<u8>,
    /// CANopen node id of the force/torque sensor, 1..=126.
    pub ft_sensor_node_id: u8,
    /// Encoder counts per joint revolution.
    pub counts_per_rev: u32,
    /// Heartbeat period the drives are configured to produce, ms.
    pub heartbeat_producer_ms: u16,
    /// A node is lost after this long without a heartbeat, ms.
    pub heartbeat_timeout_ms: u16,
    /// Time allowed for one SDO answer during start-up, ms.
    pub sdo_timeout_ms: u32,
    /// Following error window, rad: a joint further than this from where it was commanded
    /// is not following (blocked, overloaded, or its position reading is wrong). Written to
    /// each drive (0x6065), which then faults; the controller checks it too, against the
    /// positions it commanded, and quick-stops (`FollowingError`).
    pub following_error_rad: f64,
    /// How long a joint may be outside the window before it counts, ms (0x6066; the
    /// controller's check too).
    pub following_error_ms: u16,
    /// RPDO deadline written to each drive (0x1400:05, CiA 301 event timer), ms: a drive whose
    /// set-points stop for this long (a stalled or dead controller, a cut bus) sends EMCY
    /// 0x8250 and quick-stops by itself (0x6007 = 3).
    pub rpdo_timeout_ms: u16,
    /// Quick stop deceleration written to each drive (0x6085), rad/s^2: how hard a quick stop
    /// brakes a moving joint before the drive holds it (0x605A = 6).
    pub quick_stop_decel_rad_s2: f64,
}

/// `[kinematics]`: standard DH parameters, one entry per joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Kinematics {
    /// DH d, m.
    pub dh_d_m: Vec<f64>,
    /// DH a, m.
    pub dh_a_m: Vec<f64>,
    /// DH alpha, rad.
    pub dh_alpha_rad: Vec<f64>,
    /// DH theta offset added to each joint angle, rad.
    pub dh_theta_offset_rad: Vec<f64>,
    /// Lower joint limit, rad.
    pub joint_min_rad: Vec<f64>,
    /// Upper joint limit, rad.
    pub joint_max_rad: Vec<f64>,
    /// Fastest commanded joint speed, rad/s: a joint step beyond it is scaled down (all
    /// joints together, so the path keeps its shape).
    pub joint_max_speed_rad_s: Vec<f64>,
    /// Largest commanded joint acceleration, rad/s^2.
    pub joint_max_accel_rad_s2: Vec<f64>,
    /// Probe tip relative to the flange, along the flange axes, m.
    pub tool_offset_m: [f64; 3],
    /// How the force/torque sensor is mounted: its axes in the tool frame as roll, pitch, yaw
    /// about the tool's x, y, z axes (applied in that order, fixed axes), degrees; `[0, 0, 0]`
    /// when its axes are the tool's. Readings are turned into tool axes with it before any use.
    pub ft_sensor_rpy_deg: [f64; 3],
    /// Corner of the scan region A (on the phantom surface) in the base frame, m.
    pub region_origin_m: [f64; 3],
    /// Joint angles the controller starts from (drives must be near them), rad.
    pub home_joints_rad: Vec<f64>,
}

/// `[safety]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Safety {
    /// Lowest contact force set-point accepted, N (paper: 8).
    pub force_min_n: f64,
    /// Highest contact force set-point accepted; set-points are clamped to it, N (paper: 20).
    pub force_max_n: f64,
    /// Measured force that trips a retract and latches a fault, N (25).
    pub force_trip_n: f64,
    /// Region x the probe may be commanded to, `[min, max]`, m.
    pub workspace_x_m: [f64; 2],
    /// Region y the probe may be commanded to, `[min, max]`, m.
    pub workspace_y_m: [f64; 2],
    /// Height above the surface the probe tip may be at, `[min, max]`, m (min < 0: into tissue).
    pub workspace_z_m: [f64; 2],
    /// Largest probe speed any command may ask for, m/s.
    pub max_speed_m_s: f64,
    /// Largest probe acceleration, m/s^2.
    pub max_accel_m_s2: f64,
    /// Consecutive ticks without valid feedback before holding the last set-point (3).
    pub stale_hold_ticks: u32,
    /// Consecutive ticks without valid feedback before ramping force down and retracting (5).
    pub stale_retract_ticks: u32,
    /// Time without valid feedback before a quick stop, ms (20).
    pub stale_quick_stop_ms: f64,
    /// A tick later than this after the one before (the controller itself stalled: a
    /// scheduler, a hypervisor, SIGSTOP) is lost control: the arm quick-stops and holds
    /// (`LoopStalled`, latched), ms.
    pub stall_limit_ms: f64,
}

/// Where frames come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameSourceKind {
    /// The HIL world publishes frames itself.
    Hil,
    /// A V4L2 video grabber.
    V4l2,
    /// A directory of PNGs or a recording.
    Replay,
}

/// `[imaging]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Imaging {
    /// `hil`, `v4l2` or `replay`.
    pub source: FrameSourceKind,
    /// V4L2 device, for `source = "v4l2"`.
    pub device: Option<String>,
    /// Directory or recording to replay, for `source = "replay"`.
    pub replay_path: Option<String>,
    /// Replay loops at the end, for `source = "replay"`.
    pub replay_loop: Option<bool>,
    /// Frames per second published.
    pub frame_rate_hz: f64,
    /// Region of the grabbed picture that is the ultrasound image: x, y, width, height, pixels.
    pub crop_px: [u32; 4],
    /// Size of one image pixel: lateral, axial, m.
    pub pixel_spacing_m: [f64; 2],
}

/// Which quality measure the scorer publishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScorerMethod {
    /// The trained network q_E.
    Learned,
    /// The segmentation baseline q_S.
    Segmentation,
}

/// `[scorer]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Scorer {
    /// `learned` or `segmentation`.
    pub method: ScorerMethod,
    /// ONNX model file, for `method = "learned"`.
    pub model_path: String,
    /// Inference threads (1 keeps the other core for the controller).
    pub threads: usize,
}

impl ScorerMethod {
    /// The return rule that suits this scorer (what `recommend = "auto"` means): for the
    /// network, which regresses q*, the plateau centre at the force where the posterior mean
    /// peaks; for the segmentation baseline, which saturates (its mean is flat along force at
    /// the top, so a 1-D maximum there lands anywhere), the plain plateau centre.
    /// Never `Auto`.
    pub fn return_rule(self) -> RecommendRule {
        match self {
            Self::Learned => RecommendRule::PlateauForcePeak,
            Self::Segmentation => RecommendRule::PlateauCentre,
        }
    }
}

/// The pose a finished scan returns and moves to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecommendRule {
    /// The rule that suits `[scorer] method` ([`ScorerMethod::return_rule`]).
    Auto,
    /// The maximum of the posterior mean (weighs every observation).
    PosteriorMax,
    /// The probed pose with the highest posterior mean (robust, and always a pose seen).
    ObservedPosteriorMax,
    /// The centre of the posterior mean's plateau around its maximum (for saturating scorers).
    PlateauCentre,
    /// The plateau centre's (x, y), at the force where the posterior mean peaks there.
    PlateauForcePeak,
    /// The best observed pose (the paper's).
    BestObserved,
}

/// `[planner]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Planner {
    /// Search range of region x, `[min, max]`, m (paper: 0..0.15).
    pub x_m: [f64; 2],
    /// Search range of region y, `[min, max]`, m (paper: 0..0.15).
    pub y_m: [f64; 2],
    /// Search range of the contact force, `[min, max]`, N (paper: 8..20).
    pub force_n: [f64; 2],
    /// Exploration parameter xi of Expected Improvement (paper: 0.1).
    pub xi: f64,
    /// Evaluations at the end of the budget (at most half of it) that exploit, maximising EI
    /// with margin `exploit_xi`; 0 is the paper's loop.
    pub exploit_evals: u32,
    /// EI margin of the exploitation phase (0: refine the best region found).
    pub exploit_xi: f64,
    /// The pose a finished scan returns and holds: `auto` (the rule that suits `[scorer]
    /// method`: `plateau-force-peak` for `learned`, `plateau-centre` for `segmentation`),
    /// `plateau-centre` (the centre of the posterior mean's top, for a scorer that saturates), `plateau-force-peak` (that centre's
    /// x, y at the force where the mean peaks there), `posterior-max` (the maximum of the
    /// posterior mean), `observed-posterior-max` (the probed pose with the highest posterior
    /// mean) or `best-observed` (the paper's).
    pub recommend: RecommendRule,
    /// Evaluation budget N_max (paper: 50).
    pub max_evals: u32,
    /// A scan stops when an observed quality reaches this (diagnostic quality).
    pub quality_threshold: f64,
    /// A scan stops when the best Expected Improvement falls below this.
    pub ei_tolerance: f64,
    /// Quality scores per evaluation; their median is the observation (K).
    pub samples_per_eval: u32,
    /// Time allowed for the controller to report settled at a target, s.
    pub settle_timeout_s: f64,
    /// Time allowed to collect the scores of one evaluation, s.
    pub score_timeout_s: f64,
    /// Default demonstrations file of the expert prior.
    pub demos_path: String,
    /// Directory of scan logs (one JSON-lines file per scan).
    pub scan_log_dir: String,
    /// Seed of the optimiser's random multi-starts.
    pub seed: u64,
    /// Kernel hyperparameters: fitted or fixed.
    pub kernel: Kernel,
    /// Standard deviations of the Gaussian prior E(theta) on the expert prior's shift and scale.
    pub prior_sigma: PriorSigma,
}

/// `[planner.kernel]`: sigma_r RBF(l) + sigma_w white noise on the unit cube.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct Kernel {
    /// Fit the hyperparameters by maximum likelihood (L-BFGS) at every iteration; otherwise
    /// use the values below as they are.
    pub fit: bool,
    /// One RBF length scale per axis (x, y, f), each fitted (automatic relevance
    /// determination): quality falls off more slowly along the imaging plane (x) than across
    /// it, which one shared length scale cannot express. false: the paper's isotropic kernel.
    /// Needs fit = true; the expert prior's own fit stays isotropic.
    pub ard: bool,
    /// RBF length scale on the unit cube (the start value of every axis with ard).
    pub lengthscale: f64,
    /// Signal variance sigma_r.
    pub signal_var: f64,
    /// White-noise variance sigma_w.
    pub noise_var: f64,
}

/// `[planner.prior_sigma]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields)]
pub struct PriorSigma {
    /// Shift in x, m.
    pub dx_m: f64,
    /// Shift in y, m.
    pub dy_m: f64,
    /// Shift in force, N.
    pub df_n: f64,
    /// Quality scale s_q (around 1).
    pub s_q: f64,
}
