//! sonoctl against running daemons on the HIL world, and the one-command demo end to end.

use std::time::Duration;

use sono_hil_e2e::{Rig, binary, summary};
use sono_ipc::Ipc;
use sono_ipc_types::{ContactPhase, ControlMode, Namespace, SensorAxes};

#[test]
fn config_check_accepts_the_shipped_files_and_explains_a_bad_one() {
    let rig = Rig::new("cfg", |c| c);
    for file in ["config/sono.toml", "config/sono-real-arm.toml"] {
        let (code, out, err) = rig.run("sonoctl", &["config", "check", file]);
        assert_eq!(code, 0, "{file}: {out}{err}");
    }
    let bad = rig.dir.join("bad.toml");
    let text = std::fs::read_to_string(&rig.config)
        .unwrap()
        .replace("force_trip_n = 25.0", "force_trip_n = 12.0");
    std::fs::write(&bad, text).unwrap();
    let (code, _, err) = rig.run("sonoctl", &["config", "check", &bad.display().to_string()]);
    assert_eq!(code, 2);
    assert!(
        err.contains("safety.force_trip_n = 12 must be greater than safety.force_max_n = 20"),
        "{err}"
    );
    let (code, out, _) = rig.run(
        "sonoctl",
        &["config", "check", "--json", &bad.display().to_string()],
    );
    assert_eq!(code, 2);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["ok"], false);
    assert_eq!(v["problems"][0]["key"], "safety.force_trip_n");
    // A JSON reader gets JSON for a failure too: here no controller runs in the namespace.
    let config = rig.config.display().to_string();
    let (code, out, err) = rig.run("sonoctl", &["--config", &config, "status", "--json"]);
    assert_eq!(code, 3, "{out}{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(
        (v["ok"].as_bool(), v["exit"].as_u64()),
        (Some(false), Some(3))
    );
    assert!(
        v["error"].as_str().unwrap().contains("no controller state"),
        "{out}"
    );
    assert!(err.contains("no controller state"), "{err}");
}

#[test]
fn sonoctl_drives_the_controller_and_refuses_moves_when_not_enabled() {
    let mut rig = Rig::new("cli", |c| c);
    rig.start_world_and_controller("P1.toml");
    let config = rig.config.display().to_string();
    let ctl = |args: &[&str]| {
        let mut all = vec!["--config", &config];
        all.extend_from_slice(args);
        rig.run("sonoctl", &all)
    };
    let (code, out, _) = ctl(&["status", "--json"]);
    assert_eq!(code, 0);
    let status: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(status["mode"], "Disabled");
    assert_eq!(status["sensor_axes"]["check"], "Unchecked", "{out}");
    // In the air: the sensor can be tared (the fake sensor confirms it over SDO).
    let (code, out, err) = ctl(&["tare"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("tared"), "{out}");
    assert_eq!(rig.state().unwrap().sensor_tares, 1);
    let (code, _, err) = ctl(&["goto", "0.08", "0.07", "14"]);
    assert_eq!(code, 4, "goto must be refused while disabled: {err}");
    assert!(err.contains("Disabled"), "{err}");
    let (code, _, err) = ctl(&["goto", "0.5", "0.07", "14"]);
    assert_eq!(code, 2, "outside the workspace is bad input: {err}");
    let (code, _, err) = ctl(&["hand-guide"]);
    assert_eq!(
        code, 4,
        "hand guiding must be refused while disabled: {err}"
    );
    // Disabling what is not enabled is allowed, and says that nothing was retracted.
    let (code, out, err) = ctl(&["disable"]);
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(out.trim(), "not enabled (Disabled): nothing was retracted");
    let (code, out, err) = ctl(&["enable"]);
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(out.trim(), "enabled");
    let (code, out, err) = ctl(&["goto", "0.08", "0.07", "14", "--wait"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("settled at x 0.08"), "{out}");
    let settled = rig.wait_for("settled", Duration::from_secs(5), |s| s.settled == 1);
    assert!(
        (settled.contact_force_n - 14.0).abs() < 0.5,
        "{}",
        summary(&settled)
    );
    // Pressing, but no slide in contact yet: hand guiding waits for the sensor check.
    assert_eq!(settled.sensor_axes, SensorAxes::Unchecked as u32);
    let (code, out, err) = ctl(&["hand-guide"]);
    assert_eq!(code, 4, "{out}{err}");
    assert!(err.contains("sonoctl check-sensor"), "{err}");
    // check-sensor slides round a square and back, and the check agrees.
    let (code, out, err) = ctl(&["check-sensor", "--side-m", "0.3"]);
    assert_eq!(
        code, 2,
        "a square larger than allowed is bad input: {out}{err}"
    );
    let (code, out, err) = ctl(&["check-sensor"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("mounted as configured"), "{out}");
    let back = rig.state().unwrap();
    assert_eq!(back.sensor_axes, SensorAxes::Agrees as u32);
    assert!(
        (back.region_pos_m[0] - 0.08).abs() < 0.002 && (back.region_pos_m[1] - 0.07).abs() < 0.002,
        "back where it started: {}",
        summary(&back)
    );
    // A Goto's own speed limit: 0 and more than the safety limit (0.10 m/s) are bad input;
    // 20 mm at 10 mm/s take at least 1.8 s to come within the 1 mm settle tolerance (a lower
    // bound on the wall clock: stalls can only lengthen it; at the configured 50 mm/s: 0.4 s).
    for bad in ["0", "0.5", "nan"] {
        let (code, _, err) = ctl(&["goto", "0.06", "0.07", "14", "--max-speed-m-s", bad]);
        assert_eq!(code, 2, "--max-speed-m-s {bad}: {err}");
    }
    let started = std::time::Instant::now();
    let (code, out, err) = ctl(&[
        "goto",
        "0.06",
        "0.07",
        "14",
        "--max-speed-m-s",
        "0.01",
        "--wait",
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let took = started.elapsed();
    assert!(took >= Duration::from_millis(1800), "{took:?}");
    let (code, out, err) = ctl(&["goto", "0.08", "0.07", "14", "--wait"]);
    assert_eq!(code, 0, "{out}{err}");

    // Frames with the robot state they were captured at, as a replayable recording.
    let rec = rig.dir.join("rec");
    let rec_arg = rec.display().to_string();
    let (code, out, err) = ctl(&["record", "--seconds", "1.0", "--out", &rec_arg]);
    assert_eq!(code, 0, "{out}{err}");
    let recorded = sono_imaging::recording::read_recording(&rec).expect("a valid recording");
    // At least one frame (the world publishes at 30 Hz; how many arrive in 1 s depends on
    // the VM's scheduling, which a test must not assert).
    assert!(!recorded.is_empty(), "no frame recorded: {out}");
    assert!(
        out.contains(&format!("recorded {} frames", recorded.len())),
        "{out}"
    );
    for (a, b) in recorded.iter().zip(recorded.iter().skip(1)) {
        assert!(
            b.seq > a.seq && b.capture_ns > a.capture_ns,
            "in capture order"
        );
    }
    for f in &recorded {
        assert!(rec.join(&f.file).is_file(), "{}", f.file);
        assert_eq!(f.state.mode, "Enabled");
        assert!(
            (f.state.contact_force_n - 14.0).abs() < 1.0,
            "{:?}",
            f.state
        );
        assert!(
            (f.state.region_pos_m[0] - 0.08).abs() < 2e-3,
            "{:?}",
            f.state
        );
    }
    let (code, _, err) = ctl(&["record", "--seconds", "1.0", "--out", &rec_arg]);
    assert_eq!(
        code, 2,
        "a second recording into the same directory is refused: {err}"
    );
    assert!(err.contains("already"), "{err}");
    assert_eq!(
        sono_imaging::recording::read_recording(&rec).unwrap().len(),
        recorded.len()
    );
    let saved = rig.dir.join("saved");
    let (code, out, err) = ctl(&[
        "frames",
        "save",
        "--count",
        "3",
        "--dir",
        &saved.display().to_string(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(
        sono_imaging::recording::read_recording(&saved)
            .unwrap()
            .len(),
        3
    );

    // Hand guiding (checked above): started from the held contact, shown in the status, ended
    // by hold (the controller side: hil-tests/e2e/tests/control.rs).
    let (code, out, err) = ctl(&["hand-guide"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("sonoctl hold"), "{out}");
    let (code, out, _) = ctl(&["status", "--json"]);
    assert_eq!(code, 0);
    let status: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(status["phase"], "HandGuide", "{out}");
    let (code, out, err) = ctl(&["hold"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("holding at x"), "{out}");
    rig.wait_for("held and settled", Duration::from_secs(5), |s| {
        s.phase == ContactPhase::Hold as u32 && s.settled == 1 && s.held == 1
    });

    let (code, out, err) = ctl(&["estop"]);
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(rig.state().unwrap().mode, ControlMode::EStopped as u32);
    // Halted in contact at 14 N: the operator is told, and how to lift the probe.
    assert!(err.contains("still presses with"), "{err}");
    let (code, out, _) = ctl(&["status"]);
    assert_eq!(code, 0);
    assert!(
        out.contains("warning: the probe still presses") && out.contains("clear-fault"),
        "{out}"
    );
    let (code, _, err) = ctl(&["goto", "0.08", "0.07", "14"]);
    assert_eq!(code, 4, "{err}");
    let (code, _, err) = ctl(&["hand-guide"]);
    assert_eq!(code, 4, "{err}");
    assert!(err.contains("EStopped"), "{err}");
    let (code, out, err) = ctl(&["clear-fault"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("faults cleared"), "{out}");
    // A tare is refused in contact (the controller refuses it too).
    let (code, _, err) = ctl(&["tare"]);
    assert_eq!(code, 4, "{err}");
    assert!(err.contains("retract"), "{err}");
}

#[test]
fn the_demo_runs_a_scan_end_to_end_and_leaves_nothing_behind() {
    let rig = Rig::new("demo", |c| c);
    let out_dir = rig.dir.join("demo-out");
    // A budget of 25 (the issue allows a shorter scan than the paper's 50): the scan stops at
    // the diagnosis threshold, usually after 9-14 evaluations; the in-process harness with the
    // planner's own set-up (`sono-hil eval --planner-config config/sono.toml --max-evals 25`)
    // returned q* >= 0.84 on P1 in 12 of 12 seeds.
    let out = std::process::Command::new(binary("sonoctl"))
        .args(["demo", "--max-evals", "25", "--json", "--out"])
        .arg(&out_dir)
        .current_dir(env!("CARGO_MANIFEST_DIR").to_owned() + "/../..")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "demo failed:\n{stdout}\n{stderr}");
    let report: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let q = report["best"]["q_true"].as_f64().unwrap();
    assert!(q >= 0.8, "true quality at the returned pose {q}: {report}");
    for file in ["quality_map", "best_frame", "scan_log"] {
        let path = report["files"][file].as_str().unwrap();
        assert!(std::path::Path::new(path).exists(), "{file}: {path}");
    }
    assert!(
        image::open(report["files"]["quality_map"].as_str().unwrap()).is_ok(),
        "the map is a valid PNG"
    );
    assert!(stderr.contains("no shared-memory files left"), "{stderr}");
    let pid = stderr
        .split("namespace demo-")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .unwrap();
    let left = Ipc::shm_files(&Namespace::new(&format!("demo-{pid}")).unwrap());
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn sonoctl_runs_a_scan_with_progress_and_exports_its_map() {
    let mut rig = Rig::new("scan", |c| c);
    rig.start_world_and_controller("P1.toml");
    let config = rig.config.display().to_string();
    rig.spawn("sono-scorer", &["--config", &config]);
    rig.spawn("sono-planner", &["--config", &config]);
    let ctl = |args: &[&str]| {
        let mut all = vec!["--config", &config];
        all.extend_from_slice(args);
        rig.run("sonoctl", &all)
    };
    // A scan needs enabled drives: refused (exit 4) before.
    let (code, _, err) = ctl(&["scan", "start", "--max-evals", "4"]);
    assert_eq!(code, 4, "a scan must be refused while disabled: {err}");
    let (code, out, err) = ctl(&["enable"]);
    assert_eq!(code, 0, "{out}{err}");

    let (code, out, err) = ctl(&["scan", "start", "--max-evals", "4"]);
    assert_eq!(code, 0, "{out}\n{err}");
    // Not a terminal: one progress line per change, k of N with the best quality so far.
    let progress: Vec<&str> = err.lines().filter(|l| l.starts_with("scan ")).collect();
    assert!(progress.len() >= 4, "progress lines:\n{err}");
    assert!(
        progress.iter().any(|l| l.contains(" 1/4 | best q")),
        "{err}"
    );
    assert!(progress.iter().any(|l| l.contains(" 4/4 |")), "{err}");
    assert!(out.contains("returned pose"), "{out}");
    let (code, status, err) = ctl(&["scan", "status", "--json"]);
    assert_eq!(code, 0, "{err}");
    let status: serde_json::Value = serde_json::from_str(&status).expect("scan status JSON");
    assert_eq!(status["state"], "Done", "{status}");
    assert_eq!(status["iteration"], 4, "{status}");
    let held = rig.wait_for(
        "the probe to hold the returned pose",
        Duration::from_secs(15),
        |s| s.settled == 1,
    );
    let returned = &status["current_target"];
    assert!(
        (held.target_x_m - returned["x_m"].as_f64().unwrap()).abs() < 1e-6,
        "holding {} for {returned}",
        summary(&held)
    );
    // The scan slid the probe between its poses on the phantom: the sensor mounting check has
    // judged it, and agrees (no false alarm from the phantom's own contact and friction).
    assert_eq!(
        held.sensor_axes,
        SensorAxes::Agrees as u32,
        "{} deg",
        held.sensor_axes_angle_deg
    );

    // Settled on the returned pose: a demonstration of it, into a file of the test's own (the
    // planner may still lack K settled scores: sonoctl asks again until it has them).
    let demos = rig.dir.join("captured.csv");
    let demos_arg = demos.display().to_string();
    let (code, out, err) = ctl(&["demo", "capture", "--subject", "e2e", "--demos", &demos_arg]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.starts_with("CaptureDemo #") && out.contains(" ok: "),
        "{out}"
    );
    let (code, listed, err) = ctl(&["demo", "list", "--demos", &demos_arg, "--json"]);
    assert_eq!(code, 0, "{err}");
    let listed: serde_json::Value = serde_json::from_str(&listed).expect("demo list JSON");
    assert_eq!(listed.as_array().map(Vec::len), Some(1), "{listed}");
    assert_eq!(listed[0]["subject"], "e2e", "{listed}");
    assert!(
        (listed[0]["x_m"].as_f64().unwrap() - held.region_pos_m[0]).abs() < 2e-3,
        "{listed} vs {}",
        summary(&held)
    );

    let scan_id = status["scan_id"].as_u64().unwrap().to_string();
    let (png, csv) = (rig.dir.join("map.png"), rig.dir.join("map.csv"));
    let (code, out, err) = ctl(&[
        "map",
        "export",
        &scan_id,
        "--png",
        &png.display().to_string(),
        "--csv",
        &csv.display().to_string(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let image = image::open(&png).expect("the map is a valid PNG");
    assert!(image.width() >= 256 && image.height() >= 256);
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        rows.lines().count(),
        1 + 31 * 31,
        "header + the 31 x 31 map"
    );
    let (code, _, err) = ctl(&["map", "export", "999999", "--png", "/tmp/x.png"]);
    assert_eq!(code, 2, "an unknown scan is bad input: {err}");

    // While a scan runs, a goto would end it (the planner yields to another client's target):
    // refused, and the scan goes on.
    let (code, out, err) = ctl(&["scan", "start", "--max-evals", "10", "--detach"]);
    assert_eq!(code, 0, "{out}{err}");
    let (code, out, err) = ctl(&["goto", "0.07", "0.07", "12"]);
    assert_eq!(code, 4, "a goto during a scan must be refused: {out}{err}");
    assert!(err.contains("scan stop"), "{err}");
    let (code, status, err) = ctl(&["scan", "status", "--json"]);
    assert_eq!(code, 0, "{err}");
    let status: serde_json::Value = serde_json::from_str(&status).expect("scan status JSON");
    assert_eq!(status["state"], "Running", "{status}");
    // An operator's retract ends the scan: a retry's target would bring the probe down again.
    let (code, out, err) = ctl(&["retract"]);
    assert_eq!(code, 0, "{out}{err}");
    // "retracted" only once the probe is up (config/sono.toml: retract_height_m = 0.03).
    let up = rig.state().unwrap().region_pos_m[2];
    assert!(up >= 0.03 - 1e-3, "reported retracted at {up} m: {out}");
    let start = std::time::Instant::now();
    let status = loop {
        let (code, status, err) = ctl(&["scan", "status", "--json"]);
        assert_eq!(code, 0, "{err}");
        let status: serde_json::Value = serde_json::from_str(&status).expect("scan status JSON");
        if status["state"] != "Running" || start.elapsed() > Duration::from_secs(5) {
            break status;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(status["state"], "Aborted", "{status}");
    assert!(
        status["reason"].as_str().unwrap().contains("lifted off"),
        "{status}"
    );
    // Aborted at once (above) is what the old planner failed: it retried at its settle or
    // score timeout. And nothing brings the probe down after the abort either.
    std::thread::sleep(Duration::from_secs(4));
    let s = rig.state().unwrap();
    assert_eq!(s.phase, ContactPhase::Idle as u32, "{}", summary(&s));
}
