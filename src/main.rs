//! `toparm`: the command line. With no arguments it runs the built-in paper suite.

#![forbid(unsafe_code)]

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use toparm::base::model::ArmSpec;
use toparm::plan::common::structure::{parse_angle, Goal, Structure};

#[derive(Parser)]
#[command(
    name = "toparm",
    version,
    about = "Time-optimal motion planning for robot manipulators, validated in MuJoCo and Rapier"
)]
struct Cli {
    /// Arm model file (TOML); default: the paper's arm, models/geering_arm.toml.
    #[arg(long, global = true)]
    model: Option<PathBuf>,
    /// Do not warn (on stderr) of model parameters outside physical plausibility, such as
    /// a link of 400 m or position limits in degrees (docs/arms.md).
    #[arg(long, global = true)]
    no_plausibility_warnings: bool,
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Best certified time-optimal rest-to-rest motion from (0, 0) to (phi_b, psi_b).
    Solve {
        /// Target of joint 1 (rad; multiples of pi such as `pi/2` are accepted).
        #[arg(long, value_parser = parse_angle, allow_hyphen_values = true)]
        phi_b: f64,
        /// Target of joint 2 (rad), e.g. 0, -2pi, 2pi.
        #[arg(long, value_parser = parse_angle, allow_hyphen_values = true, default_value = "0")]
        psi_b: f64,
        /// One arc structure, e.g. `u1=+-+-,u2=-+` (+ = max torque).
        #[arg(long)]
        structure: Option<String>,
        /// List every certified extremal found, best first.
        #[arg(long)]
        all: bool,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// Write the torque schedule of the best solution (CSV).
        #[arg(long)]
        schedule_out: Option<PathBuf>,
    },
    /// The global optimum map over phi_b in [0, pi] for psi_b in {0, -2pi, 2pi}.
    Map {
        #[arg(long)]
        json: bool,
        /// Output folder for optimal_map.csv / .json / .png.
        #[arg(long, default_value = "out")]
        out: PathBuf,
    },
    /// Replay a torque schedule open loop in an engine.
    Replay(toparm::cli::ReplayArgs),
    /// Plan every scenario, replay it in every engine, check it, record it (the default job).
    Suite(toparm::cli::SuiteArgs),
    /// Time-optimal motion along a given path (phase-plane method), rest to rest.
    Path(toparm::cli::PathArgs),
    /// Global search among obstacles (grid branch and bound, B-spline local optimisation),
    /// replayed and checked in every engine.
    Global(toparm::cli::GlobalArgs),
    /// MuJoCo's model (MJCF) of an arm, generated from its parameter file: on stdout, or
    /// written atomically with -o.
    Mjcf {
        /// The arm model (TOML), 1 to 6 links.
        #[arg(value_name = "MODEL.toml")]
        arm: PathBuf,
        /// Write the MJCF to this file instead of stdout.
        #[arg(short = 'o', long = "out")]
        out: Option<PathBuf>,
    },
}

/// Exit codes: 0 success; 1 the command ran but a check failed or the result did not
/// converge; 2 a usage error (clap); 3 and up the error's kind
/// ([`toparm::Error::exit_code`], listed in the README).
fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(toparm::error::exit::FAILED),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Ok(false): the command ran and a check failed.
fn run(cli: Cli) -> toparm::Result<bool> {
    // The scenario commands take their model from each scenario file.
    let scenario_cmd = match &cli.cmd {
        Some(Cmd::Suite(_)) => Some("suite"),
        Some(Cmd::Global(_)) => Some("global"),
        Some(Cmd::Mjcf { .. }) => Some("mjcf"),
        _ => None,
    };
    if let (Some(cmd), Some(m)) = (scenario_cmd, &cli.model) {
        return Err(toparm::Error::invalid(
            cmd,
            "--model",
            m.display(),
            "the command names its model file itself",
        ));
    }
    let warn = !cli.no_plausibility_warnings;
    match &cli.cmd {
        Some(Cmd::Suite(args)) => return toparm::cli::suite(args, warn),
        Some(Cmd::Global(args)) => return toparm::cli::global(args, warn),
        Some(Cmd::Mjcf { arm, out }) => {
            return toparm::cli::mjcf(arm, out.as_deref(), warn).map(|()| true)
        }
        _ => {}
    }
    let spec = match &cli.model {
        Some(p) => {
            let spec = ArmSpec::from_file(p)?;
            if warn {
                toparm::cli::warn_implausible(&spec, p);
            }
            spec
        }
        None => ArmSpec::geering(),
    };
    match cli.cmd {
        None => {
            // The main job: the scenario suite in the crate's scenarios/ folder.
            let args = toparm::cli::SuiteArgs {
                inputs: vec![PathBuf::from(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/scenarios"
                ))],
                run: toparm::cli::RunArgs {
                    engines: None,
                    out: PathBuf::from("out"),
                },
                json: false,
            };
            toparm::cli::suite(&args, warn)
        }
        Some(Cmd::Solve {
            phi_b,
            psi_b,
            structure,
            all,
            json,
            schedule_out,
        }) => {
            let goal = Goal::new(phi_b, psi_b)?;
            let structure = structure
                .as_deref()
                .map(|s| Structure::parse_bang_bang(s, 2))
                .transpose()?;
            toparm::cli::solve(&spec, &goal, structure, all, json, schedule_out.as_deref())
                .map(|()| true)
        }
        Some(Cmd::Map { json, out }) => toparm::cli::map(&spec, json, &out).map(|()| true),
        Some(Cmd::Replay(args)) => toparm::cli::replay(&spec, &args).map(|()| true),
        Some(Cmd::Path(args)) => toparm::cli::path(&spec, &args).map(|()| true),
        Some(Cmd::Suite(_)) | Some(Cmd::Global(_)) | Some(Cmd::Mjcf { .. }) => {
            unreachable!("handled above")
        }
    }
}
