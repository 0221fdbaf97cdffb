//! The functions documented "RT-safe" do not allocate: a counting global allocator watches the
//! calling thread while they run.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{Isometry3, Vector2, Vector3};
use sono_motion::kinematics::{IkParams, Twist};
use sono_motion::law::{ForcePi, HandGuide, PhaseParams, SettleCriteria, XyMotion};
use sono_motion::safety::{
    ForceLimits, RetractParams, SafetyEvents, SetpointLimits, ShaperInput, StalenessConfig,
    TargetRequest,
};
use sono_motion::{
    Arm, FaultBits, HybridController, JointVector, LawCommand, LawConfig, LawInput, LawTarget,
    SafetyConfig, SafetyShaper,
};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards every call unchanged to the system allocator; the counter is a const-initialised
// thread-local Cell, which never allocates itself.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as our caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as our caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as our caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

#[test]
fn per_tick_functions_do_not_allocate() {
    let arm = Arm::ur5e(0.15);
    let law_config = LawConfig::new(
        XyMotion::new(0.02, 0.2),
        ForcePi::new(0.006, 0.02, 0.5, 0.01),
        PhaseParams::new(0.005, 1.0, 20.0, 0.02, 0.03),
        SettleCriteria::new(0.001, 0.5, 0.1),
        HandGuide::new(0.005, 2.0, 0.01),
    );
    let safety_config = SafetyConfig::new(
        SetpointLimits::new(
            Vector3::new(-0.2, -0.2, -0.03),
            Vector3::new(0.2, 0.2, 0.1),
            0.05,
            1.0,
        ),
        ForceLimits::new(8.0, 20.0, 25.0),
        StalenessConfig::new(3, 5, 20.0, 0.001),
        RetractParams::new(0.04, 0.03, 5.0),
        100.0,
    );
    let mut law = HybridController::new(law_config);
    let mut shaper = SafetyShaper::new(safety_config, Vector3::zeros());
    let q = JointVector::from_column_slice(&[0.2, -1.3, 1.6, -1.9, -1.45, 0.3]);
    let ik = IkParams::new(1e-3, 100, 1e-9, 1e-9, 0.2);
    let target_pose: Isometry3<f64> = arm.forward(&q);
    let seed = q + JointVector::from_element(0.05);

    let mut guided_ticks = 0;
    let count = allocations_during(|| {
        let _ = arm.forward(&q);
        let _ = arm.jacobian(&q);
        let _ = arm.dls_step(&q, &Twist::new(1e-4, 0.0, 0.0, 0.0, 0.0, 0.0), 1e-3);
        let _ = arm.solve_ik(&target_pose, &seed, &ik);
        for i in 0..2000 {
            let input = LawInput {
                measured_pos_m: shaper.last_setpoint_m(),
                measured_force_n: if i > 500 { 5.0 } else { 0.0 },
                last_setpoint_m: shaper.last_setpoint_m(),
                target: LawTarget::new(0.01, 0.0, 16.0),
                // Hand guiding from 1.5 s on (in Hold by then), pushed along x.
                push_n: Vector2::new(if i > 1500 { 3.0 } else { 0.0 }, 0.0),
                command: match i {
                    0 => Some(LawCommand::Enable),
                    1500 => Some(LawCommand::HandGuide),
                    _ => None,
                },
            };
            let out = law.step(&input, 0.001);
            guided_ticks += usize::from(out.guided);
            let shaped = shaper.shape(
                &ShaperInput {
                    joints_fresh: i % 7 != 0,
                    wrench_fresh: i % 5 != 0,
                    measured_force_n: input.measured_force_n,
                    setpoint_m: out.setpoint_m,
                    elapsed_ns: 1_000_000,
                    drives_following: true,
                    events: SafetyEvents::default(),
                },
                0.001,
            );
            std::hint::black_box(shaped);
        }
        shaper.reject_last(FaultBits::IK_FAILURE);
        let _ = shaper.validate_target(
            &TargetRequest {
                x_m: f64::NAN,
                y_m: 0.0,
                force_n: 16.0,
                max_speed_m_s: None,
                stamp_ns: 0,
            },
            0,
        );
        shaper.clear_faults();
    });
    assert_eq!(count, 0, "allocations on the hot path");
    assert!(guided_ticks > 400, "hand guiding ran {guided_ticks} ticks");
}
