//! `sonoctl`: the thin operator client. It talks to the daemons only over IPC (and reads config
//! files); it never drives the arm itself, so it cannot bypass the controller's limits, and it
//! refuses moving commands, with a reason, when the controller is faulted or not enabled.

mod control;
mod demo_run;
mod exit;
mod frames;
mod link;
mod map;
mod scan;

use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use sono_rt_config::Config;

use crate::exit::Exit;

#[derive(Parser)]
#[command(
    name = "sonoctl",
    version,
    about = "Operate the sono autonomous robotic ultrasound system"
)]
struct Cli {
    /// Deployment file (default: $SONO_CONFIG, else config/sono.toml).
    #[arg(long, global = true)]
    config: Option<std::path::PathBuf>,
    /// Override the config's ipc.namespace.
    #[arg(long, global = true)]
    namespace: Option<String>,
    /// Override the config's ipc.root_dir.
    #[arg(long, global = true)]
    ipc_root_dir: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The controller's state: mode, pose, force, settled, faults, loop statistics.
    Status {
        /// One JSON object (with --watch: one per line).
        #[arg(long)]
        json: bool,
        /// Keep printing, 5 times a second, until Ctrl-C.
        #[arg(long)]
        watch: bool,
    },
    /// Enable the drives (the controller must be Disabled and fault-free).
    Enable,
    /// Retract, then disable the drives.
    Disable,
    /// Emergency stop: quick stop now, latched until clear-fault.
    Estop,
    /// Clear latched faults and an EStop (the arm stays disabled until enable).
    ClearFault,
    /// Retract along the probe axis to the safe height.
    Retract,
    /// Hold the current position and force (also ends hand guiding: the probe stays and settles
    /// where the hand left it).
    Hold,
    /// Hand guiding, to show the robot a good view: from a held contact (after `goto`), the
    /// probe follows a hand pushing it sideways, pressing on with the same force, until `hold`
    /// (then `demo capture`), a `goto`, a `retract` or loss of contact.
    HandGuide,
    /// Tare the F/T sensor (zero its reading), out of contact only: after mounting the probe,
    /// or when it reads a force with nothing touching it.
    Tare,
    /// Check the F/T sensor's mounting: from a held contact, slide the probe round a square
    /// (and back to where it was) at the same force, so that the controller compares the
    /// friction it reads with the motion; prints the verdict. Hand guiding needs it first
    /// (`control.hand_guide.require_sensor_check`).
    CheckSensor {
        /// Side of the square, m (kept inside the workspace).
        #[arg(long, default_value_t = 0.015, value_name = "M")]
        side_m: f64,
    },
    /// Move the probe to region x, y (m) and press with FORCE (N).
    // A negative coordinate is a value (refused as outside the workspace), not a flag.
    #[command(allow_negative_numbers = true)]
    Goto {
        /// Region x, m.
        x_m: f64,
        /// Region y, m.
        y_m: f64,
        /// Contact force, N.
        force_n: f64,
        /// x, y speed limit for this move, m/s, from 0.0001 up to `safety.max_speed_m_s`. The
        /// probe moves at the lower of this and `control.xy.max_speed_m_s` (which alone applies
        /// without it).
        #[arg(long, value_name = "M_S")]
        max_speed_m_s: Option<f64>,
        /// Wait until the controller reports settled.
        #[arg(long)]
        wait: bool,
        /// Give up waiting after this many seconds.
        #[arg(long, default_value_t = 30.0)]
        timeout_s: f64,
    },
    /// Autonomous scans by the planner.
    #[command(subcommand)]
    Scan(ScanCommand),
    /// Without a subcommand: the one-command demo (HIL world, controller, scorer and planner in a
    /// private namespace, a full autonomous scan, a report). With one: expert demonstrations.
    #[command(args_conflicts_with_subcommands = true)]
    Demo {
        #[command(subcommand)]
        action: Option<DemoCommand>,
        #[command(flatten)]
        run: demo_run::Args,
    },
    /// Quality maps of finished scans.
    #[command(subcommand)]
    Map(MapCommand),
    /// Ultrasound frames from the frame source.
    #[command(subcommand)]
    Frames(FramesCommand),
    /// Record frames with their robot state for N seconds (all of them, in order), as a
    /// recording that sono-imaging replays (imaging.source = "replay", replay_path = DIR).
    Record {
        /// How long, s (Ctrl-C ends it early and keeps what was recorded).
        #[arg(long)]
        seconds: f64,
        /// New directory to write the recording into.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Score image files offline with the scorer's model (runs `sono-scorer score`).
    Score {
        /// PNG or JPEG files.
        #[arg(required = true)]
        files: Vec<String>,
        /// A JSON array of {"file", "q", "probs"}.
        #[arg(long)]
        json: bool,
    },
    /// Deployment files.
    #[command(subcommand)]
    Config(ConfigCommand),
}

#[derive(Subcommand)]
enum ScanCommand {
    /// Start a scan and follow it with a progress line until it ends.
    Start {
        /// Demonstrations file of the expert prior (default: the planner's configured one),
        /// read by sonoctl and sent with the request.
        #[arg(long, conflicts_with = "zero_prior")]
        demos: Option<String>,
        /// Use the zero prior instead of the expert prior.
        #[arg(long)]
        zero_prior: bool,
        /// Search space: xyf (x, y and force) or xy (at --force).
        #[arg(long, default_value = "xyf", value_parser = ["xyf", "xy"])]
        vars: String,
        /// Force of an xy scan, N (default: the middle of the planner's force range).
        #[arg(long)]
        force: Option<f64>,
        /// Evaluation budget (default: planner.max_evals).
        #[arg(long)]
        max_evals: Option<u32>,
        /// Return as soon as the planner took the scan.
        #[arg(long)]
        detach: bool,
        /// Print the final status as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The planner's scan status (--watch follows a running scan until it ends).
    Status {
        /// One JSON object.
        #[arg(long)]
        json: bool,
        /// Follow the running scan.
        #[arg(long)]
        watch: bool,
    },
    /// Stop the running scan; the controller holds where it is.
    Stop,
}

#[derive(Subcommand)]
enum DemoCommand {
    /// Record the current pose, force and quality as a demonstration (while settled).
    Capture {
        /// Subject label, e.g. "volunteer-3".
        #[arg(long)]
        subject: String,
        /// The file to append to, created if missing (default: planner.demos_path). The planner
        /// writes it, and only to a .csv file in the directory of planner.demos_path.
        #[arg(long)]
        demos: Option<String>,
    },
    /// List a demonstrations file.
    List {
        /// The file (default: planner.demos_path).
        #[arg(long)]
        demos: Option<String>,
        /// A JSON array.
        #[arg(long)]
        json: bool,
    },
    /// Fit the expert prior to a demonstrations file and summarise it (runs `sono-planner fit-prior`).
    Fit {
        /// The file (default: planner.demos_path).
        #[arg(long)]
        demos: Option<String>,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum MapCommand {
    /// The estimated quality map of a finished scan (a scan id or a scan log file) with the
    /// acquired points and the returned pose, as PNG and/or CSV.
    Export {
        /// Scan id (looked up in planner.scan_log_dir) or path of a scan log.
        scan: String,
        /// PNG file to write.
        #[arg(long)]
        png: Option<std::path::PathBuf>,
        /// CSV file to write (x_m,y_m,q_estimated).
        #[arg(long)]
        csv: Option<std::path::PathBuf>,
    },
}

#[derive(Subcommand)]
enum FramesCommand {
    /// Save the next N frames with their robot state, as a recording (PNGs + frames.jsonl)
    /// that sono-imaging replays.
    Save {
        /// How many frames.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        count: u64,
        /// Directory to write into.
        #[arg(long)]
        dir: std::path::PathBuf,
    },
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Check a deployment file: parse and validate it, printing every problem with its line.
    Check {
        /// The file, e.g. config/sono.toml.
        file: std::path::PathBuf,
        /// Print the result as JSON: {"file", "ok", "problems": [{"key", "value", "message", "line"}]}.
        #[arg(long)]
        json: bool,
    },
    /// Every key of a deployment file with its effective value and what it means.
    Explain {
        /// The file (default: --config, $SONO_CONFIG, else config/sono.toml).
        file: Option<std::path::PathBuf>,
        /// A JSON array of {"key", "value", "meaning"} (value null for an optional key left out).
        #[arg(long)]
        json: bool,
    },
}

fn config_path(cli: &Cli) -> std::path::PathBuf {
    cli.config
        .clone()
        .or_else(|| std::env::var_os("SONO_CONFIG").map(Into::into))
        .unwrap_or_else(|| "config/sono.toml".into())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Reports end quietly when their reader goes (`sonoctl status --watch | head`); the demo
    // supervises its processes and a recording finishes its files, so they see the EPIPE.
    if !matches!(
        cli.command,
        Command::Demo { action: None, .. } | Command::Record { .. }
    ) {
        sono_rt_config::rt::exit_quietly_on_closed_pipe();
    }
    let open = || {
        link::Link::open(
            &config_path(&cli),
            cli.namespace.as_deref(),
            cli.ipc_root_dir.as_deref(),
        )
    };
    let load = || Config::load(config_path(&cli)).map_err(|e| Exit::BadInput(e.to_string()));
    let result = match &cli.command {
        Command::Config(ConfigCommand::Check { file, json }) => config_check(file, *json),
        Command::Config(ConfigCommand::Explain { file, json }) => {
            config_explain(&file.clone().unwrap_or_else(|| config_path(&cli)), *json)
        }
        Command::Demo { action: None, run } => demo_run::run(&config_path(&cli), run),
        Command::Demo {
            action: Some(DemoCommand::Capture { subject, demos }),
            ..
        } => open().and_then(|l| scan::capture(&l, subject, demos.as_deref())),
        Command::Demo {
            action: Some(DemoCommand::List { demos, json }),
            ..
        } => load()
            .and_then(|c| scan::list(demos.as_deref().unwrap_or(&c.planner.demos_path), *json)),
        Command::Demo {
            action: Some(DemoCommand::Fit { demos, json }),
            ..
        } => load().and_then(|c| {
            let demos = demos.clone().unwrap_or(c.planner.demos_path.clone());
            let config = config_path(&cli).display().to_string();
            let mut args = vec!["fit-prior", "--demos", &demos, "--config", &config];
            if *json {
                args.push("--json");
            }
            demo_run::exec_sibling("sono-planner", &args)
        }),
        Command::Scan(ScanCommand::Start {
            demos,
            zero_prior,
            vars,
            force,
            max_evals,
            detach,
            json,
        }) => open().and_then(|l| {
            let request = scan::StartRequest {
                demos: demos.as_deref(),
                zero_prior: *zero_prior,
                xyf: vars == "xyf",
                force_n: *force,
                max_evals: *max_evals,
                detach: *detach,
                json: *json,
            };
            scan::start(&l, &request)
        }),
        Command::Scan(ScanCommand::Status { json, watch }) => {
            open().and_then(|l| scan::status(&l, *json, *watch))
        }
        Command::Scan(ScanCommand::Stop) => open().and_then(|l| scan::stop(&l)),
        Command::Map(MapCommand::Export { scan, png, csv }) => load().and_then(|c| {
            map::export(
                scan,
                &c.planner.scan_log_dir,
                png.as_deref(),
                csv.as_deref(),
            )
        }),
        Command::Frames(FramesCommand::Save { count, dir }) => open().and_then(|l| {
            let until = frames::Until::Frames(*count);
            let summary = frames::capture(&l, dir, until, Duration::from_secs(10))?;
            frames::report(&summary, dir);
            Ok(())
        }),
        Command::Record { seconds, out } => {
            if !(seconds.is_finite() && *seconds > 0.0 && *seconds <= 24.0 * 3600.0) {
                Err(Exit::BadInput(format!(
                    "--seconds {seconds}: must be more than 0 and at most a day"
                )))
            } else {
                open().and_then(|l| {
                    let until = frames::Until::Elapsed(Duration::from_secs_f64(*seconds));
                    let summary = frames::capture(&l, out, until, Duration::from_secs(10))?;
                    frames::report(&summary, out);
                    Ok(())
                })
            }
        }
        Command::Score { files, json } => {
            let config = config_path(&cli).display().to_string();
            let mut args = vec!["score", "--config", &config];
            if *json {
                args.push("--json");
            }
            args.extend(files.iter().map(String::as_str));
            demo_run::exec_sibling("sono-scorer", &args)
        }
        command => open().and_then(|link| control::run(&link, command)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(exit) => {
            // A script that asked for JSON gets JSON on stdout for a failure too.
            if json_output(&cli.command)
                && let Some(message) = exit.message()
            {
                println!(
                    "{}",
                    serde_json::json!({ "ok": false, "exit": exit.code(), "error": message })
                );
            }
            exit.report()
        }
    }
}

/// Whether the command prints JSON on stdout (`--json`) and reports failures there itself
/// through `main` (`config check` and the commands run by sibling processes say their own).
fn json_output(command: &Command) -> bool {
    match command {
        Command::Status { json, .. }
        | Command::Scan(ScanCommand::Status { json, .. } | ScanCommand::Start { json, .. })
        | Command::Config(ConfigCommand::Explain { json, .. })
        | Command::Demo {
            action: Some(DemoCommand::List { json, .. }),
            ..
        } => *json,
        _ => false,
    }
}

fn config_check(file: &std::path::Path, json: bool) -> Result<(), Exit> {
    let result = Config::load(file);
    if json {
        let problems: Vec<_> = match &result {
            Ok(_) => Vec::new(),
            Err(e) => e
                .problems
                .iter()
                .map(|p| serde_json::json!({ "key": p.key, "value": p.value, "message": p.message, "line": p.line }))
                .collect(),
        };
        println!(
            "{}",
            serde_json::json!({ "file": file.display().to_string(), "ok": result.is_ok(), "problems": problems })
        );
    }
    match result {
        Ok(_) if !json => {
            println!("{}: ok", file.display());
            Ok(())
        }
        Ok(_) => Ok(()),
        Err(_) if json => Err(Exit::Quiet(2)),
        Err(e) => Err(Exit::BadInput(e.to_string())),
    }
}

fn config_explain(file: &std::path::Path, json: bool) -> Result<(), Exit> {
    let config = Config::load(file).map_err(|e| {
        Exit::BadInput(format!(
            "{e}\n(fix these first: `sonoctl config check {}` lists them)",
            file.display()
        ))
    })?;
    let keys = sono_rt_config::explain(&config);
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&keys).expect("explanations serialize")
        );
        return Ok(());
    }
    println!(
        "# {}: valid; every key with its effective value",
        file.display()
    );
    let mut section = None;
    for k in &keys {
        let (this, name) = k.key.rsplit_once('.').unwrap_or(("", &k.key));
        if section != Some(this) {
            section = Some(this);
            let docs = sono_rt_config::section_docs(this).unwrap_or_default();
            println!("\n[{this}]  # {docs}");
        }
        match k.toml_value() {
            Some(v) => println!("{name} = {v}"),
            None => println!("# {name} (optional, not set)"),
        }
        println!("    # {}", k.meaning);
    }
    Ok(())
}
