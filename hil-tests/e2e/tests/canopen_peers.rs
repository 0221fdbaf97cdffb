//! Our CANopen stack against stacks and tools nobody here wrote (issue 20): python-canopen
//! (PyPI `canopen`, on python-can through our `sono` interface over iceoryx2's own Python
//! bindings) as the drives under the real controller and as the master of one fake drive, and
//! Wireshark's CANopen dissector (`tshark`) on a capture of the controller's start-up and of a
//! forced fault. Each test fails when the other side disagrees.
//!
//! The peers run from the virtual environment `.ci/peers` makes (`hil-tests/peers/`: the
//! scripts, the EDS, the pinned requirements).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use sono_hil_e2e::{Rig, binary, peers_python, repo_root};

/// The `RobotState::fault_bits` bit named `name` in the wire's table.
fn fault_bit(name: &str) -> u32 {
    sono_ipc_types::FAULT_BITS
        .iter()
        .find(|(_, n)| *n == name)
        .unwrap_or_else(|| panic!("no fault bit {name}"))
        .0
}

/// One SDO download: index, sub-index, the value's bytes as sent (little endian).
type Download = (u16, u8, Vec<u8>);

/// The start-up plan of every drive, from the controller's log line
/// `start-up plan of drive node N: NMT pre-operational, K SDO downloads [0x6060:00 = 8 (i8),
/// ...], NMT start`.
fn logged_plans(log: &str) -> BTreeMap<u8, Vec<Download>> {
    let mut plans = BTreeMap::new();
    for line in log.lines() {
        let Some(rest) = line.split("start-up plan of drive node ").nth(1) else {
            continue;
        };
        let (node, rest) = rest.split_once(':').expect("node: ...");
        let list = rest
            .split_once('[')
            .and_then(|(_, r)| r.split_once(']'))
            .expect("[writes]")
            .0;
        let writes = list
            .split(", ")
            .map(|w| {
                // 0x1400:01 = 0x80000201 (u32)
                let (object, value) = w.split_once(" = ").expect("object = value");
                let (index, sub) = object.split_once(':').unwrap();
                let index = u16::from_str_radix(index.trim_start_matches("0x"), 16).unwrap();
                let sub = u8::from_str_radix(sub, 16).unwrap();
                let (number, ty) = value.split_once(" (").unwrap();
                let ty = ty.trim_end_matches(')');
                let unsigned = |s: &str| u64::from_str_radix(s.trim_start_matches("0x"), 16);
                let bytes = match ty {
                    "u8" => vec![unsigned(number).unwrap() as u8],
                    "u16" => (unsigned(number).unwrap() as u16).to_le_bytes().to_vec(),
                    "u32" => (unsigned(number).unwrap() as u32).to_le_bytes().to_vec(),
                    "i8" => number.parse::<i8>().unwrap().to_le_bytes().to_vec(),
                    "i16" => number.parse::<i16>().unwrap().to_le_bytes().to_vec(),
                    "i32" => number.parse::<i32>().unwrap().to_le_bytes().to_vec(),
                    other => panic!("type {other} in {w}"),
                };
                (index, sub, bytes)
            })
            .collect();
        plans.insert(node.trim().parse().unwrap(), writes);
    }
    plans
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// The JSON lines a peer printed (its log mixes them with python's warnings).
fn json_lines(log: &str) -> Vec<Value> {
    log.lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

fn peer(script: &str) -> String {
    repo_root()
        .join("hil-tests/peers")
        .join(script)
        .display()
        .to_string()
}

/// `--node BUS:ID` for every drive of the rig's bus plan.
fn drive_args(rig: &Rig) -> Vec<String> {
    let cfg = sono_rt_config::Config::load(&rig.config).unwrap();
    cfg.arm
        .drive_node_ids
        .iter()
        .zip(&cfg.arm.drive_buses)
        .flat_map(|(id, bus)| ["--node".to_owned(), format!("{bus}:{id}")])
        .collect()
}

/// Starts python-canopen's drives (one `LocalNode` each, `eds_for` giving some another EDS)
/// and then the controller.
fn start_python_drives_and_controller(rig: &mut Rig, eds_for: &[String]) {
    let namespace = rig.namespace.clone();
    let (script, eds) = (peer("canopen_devices.py"), peer("sono-drive.eds"));
    let mut args = vec![script.as_str(), "--namespace", &namespace, "--eds", &eds];
    let drives = drive_args(rig);
    args.extend(drives.iter().map(String::as_str));
    args.extend(eds_for.iter().map(String::as_str));
    rig.spawn_program("canopen-devices", &peers_python(), &args);
    rig.wait_for_log("canopen-devices", "\"ready\"", Duration::from_secs(30));
    let config = rig.config.display().to_string();
    rig.spawn(
        "sono-control",
        &["--config", &config, "--rt", "best-effort"],
    );
}

/// What the devices script printed per node after SIGTERM.
fn python_nodes(rig: &mut Rig) -> BTreeMap<u8, Value> {
    assert_eq!(
        rig.terminate("canopen-devices", Duration::from_secs(20)),
        Some(0),
        "{}",
        rig.logs()
    );
    json_lines(&rig.log("canopen-devices"))
        .into_iter()
        .filter(|v| v.get("downloads").is_some())
        .map(|v| (v["node"].as_u64().unwrap() as u8, v))
        .collect()
}

/// The controller's start-up against python-canopen's SDO servers: every download of the
/// logged plan taken, in order, with the value's exact size; NMT pre-operational then start;
/// the heartbeat at the period the controller wrote, which its consumer accepts; and the PDO
/// configuration python-canopen reads back is the configured one.
#[test]
fn the_controller_starts_python_canopen_drives_up() {
    let mut rig = Rig::new("pyco-dev", |c| c);
    start_python_drives_and_controller(&mut rig, &[]);
    rig.wait_for_log("sono-control", "DrivesConfigured", Duration::from_secs(30));
    // Longer than the heartbeat consumer's timeout, so a drive whose heartbeat it did not take
    // would be reported lost.
    std::thread::sleep(Duration::from_millis(1500));
    let log = rig.log("sono-control");
    let plans = logged_plans(&log);
    let nodes = python_nodes(&mut rig);
    let cfg = sono_rt_config::Config::load(&rig.config).unwrap();
    assert_eq!(plans.len(), cfg.arm.drive_node_ids.len(), "{log}");
    for &id in &cfg.arm.drive_node_ids {
        let node = &nodes[&id];
        let downloads: Vec<Download> = node["downloads"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| {
                (
                    d[0].as_u64().unwrap() as u16,
                    d[1].as_u64().unwrap() as u8,
                    hex(d[2].as_str().unwrap()),
                )
            })
            .collect();
        assert_eq!(
            downloads, plans[&id],
            "node {id}: downloads python-canopen took"
        );
        assert_eq!(
            node["uploads_by_peers"].as_array().unwrap().len(),
            0,
            "the start-up plan has no uploads"
        );
        assert_eq!(
            node["nmt"],
            serde_json::json!(["enter-pre-operational", "start"]),
            "node {id}"
        );
        assert_eq!(node["nmt_state"], "OPERATIONAL", "node {id}");
        assert_eq!(
            node["heartbeat_ms"],
            u64::from(cfg.arm.heartbeat_producer_ms),
            "node {id}"
        );
        let pdos = &node["pdos"];
        let id16 = u64::from(id);
        let check = |name: &str, cob: u64, enabled: bool, trans: u64, map: &[&str]| {
            let p = &pdos[name];
            assert_eq!(p["cob_id"], cob, "node {id} {name}: {p}");
            assert_eq!(p["enabled"], enabled, "node {id} {name}: {p}");
            if enabled {
                assert_eq!(p["trans_type"], trans, "node {id} {name}: {p}");
                assert_eq!(p["map"], serde_json::json!(map), "node {id} {name}: {p}");
            }
        };
        check(
            "rpdo1",
            0x200 + id16,
            true,
            1,
            &["0x6040:00/16", "0x607a:00/32"],
        );
        check(
            "tpdo1",
            0x180 + id16,
            true,
            1,
            &["0x6041:00/16", "0x6064:00/32"],
        );
        check(
            "tpdo2",
            0x280 + id16,
            true,
            u64::from(cfg.arm.velocity_every_syncs),
            &["0x606c:00/32"],
        );
        for (name, cob) in [
            ("rpdo2", 0x300),
            ("rpdo3", 0x400),
            ("rpdo4", 0x500),
            ("tpdo3", 0x380),
            ("tpdo4", 0x480),
        ] {
            check(name, cob + id16, false, 0, &[]);
        }
        assert_eq!(
            node["rpdo1_event_timer_ms"],
            u64::from(cfg.arm.rpdo_timeout_ms),
            "node {id}"
        );
        assert!(
            !log.contains(&format!("HeartbeatLost {{ node: {id} }}")),
            "node {id}'s python-canopen heartbeat was not taken:\n{log}"
        );
    }
    assert!(!log.contains("StartupFailed"), "{log}");
}

/// An EDS without an object the plan writes: python-canopen aborts the download, and the
/// controller's start-up stops with an error naming the node, the object and the abort code,
/// and latches the StartupFailed fault.
#[test]
fn an_eds_without_an_object_stops_start_up_naming_node_object_and_abort_code() {
    let mut rig = Rig::new("pyco-bad", |c| c);
    // Node 3's EDS lacks 0x6065 (the following error window the plan writes).
    let eds = std::fs::read_to_string(peer("sono-drive.eds")).unwrap();
    let start = eds.find("[6065]\n").expect("the EDS declares 0x6065");
    let end = start + 1 + eds[start + 1..].find("\n[").unwrap() + 1;
    let bad = rig.dir.join("no-6065.eds");
    std::fs::write(&bad, format!("{}{}", &eds[..start], &eds[end..])).unwrap();
    let eds_for = ["--eds-for".to_owned(), format!("3={}", bad.display())];
    start_python_drives_and_controller(&mut rig, &eds_for);
    rig.wait_for_log(
        "sono-control",
        "start-up of drive node 3 failed",
        Duration::from_secs(30),
    );
    let log = rig.log("sono-control");
    let line = log
        .lines()
        .find(|l| l.contains("start-up of drive node 3 failed"))
        .unwrap();
    assert!(line.contains("(0x6065:00)"), "{line}");
    assert!(line.contains("SDO abort 0x06020000"), "{line}");
    assert!(line.contains("object does not exist"), "{line}");
    assert!(log.contains("fault latched: StartupFailed"), "{log}");
    let startup_failed = fault_bit("StartupFailed");
    rig.wait_for("StartupFailed in the state", Duration::from_secs(10), |s| {
        s.fault_bits & startup_failed != 0
    });
    let nodes = python_nodes(&mut rig);
    let downloads = nodes[&3]["downloads"].as_array().unwrap();
    assert!(
        downloads.iter().all(|d| d[0] != 0x6065),
        "python-canopen stored nothing for 0x6065"
    );
    assert_ne!(
        nodes[&3]["nmt_state"], "OPERATIONAL",
        "node 3 was not started"
    );
    assert_eq!(nodes[&1]["nmt_state"], "OPERATIONAL");
}

/// python-canopen's BaseNode402 as the master of fake drive 1: identity and PDO configuration
/// read over SDO, CSP set, Operation enabled and back through the CiA 402 state machine with
/// TPDOs on its SYNC, then the EMCY of an injected fault decoded and the fault reset.
#[test]
fn python_canopen_masters_a_fake_drive_through_cia402() {
    let mut rig = Rig::new("pyco-master", |c| c);
    let config = rig.config.display().to_string();
    rig.spawn("sono-fake-arm", &["--config", &config]);
    let channel = format!("{}/can", rig.namespace);
    let (script, eds) = (peer("canopen_master.py"), peer("sono-drive.eds"));
    rig.spawn_program(
        "canopen-master",
        &peers_python(),
        &[&script, "--channel", &channel, "--node", "1", "--eds", &eds],
    );
    rig.wait_for_log("canopen-master", "ready_for_fault", Duration::from_secs(60));
    let (code, out, err) = rig.run(
        "sono-fake-arm",
        &[
            "inject",
            "--config",
            &config,
            "--nodes",
            "1",
            "drive-fault",
            "21808", // 0x5530
        ],
    );
    assert_eq!(code, 0, "{out}{err}");
    let exit = rig.wait_exit("canopen-master", Duration::from_secs(60));
    let log = rig.log("canopen-master");
    assert_eq!(exit, Some(0), "{log}");
    let seen = json_lines(&log)
        .into_iter()
        .find(|v| v.get("node").is_some())
        .expect("the master's report");
    assert!(seen.get("error").is_none(), "{seen}");
    assert_eq!(seen["nmt_after_preop"], "PRE-OPERATIONAL");
    assert_eq!(seen["device_type"], "0x00020192");
    assert_eq!(seen["device_name"], "sono fake CiA 402 drive");
    assert_eq!(
        seen["identity"],
        serde_json::json!([0, 0x402, 0x0001_0000, 1])
    );
    assert_eq!(
        seen["enabled_pdos"],
        serde_json::json!(["RPDO1", "TPDO1", "TPDO2"])
    );
    let pdo = |name: &str, cob: &str, map: &[&str]| {
        assert_eq!(seen[name]["cob_id"], cob, "{seen}");
        assert_eq!(seen[name]["map"], serde_json::json!(map), "{seen}");
    };
    pdo("rpdo1", "0x201", &["0x6040:00/16", "0x607a:00/32"]);
    pdo("tpdo1", "0x181", &["0x6041:00/16", "0x6064:00/32"]);
    pdo("tpdo2", "0x281", &["0x606c:00/32"]);
    assert_eq!(seen["op_mode"], "CYCLIC SYNCHRONOUS POSITION");
    assert_eq!(
        seen["states"],
        serde_json::json!(["OPERATION ENABLED", "SWITCH ON DISABLED"])
    );
    assert!(
        seen["tpdo1_per_s_enabled"].as_f64().unwrap() > 0.0,
        "no TPDO1 after SYNC while enabled: {seen}"
    );
    assert_eq!(seen["emcy"]["code"], "0x5530", "{seen}");
    let register = seen["emcy"]["register"].as_u64().unwrap();
    assert_eq!(
        register & 1,
        1,
        "CiA 301: the generic error bit is set with any error"
    );
    assert_eq!(seen["faulted"], true);
    assert_eq!(seen["after_reset"], "OPERATION ENABLED");
}

/// Runs tshark on `pcapng`, decoding CAN as CANopen, with `extra` arguments.
fn tshark(pcapng: &Path, extra: &[&str]) -> String {
    let out = Command::new("tshark")
        .arg("-r")
        .arg(pcapng)
        .args(["-d", "can.subdissector,canopen"])
        .args(extra)
        .output()
        .expect("tshark runs (apt-get install tshark; .ci/peers installs it)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A capture of the controller's whole start-up and a forced fault (an EMCY, then a drive's
/// heartbeat stopping), read by Wireshark's CANopen dissector: no frame malformed, the SDO
/// downloads it decodes are exactly the logged plan, every one confirmed, and the EMCY code.
#[test]
fn tshark_decodes_the_controllers_start_up_as_the_plan_it_logged() {
    let mut rig = Rig::new("pyco-tshark", |c| c);
    let cfg = sono_rt_config::Config::load(&rig.config).unwrap();
    let buses: Vec<u8> = {
        let mut b = cfg.arm.drive_buses.clone();
        b.sort_unstable();
        b.dedup();
        b
    };
    let mut captures = Vec::new();
    for bus in &buses {
        let pcapng = rig.dir.join(format!("bus{bus}.pcapng"));
        let log = rig.dir.join(format!("bus{bus}.log"));
        let name = format!("dump{bus}");
        rig.spawn_program(
            &name,
            &binary("sono-can"),
            &[
                "dump",
                "--namespace",
                &rig.namespace.clone(),
                "--bus",
                &bus.to_string(),
                "--pcapng",
                pcapng.to_str().unwrap(),
                "--log",
                log.to_str().unwrap(),
            ],
        );
        captures.push((name, pcapng));
    }
    std::thread::sleep(Duration::from_millis(500));
    rig.start_controller_on_flat_surface();
    let config = rig.config.display().to_string();
    // A forced fault on drive 1: its EMCY, then its heartbeat stops.
    let inject = |args: &[&str]| {
        let mut all = vec!["inject", "--config", &config, "--nodes", "1"];
        all.extend_from_slice(args);
        let (code, out, err) = rig.run("sono-fake-arm", &all);
        assert_eq!(code, 0, "{out}{err}");
    };
    inject(&["drive-fault", "21808"]);
    rig.wait_for_log("sono-control", "EMCY from node 1", Duration::from_secs(10));
    inject(&["stop-heartbeats"]);
    rig.wait_for_log(
        "sono-control",
        "HeartbeatLost { node: 1 }",
        Duration::from_secs(10),
    );
    let log = rig.log("sono-control");
    let plans = logged_plans(&log);
    // Stop the captures (SIGTERM: they close their files) before reading them.
    for (name, _) in &captures {
        assert_eq!(
            rig.terminate(name, Duration::from_secs(10)),
            Some(0),
            "{}",
            rig.logs()
        );
    }
    let mut decoded: BTreeMap<u8, Vec<Download>> = BTreeMap::new();
    for (_, pcapng) in &captures {
        let bad = tshark(
            pcapng,
            &["-Y", "_ws.malformed || _ws.expert.severity >= error"],
        );
        assert!(bad.trim().is_empty(), "malformed or in error:\n{bad}");
        // Initiate download requests: the node, n (bytes not holding data), index, sub, data.
        let rows = tshark(
            pcapng,
            &[
                "-Y",
                "canopen.sdo.ccs == 1",
                "-T",
                "fields",
                "-E",
                "separator=,",
                "-e",
                "canopen.node_id",
                "-e",
                "canopen.sdo.n",
                "-e",
                "canopen.sdo.main_idx",
                "-e",
                "canopen.sdo.sub_idx",
                "-e",
                "canopen.sdo.data.bytes",
            ],
        );
        for row in rows.lines() {
            let f: Vec<&str> = row.split(',').collect();
            let node = u32::from_str_radix(f[0].trim_start_matches("0x"), 16).unwrap() as u8;
            let n: usize = f[1].parse().unwrap();
            let index = u16::from_str_radix(f[2].trim_start_matches("0x"), 16).unwrap();
            let sub = u8::from_str_radix(f[3].trim_start_matches("0x"), 16).unwrap();
            let data = hex(f[4]);
            decoded
                .entry(node)
                .or_default()
                .push((index, sub, data[..4 - n].to_vec()));
        }
        let requests = tshark(pcapng, &["-Y", "canopen.sdo.ccs == 1"])
            .lines()
            .count();
        let confirmed = tshark(pcapng, &["-Y", "canopen.sdo.scs == 3"])
            .lines()
            .count();
        assert_eq!(requests, confirmed, "every download confirmed by its drive");
        let aborts = tshark(pcapng, &["-Y", "canopen.sdo.abort_code"]);
        assert!(aborts.trim().is_empty(), "aborted: {aborts}");
    }
    assert_eq!(
        decoded, plans,
        "what tshark decoded against the logged plan"
    );
    // The fault: tshark decodes node 1's EMCY with its code, on the first bus's capture.
    let emcy = tshark(
        &captures[0].1,
        &[
            "-Y",
            "canopen.em.err_code",
            "-T",
            "fields",
            "-e",
            "canopen.node_id",
            "-e",
            "canopen.em.err_code",
        ],
    );
    assert!(
        emcy.lines().any(|l| l == "0x00000001\t0x5530"),
        "node 1's EMCY 0x5530 not decoded:\n{emcy}"
    );
    // And its heartbeat stops while node 2's, on the same bus, goes on: tshark decodes both,
    // and node 2 has beaten after node 1's last.
    let last_heartbeat = |id: &str| -> f64 {
        let rows = tshark(
            &captures[0].1,
            &[
                "-Y",
                &format!("can.id == {id} && canopen.nmt_guard.state"),
                "-T",
                "fields",
                "-e",
                "frame.time_epoch",
            ],
        );
        rows.lines()
            .filter_map(|l| l.parse().ok())
            .fold(f64::NAN, f64::max)
    };
    let (node1, node2) = (last_heartbeat("0x701"), last_heartbeat("0x702"));
    assert!(
        node1.is_finite() && node2 > node1,
        "heartbeats: node 1 last {node1}, node 2 last {node2}"
    );

    // The candump -l log of the same bus, read by can-utils' own parser (log2long shares
    // canplayer's): the same frames, in the same order, as tshark read from the pcapng.
    let log = rig.dir.join(format!("bus{}.log", buses[0]));
    let long = Command::new("log2long")
        .stdin(std::fs::File::open(&log).unwrap())
        .output()
        .expect("log2long runs (can-utils; .ci/peers installs it)");
    assert!(long.status.success());
    let from_log: Vec<String> = String::from_utf8_lossy(&long.stdout)
        .lines()
        .map(|l| {
            // (1797944292.200611)  ns/can  601   [8]  2F 60 60 00 08 00 00 00   '/``.....'
            let f: Vec<&str> = l.split_whitespace().collect();
            let n: usize = f[3].trim_matches(|c| c == '[' || c == ']').parse().unwrap();
            format!("{},{}", f[2], f[4..4 + n].concat().to_lowercase())
        })
        .collect();
    // (Without the CANopen dissector, and without the heuristic ones that take some frames
    // for AUTOSAR's: each keeps the data bytes for itself.)
    let raw = Command::new("tshark")
        .arg("-r")
        .arg(&captures[0].1)
        .args([
            "--disable-protocol",
            "autosar-nm",
            "--disable-protocol",
            "signal_pdu",
        ])
        .args(["--disable-protocol", "ipdum"])
        .args([
            "-T",
            "fields",
            "-E",
            "separator=,",
            "-e",
            "can.id",
            "-e",
            "data.data",
        ])
        .output()
        .unwrap();
    assert!(raw.status.success());
    let from_pcapng: Vec<String> = String::from_utf8_lossy(&raw.stdout)
        .lines()
        .map(|l| {
            let (id, data) = l.split_once(',').unwrap();
            format!("{:03X},{data}", id.parse::<u32>().unwrap())
        })
        .collect();
    assert!(!from_log.is_empty());
    assert_eq!(
        from_log.len(),
        from_pcapng.len(),
        "frames in the log and the pcapng"
    );
    if let Some((i, (a, b))) = from_log
        .iter()
        .zip(&from_pcapng)
        .enumerate()
        .find(|(_, (a, b))| a != b)
    {
        panic!("frame {i}: {a} in the log (log2long), {b} in the pcapng (tshark)");
    }
}
