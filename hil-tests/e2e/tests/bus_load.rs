//! The bus plan in real processes on the timed shared-memory buses (each a classic CAN wire at
//! `arm.bitrate_bps`): the shipped plan carries the cycle with room to spare and the controller
//! measures each bus's load as computed; today's old one-bus plan is refused by `config check`
//! and, forced through, shows up as missing feedback that the staleness policy catches.

use std::time::{Duration, Instant};

use sono_hil_e2e::{Rig, summary};
use sono_ipc_types::{CommandKind, ControlMode};

const FEEDBACK_STALE: u32 = 1 << 1;
const HEARTBEAT_LOST: u32 = 1 << 2;
const CONTROL_TIMEOUT: u32 = 1 << 7;
const STARTUP_FAILED: u32 = 1 << 16;

/// The shipped simulated rig's config with every node on one bus and velocities every SYNC:
/// the plan before issue 18.
fn one_bus(shipped: String) -> String {
    let edits = [
        (
            "interfaces = [\"j12\", \"j34\", \"j56\", \"ft\"]",
            "interfaces = [\"can0\"]",
        ),
        (
            "drive_buses = [0, 0, 1, 1, 2, 2]",
            "drive_buses = [0, 0, 0, 0, 0, 0]",
        ),
        ("ft_sensor_bus = 3 ", "ft_sensor_bus = 0 "),
        ("velocity_every_syncs = 10", "velocity_every_syncs = 1"),
    ];
    edits.iter().fold(shipped, |text, (from, to)| {
        assert!(text.contains(from), "fixture: {from:?}");
        text.replacen(from, to, 1)
    })
}

#[test]
fn bus_load_the_shipped_plan_carries_the_cycle_with_margin() {
    let mut rig = Rig::new("busplan", |c| c);
    rig.start_controller_on_flat_surface();
    rig.enable_and_settle(0.075, 0.075, 16.0);
    let config = sono_rt_config::Config::load(&rig.config).unwrap();
    let computed = config.bus_loads();
    // Two full measuring seconds of pressing: no fault, and each bus as loaded as computed.
    std::thread::sleep(Duration::from_millis(2500));
    let trace = rig.trace();
    let recent: Vec<_> = trace.states.iter().rev().take(2000).collect();
    assert!(
        recent
            .iter()
            .all(|s| s.fault_bits == 0 && s.mode == ControlMode::Enabled as u32),
        "{}",
        summary(recent[0])
    );
    let measured = recent[0].bus_load_permille;
    eprintln!("bus loads measured {measured:?} per mille, computed {computed:?}");
    for (bus, load) in computed.iter().enumerate() {
        let m = f64::from(measured[bus]) / 1000.0;
        assert!(
            m < sono_canopen::bus_load::MAX_LOAD && (m - load).abs() < 0.15 * load,
            "bus {bus}: measured {m:.3}, computed {load:.3} ({measured:?})"
        );
    }
}

#[test]
fn bus_load_the_one_bus_plan_is_refused_by_config_check() {
    let rig = Rig::new("onebus-check", one_bus);
    let config = rig.config.display().to_string();
    let (code, out, err) = rig.run("sonoctl", &["config", "check", &config]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(
        err.contains("arm.interfaces") && err.contains("takes 233 %") && err.contains("80 %"),
        "{err}"
    );
}

#[test]
fn bus_load_the_one_bus_plan_forced_through_is_caught_by_the_staleness_policy() {
    let mut rig = Rig::new("onebus-forced", one_bus);
    let config = rig.config.display().to_string();
    rig.spawn(
        "sono-fake-arm",
        &["--config", &config, "--force-overloaded-bus"],
    );
    rig.spawn(
        "sono-control",
        &[
            "--config",
            &config,
            "--rt",
            "best-effort",
            "--force-overloaded-bus",
        ],
    );
    // Whatever it gets to (start-up over a saturated bus may not finish), it must end in a
    // latched fault, never in a silently degraded Enabled.
    let start = Instant::now();
    let mut asked = false;
    let caught = FEEDBACK_STALE | HEARTBEAT_LOST | CONTROL_TIMEOUT | STARTUP_FAILED;
    let faulted = loop {
        assert!(
            start.elapsed() < Duration::from_secs(25),
            "no fault latched: {:?}\n{}",
            rig.state().map(|s| summary(&s)),
            rig.logs()
        );
        if let Some(s) = rig.state() {
            if s.fault_bits & caught != 0 {
                break s;
            }
            if s.mode == ControlMode::Disabled as u32 && !asked {
                rig.command(CommandKind::Enable);
                rig.target(0.075, 0.075, 16.0);
                asked = true;
            }
            assert_eq!(
                s.settled,
                0,
                "settled on an overloaded bus: {}",
                summary(&s)
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    eprintln!("caught after {:?}: {}", start.elapsed(), summary(&faulted));
    assert_ne!(
        faulted.mode,
        ControlMode::Enabled as u32,
        "{}",
        summary(&faulted)
    );
    let log = std::fs::read_to_string(rig.dir.join("sono-control.log")).unwrap();
    assert!(
        log.contains("--force-overloaded-bus: running although"),
        "{log}"
    );
}
