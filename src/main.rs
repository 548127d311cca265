//! `toparm`: the command line. With no arguments it runs the built-in paper suite.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use toparm::model::ArmSpec;
use toparm::plan::structure::{parse_angle, Goal, Structure};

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
    Replay(toparm::app::ReplayArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> toparm::Result<()> {
    let spec = match &cli.model {
        Some(p) => ArmSpec::from_file(p)?,
        None => ArmSpec::geering(),
    };
    match cli.cmd {
        None => toparm::app::paper_suite(&spec, &PathBuf::from("out")),
        Some(Cmd::Solve {
            phi_b,
            psi_b,
            structure,
            all,
            json,
            schedule_out,
        }) => {
            let goal = Goal::new(phi_b, psi_b)?;
            let structure = structure.as_deref().map(Structure::parse).transpose()?;
            toparm::app::solve(&spec, &goal, structure, all, json, schedule_out.as_deref())
        }
        Some(Cmd::Map { json, out }) => toparm::app::map(&spec, json, &out),
        Some(Cmd::Replay(args)) => toparm::app::replay(&spec, &args),
    }
}
