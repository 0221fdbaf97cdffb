//! Controller commands: status, enable, disable, estop, clear-fault, retract, hold, hand-guide,
//! goto.

use std::time::{Duration, Instant};

use sono_ipc::now_ns;
use sono_ipc_types::{
    CommandKind, ContactPhase, ControlCommand, ControlMode, FAULT_BITS, Header, RejectReason,
    RobotState, SensorAxes, WireEnum, topics,
};

use crate::Command;
use crate::exit::Exit;
use crate::link::Link;

const STATE_TIMEOUT: Duration = Duration::from_secs(3);

/// Runs one controller command.
pub fn run(link: &Link, command: &Command) -> Result<(), Exit> {
    let states = link.states()?;
    match command {
        Command::Status { json, watch } => status(link, &states, *json, *watch),
        Command::Enable => {
            let state = link.latest_state(&states, STATE_TIMEOUT)?;
            match mode(&state) {
                ControlMode::Disabled => {}
                ControlMode::Enabled => {
                    println!("already enabled");
                    return Ok(());
                }
                other => {
                    return Err(Exit::Refused(format!(
                        "cannot enable: the controller is {other:?}{}; see `sonoctl status`, \
                         then `sonoctl clear-fault`",
                        faults_text(&state)
                    )));
                }
            }
            // The controller refuses it too: enabled there, it would pull the probe into the
            // box on its own.
            let sf = &link.config.safety;
            let p = state.region_pos_m;
            let boxed = [sf.workspace_x_m, sf.workspace_y_m, sf.workspace_z_m];
            if (0..3).any(|i| p[i] < boxed[i][0] - 1e-3 || p[i] > boxed[i][1] + 1e-3) {
                return Err(Exit::Refused(format!(
                    "cannot enable: the probe tip is at x {:.3}, y {:.3}, z {:.3} m, outside the \
                     workspace box x {:?}, y {:?}, z {:?} m (`[safety]`): move the arm inside \
                     with the drives' own tools first",
                    p[0], p[1], p[2], boxed[0], boxed[1], boxed[2]
                )));
            }
            send(link, CommandKind::Enable)?;
            wait_for(
                link,
                &states,
                Duration::from_secs(10),
                "the drives to enable",
                |s| mode(s) == ControlMode::Enabled,
            )?;
            println!("enabled");
            Ok(())
        }
        Command::Disable => {
            let before = link.latest_state(&states, STATE_TIMEOUT)?;
            // Sent whatever the mode (disabling is always allowed), but only an enabled
            // controller retracts first: say what really happened.
            send(link, CommandKind::Disable)?;
            let s = if mode(&before) == ControlMode::Enabled {
                let s = wait_for(
                    link,
                    &states,
                    Duration::from_secs(20),
                    "retract and disable",
                    |s| mode(s) != ControlMode::Enabled,
                )?;
                println!("retracted and {:?}", mode(&s));
                s
            } else {
                println!("not enabled ({:?}): nothing was retracted", mode(&before));
                before
            };
            if let Some(warning) = pressing_warning(link, &s) {
                eprintln!("sonoctl: {warning}");
            }
            Ok(())
        }
        Command::Estop => {
            // Always sent, whatever the state: stopping is always allowed.
            send_estop(link)?;
            wait_for(link, &states, Duration::from_secs(2), "the EStop", |s| {
                mode(s) == ControlMode::EStopped
            })?;
            println!(
                "EStopped: the probe retracts along its axis, then the drives hold it; latched \
                 until `sonoctl clear-fault`"
            );
            // Drives that no longer follow hold the arm where it is: in contact, it may keep
            // pressing.
            if let Ok(state) = link.latest_state(&states, STATE_TIMEOUT)
                && let Some(warning) = pressing_warning(link, &state)
            {
                eprintln!("sonoctl: {warning}");
            }
            Ok(())
        }
        Command::ClearFault => {
            send(link, CommandKind::ClearFault)?;
            let s = wait_for(
                link,
                &states,
                Duration::from_secs(5),
                "faults to clear",
                |s| s.fault_bits == 0,
            )?;
            println!("faults cleared; the controller is {:?}", mode(&s));
            Ok(())
        }
        Command::Retract => {
            require_enabled(link, &states, "retract")?;
            send(link, CommandKind::Retract)?;
            // Done when the probe is up, not merely Idle: a controller enabled in contact is
            // Idle before the retract has moved anything.
            let height_m = link.config.control.phases.retract_height_m;
            let s = wait_for(link, &states, Duration::from_secs(20), "the retract", |s| {
                s.phase == ContactPhase::Idle as u32 && s.region_pos_m[2] >= height_m - 1e-3
            })?;
            println!(
                "retracted: {:.1} mm above the surface, {:.1} N",
                s.region_pos_m[2] * 1e3,
                s.contact_force_n
            );
            Ok(())
        }
        Command::Hold => {
            require_enabled(link, &states, "hold")?;
            send(link, CommandKind::Hold)?;
            // The law holds from an approach, a ramp or a contact; in the air or lifting off
            // there is nothing to hold (a retract is never paused).
            let s = wait_for(link, &states, Duration::from_secs(1), "the hold", |s| {
                s.held == 1 || matches!(s.phase(), Ok(ContactPhase::Idle | ContactPhase::Retract))
            })?;
            if s.held == 1 {
                println!(
                    "holding at x {:.4} m, y {:.4} m, {:.1} N",
                    s.region_pos_m[0], s.region_pos_m[1], s.contact_force_n
                );
            } else {
                println!(
                    "nothing to hold: the probe is {} (a retract is never paused)",
                    s.phase().map_or("?".to_owned(), |p| format!("{p:?}"))
                );
            }
            Ok(())
        }
        Command::HandGuide => hand_guide(link, &states),
        Command::CheckSensor { side_m } => check_sensor(link, &states, *side_m),
        Command::Tare => {
            let state = link.latest_state(&states, STATE_TIMEOUT)?;
            // The controller's rule: Idle, and reading no contact or well above the surface.
            let phases = &link.config.control.phases;
            let idle = state.phase == ContactPhase::Idle as u32;
            let clear = state.contact_force_n.abs() < phases.contact_force_n
                || state.region_pos_m[2] >= 0.5 * phases.retract_height_m;
            if !(idle && clear) {
                return Err(Exit::Refused(format!(
                    "cannot tare in contact ({:.1} N, {:.1} mm above the surface): `sonoctl \
                     retract` first",
                    state.contact_force_n,
                    state.region_pos_m[2] * 1e3
                )));
            }
            let (tares, failures) = (state.sensor_tares, state.sensor_tare_failures);
            let refused = state.rejected[RejectReason::OtherInvalid as usize];
            send(link, CommandKind::TareForceSensor)?;
            let s = wait_for(link, &states, Duration::from_secs(5), "the tare", |s| {
                s.sensor_tares != tares
                    || s.sensor_tare_failures != failures
                    || s.rejected[RejectReason::OtherInvalid as usize] != refused
            })?;
            if s.sensor_tares != tares {
                println!("tared: the sensor reads {:.2} N", norm(s.force_n));
                Ok(())
            } else if s.sensor_tare_failures != failures {
                Err(Exit::Failed(
                    "the F/T sensor did not take the tare (SDO abort or timeout: see the \
                     controller's log)"
                        .to_owned(),
                ))
            } else {
                Err(Exit::Refused(
                    "the controller refused the tare (not idle out of contact, or a transfer \
                     already running)"
                        .to_owned(),
                ))
            }
        }
        Command::Goto {
            x_m,
            y_m,
            force_n,
            max_speed_m_s,
            wait,
            timeout_s,
        } => {
            // 0 on the wire asks for the configured speed: an explicit 0 is a mistake here.
            if max_speed_m_s.is_some_and(|v| v.is_nan() || v <= 0.0) {
                return Err(Exit::BadInput(format!(
                    "--max-speed-m-s {}: must be a positive speed (leave it out for the \
                     controller's configured speed)",
                    max_speed_m_s.unwrap_or_default()
                )));
            }
            let speed = max_speed_m_s.unwrap_or(0.0);
            let limits = link.config.target_limits();
            limits
                .check(*x_m, *y_m, *force_n, speed)
                .map_err(|e| Exit::BadInput(format!("goto {x_m} {y_m} {force_n}: {e}")))?;
            // Checked before anything is sent: the wait must not fail once the arm moves.
            let timeout = Duration::try_from_secs_f64(*timeout_s)
                .ok()
                .filter(|d| !d.is_zero())
                .ok_or_else(|| {
                    Exit::BadInput(format!(
                        "--timeout-s {timeout_s}: must be a positive number of seconds"
                    ))
                })?;
            require_enabled(link, &states, "goto")?;
            // The planner would yield its scan to this target: a goto typed into the wrong
            // terminal must not end a scan half-way.
            if let Some(id) = crate::scan::running_scan(link) {
                return Err(Exit::Refused(format!(
                    "cannot goto: scan {id} is running and would be aborted (`sonoctl scan stop` \
                     first)"
                )));
            }
            let wait_for_settling = wait.then_some(timeout);
            match move_to(
                link,
                &states,
                [*x_m, *y_m, *force_n],
                speed,
                wait_for_settling,
            )? {
                None => println!("moving to x {x_m} m, y {y_m} m, {force_n} N"),
                Some(s) => println!(
                    "settled at x {:.4} m, y {:.4} m, {:.1} N",
                    s.region_pos_m[0], s.region_pos_m[1], s.contact_force_n
                ),
            }
            Ok(())
        }
        _ => unreachable!("dispatched in main"),
    }
}

/// Sends a Goto to region x, y and force `to` (speed 0: the configured one) and, with
/// `settle_timeout`, waits until it has settled there (the state then) or something else took
/// over from it (refused).
fn move_to(
    link: &Link,
    states: &sono_ipc::Subscriber<RobotState>,
    to: [f64; 3],
    max_speed_m_s: f64,
    settle_timeout: Option<Duration>,
) -> Result<Option<RobotState>, Exit> {
    let [x_m, y_m, force_n] = to;
    let seq = publish(link, |header| ControlCommand {
        max_speed_m_s,
        ..ControlCommand::goto(header, x_m, y_m, force_n)
    })?;
    let accepted = wait_for(
        link,
        states,
        Duration::from_secs(2),
        "the controller to accept the target",
        |s| s.target_seq == seq,
    );
    if accepted.is_err() {
        let reason = last_rejection(&link.latest_state(states, STATE_TIMEOUT)?);
        return Err(Exit::Refused(format!(
            "the controller did not take the target (last rejection: {reason})"
        )));
    }
    let Some(timeout) = settle_timeout else {
        return Ok(None);
    };
    // Done when settled on this target, or when something else took over from it.
    let s = wait_for(link, states, timeout, "settled", |s| {
        s.target_seq != seq || s.settled == 1
    })
    .map_err(|e| match e {
        // The controller goes on with the move: only this command stopped waiting.
        Exit::Timeout(m) => Exit::Timeout(format!(
            "{m}; the move goes on (`sonoctl status`, `sonoctl hold` stops it)"
        )),
        other => other,
    })?;
    if s.target_seq != seq {
        let by = if s.target_seq == 0 {
            "hand guiding, a clear-fault or a disable".to_owned()
        } else {
            format!("target {}", s.target_seq)
        };
        return Err(Exit::Refused(format!(
            "the move was superseded by {by} before it settled"
        )));
    }
    Ok(Some(s))
}

/// Slides a held contact round a square and back, then says what the controller's sensor
/// mounting check found.
fn check_sensor(
    link: &Link,
    states: &sono_ipc::Subscriber<RobotState>,
    side_m: f64,
) -> Result<(), Exit> {
    if !(side_m.is_finite() && (0.01..=0.05).contains(&side_m)) {
        return Err(Exit::BadInput(format!(
            "--side-m {side_m}: must be within 0.01..=0.05 m (a shorter slide is mostly the \
             start the check leaves out)"
        )));
    }
    let state = held_contact(link, states, "check the sensor")?;
    // Its four moves would replace the scan's targets one after the other.
    if let Some(id) = crate::scan::running_scan(link) {
        return Err(Exit::Refused(format!(
            "cannot check the sensor: scan {id} is running (`sonoctl scan stop` first)"
        )));
    }
    if state.settled != 1 || state.target_seq == 0 {
        return Err(Exit::Refused(
            "cannot check the sensor: the probe is not settled on a target (`sonoctl goto X Y \
             FORCE --wait` first)"
                .to_owned(),
        ));
    }
    let (x0, y0, f) = (state.target_x_m, state.target_y_m, state.target_force_n);
    // Away from the workspace's nearer edge on each axis, so that the square stays inside.
    let s = &link.config.safety;
    let toward = |v: f64, [lo, hi]: [f64; 2]| {
        if v + side_m <= hi {
            side_m
        } else if v - side_m >= lo {
            -side_m
        } else {
            0.0
        }
    };
    let (dx, dy) = (toward(x0, s.workspace_x_m), toward(y0, s.workspace_y_m));
    if dx == 0.0 || dy == 0.0 {
        return Err(Exit::Refused(format!(
            "cannot slide a {side_m} m square from x {x0:.4} m, y {y0:.4} m inside the \
             workspace; give a smaller --side-m"
        )));
    }
    // Slow enough for a first slide on a new rig, fast enough for friction (>= 3 mm/s).
    let speed = 0.01_f64.min(link.config.control.xy.max_speed_m_s);
    let timeout = Duration::from_secs_f64(10.0 + 2.0 * side_m / speed);
    for (x, y) in [(x0 + dx, y0), (x0 + dx, y0 + dy), (x0, y0 + dy), (x0, y0)] {
        move_to(link, states, [x, y, f], speed, Some(timeout))?;
    }
    let now = link.latest_state(states, STATE_TIMEOUT)?;
    match now.sensor_axes() {
        Ok(SensorAxes::Agrees) => {
            println!("F/T sensor {}", sensor_axes_text(link, &now));
            Ok(())
        }
        Ok(SensorAxes::Disagrees) => Err(Exit::Refused(format!(
            "F/T sensor {}",
            sensor_axes_text(link, &now)
        ))),
        _ => Err(Exit::Failed(format!(
            "F/T sensor mounting still unchecked after sliding round a {side_m} m square: the \
             friction read is too small to judge (under 0.3 N: a lubricated surface?), or the \
             slides were too slow; try a larger --side-m or a higher force"
        ))),
    }
}

/// The state, if the probe holds a contact (enabled, phase Hold, pressing); else why not.
fn held_contact(
    link: &Link,
    states: &sono_ipc::Subscriber<RobotState>,
    what: &str,
) -> Result<RobotState, Exit> {
    let state = link.latest_state(states, STATE_TIMEOUT)?;
    if mode(&state) != ControlMode::Enabled {
        return Err(not_enabled(what, &state));
    }
    let contact_n = link.config.control.phases.contact_force_n;
    let phase = ContactPhase::from_code(state.phase);
    if phase != Some(ContactPhase::Hold) || state.contact_force_n <= contact_n {
        let phase = phase.map_or_else(|| format!("phase {}", state.phase), |p| format!("{p:?}"));
        return Err(Exit::Refused(format!(
            "cannot {what}: the probe is not holding a contact ({phase}, {:.1} N); press \
             first with `sonoctl goto X Y FORCE --wait`",
            state.contact_force_n
        )));
    }
    Ok(state)
}

fn norm(v: [f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Why the controller would refuse hand guiding because of the sensor's lateral reading, if
/// it would (the same rules as its own).
fn sensor_refusal(link: &Link, state: &RobotState) -> Option<String> {
    let hg = &link.config.control.hand_guide;
    match state.sensor_axes() {
        Ok(SensorAxes::Disagrees) => return Some(sensor_axes_refusal(link, state)),
        Ok(SensorAxes::Agrees) => {}
        _ if hg.require_sensor_check => {
            return Some(
                "hand guiding refused until the controller has checked the F/T sensor's \
                 mounting against sliding friction: run `sonoctl check-sensor` first"
                    .to_owned(),
            );
        }
        _ => {}
    }
    None
}

/// Starts hand guiding from a held contact and says how it works.
fn hand_guide(link: &Link, states: &sono_ipc::Subscriber<RobotState>) -> Result<(), Exit> {
    let state = link.latest_state(states, STATE_TIMEOUT)?;
    if state.phase == ContactPhase::HandGuide as u32 && mode(&state) == ControlMode::Enabled {
        println!("already hand guiding");
        return Ok(());
    }
    let state = held_contact(link, states, "hand-guide")?;
    if let Some(why) = sensor_refusal(link, &state) {
        return Err(Exit::Refused(why));
    }
    let refused_before = state.rejected[RejectReason::SensorAxes as usize];
    send(link, CommandKind::HandGuide)?;
    let started = wait_for(
        link,
        states,
        Duration::from_secs(2),
        "hand guiding to start",
        |s| s.phase == ContactPhase::HandGuide as u32,
    );
    if started.is_err() {
        let now = link.latest_state(states, STATE_TIMEOUT)?;
        if now.rejected[RejectReason::SensorAxes as usize] != refused_before {
            let why = sensor_refusal(link, &now).unwrap_or_else(|| {
                format!(
                    "hand guiding refused: while sliding, the F/T sensor read a standing lateral \
                     force (one that does not turn with the motion) of more than half the \
                     {:.1} N deadband, which would move a released probe by itself: a sloped \
                     surface, a tilted sensor or drift since the tare (the controller's log \
                     gives it); `sonoctl retract`, `sonoctl tare`, then `sonoctl check-sensor` \
                     on a level spot",
                    link.config.control.hand_guide.deadband_n
                )
            });
            return Err(Exit::Refused(why));
        }
        let reason = last_rejection(&now);
        return Err(Exit::Refused(format!(
            "the controller did not start hand guiding (last rejection: {reason})"
        )));
    }
    if state.sensor_axes() != Ok(SensorAxes::Agrees) {
        println!(
            "note: the F/T sensor's mounting is not checked yet (`sonoctl check-sensor`): make \
             sure the probe follows a light push"
        );
    }
    let hg = &link.config.control.hand_guide;
    println!(
        "hand guiding at {:.1} N: push the probe sideways by more than {:.1} N to move it \
         ({:.0} mm/s per N beyond that, at most {:.0} mm/s); `sonoctl hold` leaves it where it \
         is, then `sonoctl demo capture --subject S` records the view",
        state.target_force_n,
        hg.deadband_n,
        hg.gain_m_s_per_n * 1e3,
        hg.max_speed_m_s * 1e3
    );
    Ok(())
}

/// Why hand guiding is refused when the sensor reads friction off the motion.
fn sensor_axes_refusal(link: &Link, state: &RobotState) -> String {
    format!(
        "hand guiding refused: the F/T sensor is mounted otherwise than [kinematics] \
         ft_sensor_rpy_deg = {} says (the friction of the sliding probe reads {:.0} degrees off \
         its motion, about 0 expected); {}, then restart sono-control",
        rpy_text(link.config.kinematics.ft_sensor_rpy_deg),
        state.sensor_axes_angle_deg,
        sensor_axes_fix(link, state)
    )
}

/// The mounting the friction points to, as the config would say it.
fn sensor_axes_fix(link: &Link, state: &RobotState) -> String {
    let fixed = sono_motion::sensor_axes::corrected_mounting(
        link.config.kinematics.ft_sensor_rpy_deg,
        state.sensor_axes_angle_deg.to_radians(),
    );
    format!(
        "the friction puts it at about ft_sensor_rpy_deg = {} (check the mounting; a turn \
         about the probe axis is assumed)",
        rpy_text(fixed)
    )
}

fn rpy_text(rpy_deg: [f64; 3]) -> String {
    format!("[{:.1}, {:.1}, {:.1}]", rpy_deg[0], rpy_deg[1], rpy_deg[2])
}

/// What `status` says about the sensor's mounting.
fn sensor_axes_text(link: &Link, s: &RobotState) -> String {
    match s.sensor_axes() {
        Ok(SensorAxes::Unchecked) => {
            "mounting not checked yet (no slides in contact in varied directions since the \
             controller started: `sonoctl check-sensor`)"
                .to_owned()
        }
        Ok(SensorAxes::Agrees) => format!(
            "mounted as configured (sliding friction {:+.0} degrees off the motion)",
            s.sensor_axes_angle_deg
        ),
        Ok(SensorAxes::Disagrees) => format!(
            "NOT mounted as configured: sliding friction reads {:+.0} degrees off the motion; \
             hand guiding refused; {}",
            s.sensor_axes_angle_deg,
            sensor_axes_fix(link, s)
        ),
        Err(_) => format!("unknown check code {}", s.sensor_axes),
    }
}

/// The controller's last rejection, named.
fn last_rejection(state: &RobotState) -> String {
    RejectReason::from_code(state.last_reject_reason)
        .map_or("unknown".to_owned(), |r| format!("{r:?}"))
}

fn mode(state: &RobotState) -> ControlMode {
    state.mode().unwrap_or(ControlMode::Faulted)
}

/// The latched faults by name, for a message: empty when there are none.
fn faults_text(state: &RobotState) -> String {
    if state.fault_bits == 0 {
        String::new()
    } else {
        format!(
            " (faults: {}; bits {:#x})",
            fault_names(state.fault_bits).join(", "),
            state.fault_bits
        )
    }
}

/// The refusal of `what` by a controller that is not enabled, with the step that gets it there
/// (an EStop or a fault must be cleared before `enable` is taken).
pub fn not_enabled(what: &str, state: &RobotState) -> Exit {
    let mode = mode(state);
    let next = match mode {
        ControlMode::EStopped | ControlMode::Faulted => {
            "clear it with `sonoctl clear-fault` (`sonoctl status` says why), then `sonoctl enable`"
        }
        ControlMode::Starting => "wait until it has configured the drives (`sonoctl status`)",
        _ => "run `sonoctl enable` first",
    };
    Exit::Refused(format!(
        "cannot {what}: the controller is {mode:?}{}; {next}",
        faults_text(state)
    ))
}

fn require_enabled(
    link: &Link,
    states: &sono_ipc::Subscriber<RobotState>,
    what: &str,
) -> Result<(), Exit> {
    let state = link.latest_state(states, STATE_TIMEOUT)?;
    match mode(&state) {
        ControlMode::Enabled => Ok(()),
        _ => Err(not_enabled(what, &state)),
    }
}

/// Sends a command without arguments; returns its sequence number.
pub fn send(link: &Link, kind: CommandKind) -> Result<u64, Exit> {
    publish(link, |header| ControlCommand::new(header, kind))
}

/// Sends an EStop on the controller's EStop topic, where no other client holds a publisher;
/// should even that be full, on the command topic as well. Returns its sequence number.
pub fn send_estop(link: &Link) -> Result<u64, Exit> {
    let seq = now_ns();
    let command = ControlCommand::new(Header::new(seq, now_ns()), CommandKind::EStop);
    let on_estop_topic = link
        .estops()
        .and_then(|p| p.publish(&command).map_err(|e| Exit::Failed(e.to_string())));
    match on_estop_topic {
        Ok(()) => Ok(seq),
        Err(first) => {
            eprintln!(
                "sonoctl: the EStop topic did not take it ({}); sending it as a command",
                first.message().unwrap_or("no reason given")
            );
            publish(link, |header| {
                ControlCommand::new(header, CommandKind::EStop)
            })
        }
    }
}

/// Sends the command `build` makes from a fresh header; returns its sequence number.
fn publish(link: &Link, build: impl FnOnce(Header) -> ControlCommand) -> Result<u64, Exit> {
    // Unique enough across clients: the controller echoes it in RobotState::target_seq.
    let seq = now_ns();
    let command = build(Header::new(seq, now_ns()));
    link.commands()?.publish(&command).map_err(|e| {
        let kind = command
            .kind()
            .map_or("a command".to_owned(), |k| format!("{k:?}"));
        Exit::Failed(format!("sending {kind}: {e}"))
    })?;
    Ok(seq)
}

/// Waits until a state satisfies `done`; returns that state.
pub fn wait_for(
    link: &Link,
    states: &sono_ipc::Subscriber<RobotState>,
    timeout: Duration,
    what: &str,
    done: impl Fn(&RobotState) -> bool,
) -> Result<RobotState, Exit> {
    let start = Instant::now();
    let mut last = None;
    while start.elapsed() < timeout {
        if let Some(state) = states.receive_latest() {
            if done(&state) {
                return Ok(*state);
            }
            last = Some(*state);
        }
        if !link.ipc.sleep(Duration::from_millis(5)) {
            return Err(Exit::Failed("interrupted".into()));
        }
    }
    match last {
        // Nothing answered: whatever was sent may have reached no controller.
        None => Err(Exit::NoDaemon(format!(
            "no controller state on {} within {timeout:?} (waiting for {what}): is sono-control \
             running in this namespace?",
            link.ipc.namespace().service_name(topics::STATE.name)
        ))),
        Some(s) => Err(Exit::Timeout(format!(
            "timed out after {timeout:?} waiting for {what}: controller is {:?}{}",
            mode(&s),
            faults_text(&s)
        ))),
    }
}

fn status(
    link: &Link,
    states: &sono_ipc::Subscriber<RobotState>,
    json: bool,
    watch: bool,
) -> Result<(), Exit> {
    loop {
        let state = link.latest_state(states, STATE_TIMEOUT)?;
        if json {
            println!("{}", status_json(link, &state));
        } else {
            println!("{}", status_text(link, &state));
            if let Some(warning) = pressing_warning(link, &state) {
                println!("  warning: {warning}");
            }
        }
        if !watch || !link.ipc.sleep(Duration::from_millis(200)) {
            return Ok(());
        }
    }
}

/// What to say when the probe presses on the subject while the controller does not control the
/// force (after a fault whose drives do not follow the arm halts where it is, and disabled or
/// quick-stopped drives hold it there):
/// how to take it off. `None` while enabled or out of contact.
pub fn pressing_warning(link: &Link, state: &RobotState) -> Option<String> {
    let contact = link.config.control.phases.contact_force_n;
    let mode = mode(state);
    (mode != ControlMode::Enabled && state.contact_force_n > contact).then(|| {
        let first = match mode {
            ControlMode::EStopped | ControlMode::Faulted => "`sonoctl clear-fault`, ",
            _ => "",
        };
        format!(
            "the probe still presses with {:.1} N and the controller is {mode:?}: {first}\
             `sonoctl enable`, then `sonoctl retract` to lift it",
            state.contact_force_n
        )
    })
}

fn fault_names(bits: u32) -> Vec<&'static str> {
    FAULT_BITS
        .iter()
        .filter(|(bit, _)| bits & bit != 0)
        .map(|(_, name)| *name)
        .collect()
}

fn status_json(link: &Link, s: &RobotState) -> serde_json::Value {
    let suggested = (s.sensor_axes() == Ok(SensorAxes::Disagrees)).then(|| {
        sono_motion::sensor_axes::corrected_mounting(
            link.config.kinematics.ft_sensor_rpy_deg,
            s.sensor_axes_angle_deg.to_radians(),
        )
    });
    let l = &s.loop_stats;
    serde_json::json!({
        "seq": s.header.seq,
        "mode": format!("{:?}", mode(s)),
        "phase": s.phase().map_or("?".to_owned(), |p| format!("{p:?}")),
        "settled": s.settled == 1,
        "held": s.held == 1,
        "region_pos_m": s.region_pos_m,
        "contact_force_n": s.contact_force_n,
        "target": { "seq": s.target_seq, "x_m": s.target_x_m, "y_m": s.target_y_m, "force_n": s.target_force_n },
        "fault_bits": s.fault_bits,
        "faults": fault_names(s.fault_bits),
        "rejected": s.rejected,
        "sensor_axes": {
            "check": s.sensor_axes().map_or("?".to_owned(), |c| format!("{c:?}")),
            "angle_deg": s.sensor_axes_angle_deg,
            "suggested_rpy_deg": suggested,
        },
        "joint_pos_rad": &s.joint_pos_rad[..s.joint_count.min(8) as usize],
        "bus_load": link.config.arm.interfaces.iter().zip(s.bus_load_permille)
            .map(|(name, permille)| serde_json::json!({ "interface": name, "load": f64::from(permille) / 1000.0 }))
            .collect::<Vec<_>>(),
        "loop": {
            "ticks": l.ticks, "late_ticks": l.late_ticks, "longest_late_run": l.longest_late_run,
            "worst_period_us": l.worst_period_ns as f64 / 1e3,
            "wake_latency_us": { "p50": l.wake_latency.p50_ns as f64 / 1e3, "p99": l.wake_latency.p99_ns as f64 / 1e3, "max": l.wake_latency.max_ns as f64 / 1e3 },
            "compute_us": { "p50": l.compute.p50_ns as f64 / 1e3, "p99": l.compute.p99_ns as f64 / 1e3, "max": l.compute.max_ns as f64 / 1e3 },
        },
    })
}

fn status_text(link: &Link, s: &RobotState) -> String {
    let l = &s.loop_stats;
    let faults = fault_names(s.fault_bits);
    format!(
        "mode {:?}, phase {}, {}\n  probe  x {:.4} m  y {:.4} m  z {:+.4} m   force {:.2} N\n  target x {:.4} m  y {:.4} m  force {:.2} N (seq {}{})\n  faults {}\n  F/T    {}\n  loop   {} ticks, {} late (longest run {}), wake p50/p99/max {:.0}/{:.0}/{:.0} us, compute p50/p99/max {:.0}/{:.0}/{:.0} us",
        mode(s),
        s.phase().map_or("?".to_owned(), |p| format!("{p:?}")),
        match (s.settled == 1, s.held == 1) {
            (true, false) => "settled",
            (false, false) => "not settled",
            (true, true) => "settled, held (a new target resumes)",
            (false, true) => "held (a new target resumes)",
        },
        s.region_pos_m[0],
        s.region_pos_m[1],
        s.region_pos_m[2],
        s.contact_force_n,
        s.target_x_m,
        s.target_y_m,
        s.target_force_n,
        s.target_seq,
        // Out of contact the last target is kept but nothing moves toward it: the next target
        // starts an approach.
        match s.phase() {
            Ok(ContactPhase::Idle | ContactPhase::Retract) if s.target_seq != 0 => {
                "; not followed out of contact"
            }
            _ => "",
        },
        if faults.is_empty() {
            "none".to_owned()
        } else {
            faults.join(", ")
        },
        sensor_axes_text(link, s),
        l.ticks,
        l.late_ticks,
        l.longest_late_run,
        l.wake_latency.p50_ns as f64 / 1e3,
        l.wake_latency.p99_ns as f64 / 1e3,
        l.wake_latency.max_ns as f64 / 1e3,
        l.compute.p50_ns as f64 / 1e3,
        l.compute.p99_ns as f64 / 1e3,
        l.compute.max_ns as f64 / 1e3,
    ) + &format!("\n  buses  {}", bus_loads_text(link, s))
}

/// Each bus of the plan with its measured load, e.g. `can0 55.3 %, can1 55.3 %`.
fn bus_loads_text(link: &Link, s: &RobotState) -> String {
    link.config
        .arm
        .interfaces
        .iter()
        .zip(s.bus_load_permille)
        .map(|(name, permille)| format!("{name} {:.1} %", f64::from(permille) / 10.0))
        .collect::<Vec<_>>()
        .join(", ")
}
