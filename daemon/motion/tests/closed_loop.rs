//! Closed-loop simulation of law + safety shaper against a spring contact model: the arm follows
//! the shaped set-point through a first-order lag, the phantom pushes back with a linear spring.
//! Run with `--nocapture` to see the measured numbers.

use nalgebra::{Vector2, Vector3};
use sono_motion::law::{ForcePi, HandGuide, PhaseParams, SettleCriteria, XyMotion};
use sono_motion::safety::{
    ForceLimits, RetractParams, SafetyEvents, SetpointLimits, ShaperInput, StalenessConfig,
};
use sono_motion::{
    FaultBits, HybridController, LawCommand, LawConfig, LawInput, LawTarget, Phase, SafetyAction,
    SafetyConfig, SafetyShaper,
};

const DT: f64 = 0.001;
const STIFFNESS_N_M: f64 = 3000.0;
const ARM_LAG_S: f64 = 0.015;
const NOISE_N: f64 = 0.1;
const RETRACT_HEIGHT_M: f64 = 0.03;

fn law_config() -> LawConfig {
    LawConfig::new(
        XyMotion::new(0.02, 0.2),
        ForcePi::new(0.006, 0.02, 0.5, 0.01),
        PhaseParams::new(0.005, 1.0, 20.0, 0.02, RETRACT_HEIGHT_M),
        SettleCriteria::new(0.001, 0.5, 0.1),
        HandGuide::new(0.005, 2.0, 0.01),
    )
}

fn safety_config() -> SafetyConfig {
    SafetyConfig::new(
        SetpointLimits::new(
            Vector3::new(-0.2, -0.2, -0.03),
            Vector3::new(0.2, 0.2, 0.1),
            0.05,
            1.0,
        ),
        ForceLimits::new(8.0, 20.0, 25.0),
        StalenessConfig::new(3, 5, 20.0, DT),
        RetractParams::new(0.04, RETRACT_HEIGHT_M, 5.0),
        100.0,
    )
}

/// The simulated arm and phantom.
struct Rig {
    pos: Vector3<f64>,
    surface_offset_m: f64,
    surface_slope_x: f64,
    noise_state: u64,
}

impl Rig {
    fn surface_z(&self) -> f64 {
        self.surface_offset_m + self.surface_slope_x * self.pos.x
    }

    fn force(&self) -> f64 {
        STIFFNESS_N_M * (self.surface_z() - self.pos.z).max(0.0)
    }

    /// Deterministic uniform noise in [-NOISE_N, NOISE_N] (xorshift64).
    fn noise(&mut self) -> f64 {
        let mut x = self.noise_state;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.noise_state = x;
        ((x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * NOISE_N
    }

    fn advance(&mut self, setpoint: &Vector3<f64>) {
        let alpha = 1.0 - (-DT / ARM_LAG_S).exp();
        self.pos += (setpoint - self.pos) * alpha;
    }
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    t: f64,
    force_n: f64,
    phase: Phase,
    settled: bool,
    action: SafetyAction,
    pos: Vector3<f64>,
}

struct Sim {
    law: HybridController,
    shaper: SafetyShaper,
    rig: Rig,
    target: LawTarget,
    t: f64,
    pending: Option<LawCommand>,
}

impl Sim {
    fn new(start: Vector3<f64>, target: LawTarget) -> Self {
        Self {
            law: HybridController::new(law_config()),
            shaper: SafetyShaper::new(safety_config(), start),
            rig: Rig {
                pos: start,
                surface_offset_m: 0.0,
                surface_slope_x: 0.0,
                noise_state: 0x9E37_79B9_7F4A_7C15,
            },
            target,
            t: 0.0,
            pending: None,
        }
    }

    /// One loop tick: measure, law, shaping, arm.
    fn tick(&mut self, command: Option<LawCommand>) -> Sample {
        let measured_force = self.rig.force() + self.rig.noise();
        let command = command.or(self.pending.take());
        let input = LawInput {
            measured_pos_m: self.rig.pos,
            measured_force_n: measured_force,
            last_setpoint_m: self.shaper.last_setpoint_m(),
            target: self.target,
            push_n: Vector2::zeros(),
            command,
        };
        let out = self.law.step(&input, DT);
        let shaped = self.shaper.shape(
            &ShaperInput {
                joints_fresh: true,
                wrench_fresh: true,
                measured_force_n: measured_force,
                setpoint_m: out.setpoint_m,
                elapsed_ns: 1_000_000,
                drives_following: true,
                events: SafetyEvents::default(),
            },
            DT,
        );
        match shaped.action {
            SafetyAction::Retract if self.law.phase() != Phase::Retract => {
                self.pending = Some(LawCommand::Retract);
            }
            SafetyAction::QuickStop => self.law.stop(),
            _ => {}
        }
        self.rig.advance(&shaped.setpoint_m);
        self.t += DT;
        Sample {
            t: self.t,
            force_n: self.rig.force(),
            phase: out.phase,
            settled: out.settled,
            action: shaped.action,
            pos: self.rig.pos,
        }
    }

    fn run(&mut self, seconds: f64) -> Vec<Sample> {
        let ticks = (seconds / DT).round() as usize;
        (0..ticks).map(|_| self.tick(None)).collect()
    }

    /// Starts above the surface, enables and runs until settled in Hold (or panics).
    fn settled_in_contact(target: LawTarget) -> Self {
        let mut sim = Self::new(Vector3::new(target.x_m, target.y_m, 0.005), target);
        sim.tick(Some(LawCommand::Enable));
        for _ in 0..10_000 {
            if sim.tick(None).settled {
                return sim;
            }
        }
        panic!("never settled");
    }
}

fn target(x: f64, y: f64, force: f64) -> LawTarget {
    LawTarget::new(x, y, force)
}

/// Time after `t0` from which the force stays within `band` of `goal`, and the peak overshoot.
fn settling(samples: &[Sample], t0: f64, goal: f64, band: f64) -> (f64, f64) {
    let last_out = samples
        .iter()
        .rev()
        .find(|s| (s.force_n - goal).abs() > band)
        .map_or(t0, |s| s.t);
    let peak = samples.iter().map(|s| s.force_n).fold(f64::MIN, f64::max);
    (last_out - t0, peak - goal)
}

#[test]
fn approaches_ramps_and_holds_sixteen_newtons() {
    let mut sim = Sim::new(Vector3::new(0.0, 0.0, 0.01), target(0.0, 0.0, 16.0));
    let mut samples = vec![sim.tick(Some(LawCommand::Enable))];
    samples.extend(sim.run(5.0));

    let first = |phase: Phase| samples.iter().find(|s| s.phase == phase).map(|s| s.t);
    let approach = first(Phase::Approach).expect("approach");
    let ramp = first(Phase::ForceRamp).expect("contact");
    let hold = first(Phase::Hold).expect("hold");
    assert!(approach < ramp && ramp < hold);
    // 10 mm at 5 mm/s, plus the acceleration and lag.
    assert!((1.9..2.2).contains(&ramp), "contact at {ramp} s");
    // 15 N at 20 N/s.
    assert!(
        ((hold - ramp) - 0.75).abs() < 0.01,
        "ramp took {} s",
        hold - ramp
    );

    let after_hold: Vec<Sample> = samples.iter().filter(|s| s.t >= hold).copied().collect();
    let (settle_s, overshoot_n) = settling(&after_hold, hold, 16.0, 0.5);
    let tail: Vec<f64> = samples
        .iter()
        .filter(|s| s.t > 4.0)
        .map(|s| s.force_n - 16.0)
        .collect();
    let mean_err = tail.iter().sum::<f64>() / tail.len() as f64;
    let max_err = tail.iter().map(|e| e.abs()).fold(0.0, f64::max);
    let settled_at = samples
        .iter()
        .find(|s| s.settled)
        .map(|s| s.t)
        .expect("settled");
    eprintln!(
        "contact at {ramp:.3} s, hold at {hold:.3} s, within 0.5 N {settle_s:.3} s after the ramp, \
         overshoot {overshoot_n:.3} N, settled flag at {settled_at:.3} s, \
         steady state mean {mean_err:+.4} N, max |err| {max_err:.4} N"
    );
    assert!(settle_s < 0.5);
    assert!(overshoot_n < 1.0);
    assert!(mean_err.abs() < 0.05 && max_err < 0.3);
    assert!(samples.last().unwrap().settled);
    assert!(samples.iter().all(|s| s.action == SafetyAction::Pass));
}

#[test]
fn force_step_to_sixteen_newtons_settles_within_half_a_second() {
    let mut sim = Sim::settled_in_contact(target(0.0, 0.0, 12.0));
    sim.target.force_n = 16.0;
    let t0 = sim.t;
    let samples = sim.run(2.0);
    let (settle_s, overshoot_n) = settling(&samples, t0, 16.0, 0.5);
    let settled_at = samples.iter().find(|s| s.settled).map(|s| s.t - t0);
    eprintln!(
        "step 12 -> 16 N: within 0.5 N after {settle_s:.3} s, overshoot {overshoot_n:.3} N, \
         settled flag after {settled_at:?} s"
    );
    assert!(settle_s < 0.5, "settling {settle_s} s");
    assert!(overshoot_n < 1.0, "overshoot {overshoot_n} N");
    assert!(settled_at.is_some());
}

#[test]
fn moving_in_xy_under_contact_keeps_force_within_one_newton() {
    let mut sim = Sim::settled_in_contact(target(0.0, 0.0, 16.0));
    // The phantom surface slopes 2 degrees along x: the probe has to follow it down while moving.
    sim.rig.surface_slope_x = -(2.0f64.to_radians().tan());
    sim.target.x_m = 0.04;
    sim.target.y_m = 0.02;
    let t0 = sim.t;
    let samples = sim.run(4.0);
    let max_err = samples
        .iter()
        .map(|s| (s.force_n - 16.0).abs())
        .fold(0.0, f64::max);
    let end = samples.last().unwrap();
    let arrived = samples
        .iter()
        .find(|s| (s.pos.xy() - nalgebra::Vector2::new(0.04, 0.02)).norm() < 1e-4)
        .map(|s| s.t - t0);
    let max_x = samples.iter().map(|s| s.pos.x).fold(f64::MIN, f64::max);
    eprintln!(
        "xy move 44.7 mm on a 2 degree slope: max |force err| {max_err:.3} N, arrived (0.1 mm) \
         {arrived:?}, max x {max_x:.6} m"
    );
    assert!(max_err < 1.0, "force error {max_err} N");
    assert!(end.settled, "settled at the new target");
    assert!(max_x <= 0.04 + 1e-6, "no overshoot in x");
    assert_eq!(end.phase, Phase::Hold);
}

#[test]
fn retract_leaves_contact_and_returns_to_idle() {
    let mut sim = Sim::settled_in_contact(target(0.0, 0.0, 16.0));
    let mut samples = vec![sim.tick(Some(LawCommand::Retract))];
    samples.extend(sim.run(3.0));
    let t0 = samples[0].t;
    let left = samples.iter().find(|s| s.force_n == 0.0).map(|s| s.t - t0);
    let idle = samples
        .iter()
        .find(|s| s.phase == Phase::Idle)
        .map(|s| s.t - t0);
    let end = samples.last().unwrap();
    eprintln!(
        "retract: out of contact after {left:?}, idle at {idle:?}, z {:.4} m",
        end.pos.z
    );
    assert!(left.is_some() && idle.is_some() && left < idle);
    assert_eq!(end.phase, Phase::Idle);
    assert_eq!(end.force_n, 0.0);
    assert!((end.pos.z - RETRACT_HEIGHT_M).abs() < 1e-3);
}

#[test]
fn anti_windup_prevents_overshoot_after_a_long_saturation() {
    let mut sim = Sim::settled_in_contact(target(0.0, 0.0, 16.0));
    // The phantom drops away by 10 mm (16 N pressed it 5.3 mm): the force loop saturates pushing
    // down, out of contact, for about a second.
    sim.rig.surface_offset_m = -0.010;
    let t0 = sim.t;
    let samples = sim.run(4.0);
    let lost = samples
        .iter()
        .position(|s| s.force_n == 0.0)
        .expect("contact lost");
    let recontact = samples[lost..]
        .iter()
        .find(|s| s.force_n > 1.0)
        .map(|s| s.t)
        .expect("contact again");
    let after: Vec<Sample> = samples
        .iter()
        .filter(|s| s.t >= recontact)
        .copied()
        .collect();
    let (settle_s, overshoot_n) = settling(&after, recontact, 16.0, 0.5);
    eprintln!(
        "surface drop 10 mm: saturated {:.3} s, then within 0.5 N after {settle_s:.3} s, overshoot \
         {overshoot_n:.3} N, integrator {:.4} N*s",
        recontact - t0,
        sim.law.integrator().integral_n_s
    );
    assert!(recontact - t0 > 1.0, "long saturation");
    assert!(overshoot_n < 1.0, "overshoot {overshoot_n} N");
    assert!(settle_s < 1.0);
}

#[test]
fn force_at_the_twenty_newton_limit_overshoots_less_than_two_newtons() {
    let mut sim = Sim::new(Vector3::new(0.0, 0.0, 0.002), target(0.0, 0.0, 20.0));
    let mut samples = vec![sim.tick(Some(LawCommand::Enable))];
    samples.extend(sim.run(4.0));
    let peak = samples.iter().map(|s| s.force_n).fold(0.0, f64::max);
    // Sitting at 20 N the measurement noise keeps the force just above 20 N half the time; the
    // policy is about overshoot, so count the time beyond the 0.5 N tracking band.
    let above_ms = samples.iter().filter(|s| s.force_n > 20.5).count() as f64 * DT * 1e3;
    eprintln!("20 N target: peak {peak:.3} N, {above_ms:.0} ms above 20.5 N");
    assert!(peak < 22.0);
    assert!(above_ms < 50.0);
}

#[test]
fn force_trip_in_contact_retracts_and_latches() {
    let mut sim = Sim::settled_in_contact(target(0.0, 0.0, 16.0));
    // The phantom (a patient) moves up 4 mm at once: +12 N, over the 25 N trip.
    sim.rig.surface_offset_m = 0.004;
    let samples = sim.run(3.0);
    assert_eq!(samples[0].action, SafetyAction::Retract);
    assert!(sim.shaper.latched().contains(FaultBits::FORCE_TRIP));
    let below_trip = samples.iter().position(|s| s.force_n < 25.0).unwrap();
    let free = samples.iter().position(|s| s.force_n == 0.0).unwrap();
    eprintln!("force trip: below 25 N after {below_trip} ms, out of contact after {free} ms");
    assert!(
        below_trip < 50,
        "still above the trip after {below_trip} ms"
    );
    assert!(free < 500);
    let end = samples.last().unwrap();
    assert_eq!(end.phase, Phase::Idle);
    assert!((end.pos.z - RETRACT_HEIGHT_M).abs() < 1e-3);
}
