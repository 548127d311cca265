//! What the commands do, behind the thin CLI in `main.rs`.

use crate::base::model::{ArmSpec, Chain};
use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use crate::output::report::{extremal_json, map_csv, map_json, map_png, write_atomic};
use crate::plan::common::structure::{candidates, fmt_angle, paper_type, Goal, Structure};
use crate::plan::indirect::map;
use crate::plan::indirect::pmp::{self, Extremal, Options};
use crate::sim::{self, reference::Reference, Engine, EngineConfig, EngineKind, Integrator, State};
use serde_json::json;
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

fn describe(e: &Extremal) -> String {
    let c = &e.certificate;
    let ty = paper_type(&e.structure)
        .map(|t| format!("type {t}, "))
        .unwrap_or_default();
    format!(
        "{ty}{}  T = {:.10} s\n  switches u1: {:?}\n  switches u2: {:?}\n  terminal error {:.2e}, max |H| {:.2e}, switch residual {:.2e}, sign violations {}, joint-limit violations {}, {}",
        e.structure,
        e.t_final,
        e.switches[0],
        e.switches[1],
        c.terminal_error,
        c.hamiltonian_max_abs,
        c.switch_residual_max,
        c.sign_violations,
        c.joint_limit_violations,
        if c.optimal { "certified extremal" } else { "NOT certified" }
    )
}

/// Prints on stderr `warning: <file>: field `F` = V: why` for each implausible parameter
/// of the model `spec` read from `file` ([`ArmSpec::implausible`]); the exit code is not
/// changed. `--no-plausibility-warnings` silences them.
pub fn warn_implausible(spec: &ArmSpec, file: &Path) {
    for w in spec.implausible() {
        eprintln!("warning: {}: {w}", file.display());
    }
}

/// [`warn_implausible`] for the models of `scenarios`, each model file once.
fn warn_scenario_models(scenarios: &[crate::scenario::Scenario]) {
    let mut seen = std::collections::BTreeSet::new();
    for s in scenarios {
        if seen.insert(s.model_path().to_path_buf()) {
            warn_implausible(s.spec(), s.model_path());
        }
    }
}

/// `toparm solve`.
pub fn solve(
    spec: &ArmSpec,
    goal: &Goal,
    structure: Option<Structure>,
    all: bool,
    json_out: bool,
    schedule_out: Option<&Path>,
) -> Result<()> {
    let chain = paper_arm(spec)?;
    for (i, (name, v)) in [("phi_b", goal.phi_b), ("psi_b", goal.psi_b)]
        .into_iter()
        .enumerate()
    {
        let [lo, hi] = chain.position_limits[i];
        if !(lo..=hi).contains(&v) {
            return Err(Error::invalid(
                "goal",
                name,
                v,
                format!("outside the joint limits [{lo}, {hi}] rad of {} (links[{i}].position_limits_rad)", spec.name),
            ));
        }
    }
    let opts = Options::default();
    let list = match &structure {
        Some(s) => vec![s.clone()],
        None => candidates(goal.psi_b),
    };
    let (mut ok, failed) = pmp::solve_these(&chain, goal, &list, &opts);
    let mut failures: Vec<String> = failed.iter().map(|(s, e)| format!("{s}: {e}")).collect();
    // Shooting continues from the paper's frictionless anchors; on another arm (friction,
    // gravity) it may find nothing, and the direct transcription then finds the structure.
    if ok.is_empty() && structure.is_none() {
        match crate::plan::direct::optimal::free_extremal(&chain, &spec.radii(), goal) {
            Ok(e) => ok.push(e),
            Err(e) => failures.push(format!("direct transcription + exact structure: {e}")),
        }
    }
    let Some(best) = ok.first() else {
        return Err(Error::NotCertified(format!(
            "no certified extremal to phi_b = {}, psi_b = {}:\n  {}",
            goal.phi_b,
            fmt_angle(goal.psi_b),
            failures.join("\n  ")
        )));
    };
    // The same arm pose is reached with psi_b + 2 k pi: say when another is faster.
    let mut faster = None;
    if structure.is_none() {
        for psi in [0.0, -TAU, TAU] {
            if (psi - goal.psi_b).abs() < 1e-9
                || (goal.psi_b - psi)
                    .rem_euclid(TAU)
                    .min((psi - goal.psi_b).rem_euclid(TAU))
                    > 1e-9
            {
                continue;
            }
            let Ok(g) = Goal::new(goal.phi_b, psi) else {
                continue;
            };
            let (o, _) = pmp::solve_all(&chain, &g, &opts);
            if let Some(e) = o.into_iter().next() {
                if e.t_final < best.t_final
                    && faster
                        .as_ref()
                        .is_none_or(|f: &Extremal| e.t_final < f.t_final)
                {
                    faster = Some(e);
                }
            }
        }
    }
    if let Some(p) = schedule_out {
        best.schedule(&chain)?.write_csv(p)?;
    }
    if json_out {
        let mut b = extremal_json(best);
        b["same_pose_faster"] = faster
            .as_ref()
            .map_or(serde_json::Value::Null, extremal_json);
        let v = if all {
            json!({"best": b, "candidates": ok.iter().map(extremal_json).collect::<Vec<_>>(), "failed": failures})
        } else {
            b
        };
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else {
        println!(
            "goal phi_b = {}, psi_b = {}",
            goal.phi_b,
            fmt_angle(goal.psi_b)
        );
        println!("best: {}", describe(best));
        if all {
            for (k, e) in ok.iter().enumerate().skip(1) {
                println!("candidate {}: {}", k + 1, describe(e));
            }
            for f in &failures {
                println!("no certified extremal: {f}");
            }
        }
        if let Some(f) = &faster {
            println!(
                "note: this is an extremal for psi_b = {}, but the same arm pose is reached faster with psi_b = {}: {} T = {:.10} s",
                fmt_angle(goal.psi_b),
                fmt_angle(f.rest_goal().psi_b),
                f.structure,
                f.t_final
            );
        }
    }
    Ok(())
}

/// Runs the map with a progress bar.
pub fn run_map(chain: &Chain<2>) -> Result<map::OptimumMap> {
    let total = (map::families().len() * map::grid().len()) as u64;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "map {bar:40} {pos}/{len} family-points  {elapsed_precise}",
        )
        .expect("template"),
    );
    let m = map::run(chain, &Options::default(), &|| bar.inc(1));
    bar.finish_and_clear();
    m
}

/// `toparm map`.
pub fn map(spec: &ArmSpec, json_out: bool, out: &Path) -> Result<()> {
    let chain = paper_arm(spec)?;
    crate::output::report::load_font()?;
    let t0 = std::time::Instant::now();
    let m = run_map(&chain)?;
    let wall = t0.elapsed().as_secs_f64();
    write_map(&m, &chain, out)?;
    if json_out {
        println!(
            "{}",
            serde_json::to_string_pretty(&map_json(&m)).expect("json")
        );
    } else {
        print_map_summary(&m, wall, out);
    }
    Ok(())
}

fn write_map(m: &map::OptimumMap, chain: &Chain<2>, out: &Path) -> Result<()> {
    write_atomic(&out.join("optimal_map.csv"), map_csv(m).as_bytes())?;
    write_atomic(
        &out.join("optimal_map.json"),
        serde_json::to_string_pretty(&map_json(m))
            .expect("json")
            .as_bytes(),
    )?;
    map_png(m, chain, &out.join("optimal_map.png"))
}

fn print_map_summary(m: &map::OptimumMap, wall: f64, out: &Path) {
    println!(
        "optimum map: {} phi_b points x {} families in {wall:.2} s",
        m.grid.len(),
        m.families.len()
    );
    for (f, fam) in m.families.iter().enumerate() {
        let idx: Vec<usize> = (0..m.grid.len())
            .filter(|&i| m.solutions[f][i].is_some())
            .collect();
        match (idx.first(), idx.last()) {
            (Some(&a), Some(&b)) => println!(
                "  {:<48} certified on phi_b {:.2} .. {:.4} ({} points)",
                fam.label(),
                m.grid[a],
                m.grid[b],
                idx.len()
            ),
            _ => println!("  {:<48} no certified extremal on the grid", fam.label()),
        }
    }
    println!("boundaries (bisection to 1e-4 rad):");
    for b in &m.boundaries {
        println!(
            "  [{:<8}] phi_b = {:.5}  T = {:.6} s  type {} (psi_b {}) -> type {} (psi_b {})  [{}]",
            b.scope,
            b.phi_b,
            b.t_final,
            b.below_type,
            fmt_angle(b.below_psi_b),
            b.above_type,
            fmt_angle(b.above_psi_b),
            b.kind
        );
    }
    println!("wrote {}/optimal_map.{{csv,json,png}}", out.display());
}

/// `toparm replay` arguments.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// Schedule CSV (`start_s,end_s,u1_Nm,u2_Nm`).
    pub schedule: PathBuf,
    /// reference | mujoco | rapier
    #[arg(long, default_value = "reference")]
    pub engine: String,
    /// Largest step (s), > 0 and <= 0.1 as in scenario files; steps are cut at every
    /// switch.
    #[arg(long)]
    pub dt: Option<f64>,
    /// MuJoCo only: its integrator, rk4 (default) | euler | implicit.
    #[arg(long)]
    pub integrator: Option<String>,
    /// Rapier only: solver substeps, 1 ..= 1000.
    #[arg(long)]
    pub substeps: Option<usize>,
    /// Scenario file with obstacles (TOML); its start is the replay's unless `--start`.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// MuJoCo only: MJCF of the arm; default: generated from the arm model (`toparm mjcf`).
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    /// Start joint angles `PHI,PSI` (rad, at rest; one per joint for other arms), the
    /// syntax of `--goal`; default: the `--scenario`'s start, else all 0.
    #[arg(long, allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Goal joint angles `PHI,PSI` (rad, multiples of pi accepted; one per joint for
    /// other arms): the final state must come to rest there within `--goal-tol`.
    #[arg(long, allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Largest max |x(T) - goal| over angles (rad) and rates (rad/s) that counts as
    /// reaching `--goal`.
    #[arg(long, default_value_t = GOAL_TOL)]
    pub goal_tol: f64,
    #[arg(long)]
    pub json: bool,
}

/// `--goal-tol`'s default: max |x(T) - goal| (rad, rad/s). Measured at each engine's
/// default step (docs/testing.md, "Silent successes"): `solve` schedules of types 1, 3, 4
/// land within 2e-11 (reference), 1.1e-9 (MuJoCo), 3.2e-4 (Rapier); `path` schedules (arcs
/// of 1e-3 s) of the shipped 2-, 3- and 6-link paths within 3.4e-4, 5.0e-3 and 1.5e-3, the
/// largest the 3-link one in Rapier at 6.6e-3 (a joint rate: the sampled torques, 1.3e-4
/// in the reference at arcs of 1e-4 s). 2e-2 leaves a margin of 3 over that.
pub const GOAL_TOL: f64 = 2e-2;

/// `--start` or `--goal` (`flag`): one angle per joint of an `n`-joint arm, comma
/// separated (rad; multiples of pi accepted).
fn parse_angles(flag: &str, s: &str, n: usize) -> Result<Vec<f64>> {
    let bad = |why: String| Error::invalid("replay", flag, s, why);
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != n {
        return Err(bad(if n == 2 {
            "expected PHI,PSI, e.g. 0.76,-2pi".into()
        } else {
            format!("expected {n} joint angles, one per joint, comma separated")
        }));
    }
    (parts.iter())
        .map(|p| crate::plan::common::structure::parse_angle(p).map_err(bad))
        .collect()
}

/// The 2-link chain of `spec` for the paper's commands (`solve`, `map`); for another arm,
/// the error names what serves it.
fn paper_arm(spec: &ArmSpec) -> Result<Chain<2>> {
    if spec.dof() != 2 {
        return Err(Error::invalid(
            &spec.name,
            "links",
            spec.dof(),
            "the paper's 2-link planners (solve, map, bang_bang, global) need exactly 2 \
             links: for this arm use `toparm path`, or a scenario with planner.kind = \
             \"optimal\", \"path\" or \"schedule\"",
        ));
    }
    spec.chain::<2>()
}

/// `toparm replay`: fails where a torque exceeds its limit, an obstacle is penetrated, or
/// the final state misses `--goal` by more than `--goal-tol`.
pub fn replay(spec: &ArmSpec, a: &ReplayArgs) -> Result<()> {
    let sched = Schedule::read_csv(&a.schedule, &spec.torque_limits())?;
    let goal = (a.goal.as_deref())
        .map(|g| parse_angles("--goal", g, spec.dof()))
        .transpose()?;
    if !(a.goal_tol.is_finite() && a.goal_tol > 0.0) {
        return Err(Error::invalid(
            "replay",
            "--goal-tol",
            a.goal_tol,
            "must be finite and > 0",
        ));
    }
    let scenario = a
        .scenario
        .as_deref()
        .map(crate::scenario::Scenario::from_file)
        .transpose()?;
    let x0 = replay_start(spec, a, scenario.as_ref())?;
    let obstacles = scenario.as_ref().map_or(&[][..], |s| s.obstacles());
    let (mut engine, dt) = make_engine(spec, a, obstacles)?;
    let r = sim::replay(engine.as_mut(), &sched, &x0, dt)?;
    let fs = r.final_state.interleaved();
    // What the plan predicts: the reference RK4 of the model at dt = 1e-4, steps cut at
    // every switch (exact to ~1e-13 for these schedules).
    let predicted =
        sim::replay(&mut Reference::new(spec.any_chain()?), &sched, &x0, 1e-4)?.final_state;
    let err_ref = r.final_state.max_abs_diff(&predicted);
    let err_goal = (goal.as_ref()).map(|g| r.final_state.max_abs_diff(&State::at_rest(g)));
    if a.json {
        let v = json!({
            "start_state": x0.interleaved(),
            "predicted_final_state": predicted.interleaved(),
            "error_vs_predicted": err_ref,
            "goal": goal,
            "error_vs_goal": err_goal,
            "goal_tol": goal.as_ref().map(|_| a.goal_tol),
            "goal_reached": err_goal.map(|e| e <= a.goal_tol),
            "engine": r.engine,
            "dt": dt,
            "final_state": fs,
            "max_abs_torque": r.max_abs_torque,
            "torque_violations": r.torque_violations,
            "min_clearance": r.min_clearance,
            "steps": r.steps,
            "wall_s": r.wall_s,
            "T": sched.duration(),
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else {
        println!(
            "engine {} dt {dt} s: {} steps in {:.4} s",
            r.engine, r.steps, r.wall_s
        );
        println!(
            "start state [phi, phi', psi, psi'] = {:?}",
            x0.interleaved()
        );
        println!("final state [phi, phi', psi, psi'] = {fs:?}");
        println!("max |x(T) - predicted (reference RK4, dt 1e-4)| = {err_ref:.3e}");
        if let Some(e) = err_goal {
            println!("max |x(T) - goal| = {e:.3e} (--goal-tol {:e})", a.goal_tol);
        }
        println!(
            "max |u| applied = {:?} N m, torque violations: {}",
            r.max_abs_torque, r.torque_violations
        );
        match r.min_clearance {
            Some(c) => println!("min clearance {c:.6} m"),
            None => println!("no obstacles"),
        }
    }
    if let Some(c) = r.min_clearance.filter(|&c| c < 0.0) {
        return Err(Error::Engine {
            engine: r.engine,
            message: format!("an obstacle is penetrated: min clearance {c:.6} m"),
        });
    }
    if r.torque_violations > 0 {
        return Err(Error::Engine {
            engine: r.engine,
            message: format!(
                "{} steps applied torque beyond the limits",
                r.torque_violations
            ),
        });
    }
    if let (Some(g), Some(e)) = (&goal, err_goal.filter(|&e| e > a.goal_tol)) {
        return Err(Error::Engine {
            engine: r.engine,
            message: format!(
                "the replay misses --goal {g:?} (at rest): max |x(T) - goal| = {e:.3e} > \
                 --goal-tol {:e}; final state {fs:?} from the start {:?} (--start to \
                 change it) in {} steps of dt {dt} s",
                a.goal_tol,
                x0.interleaved(),
                r.steps
            ),
        });
    }
    Ok(())
}

/// The replay's start: `--start` at rest, else the scenario's start, else rest at 0.
fn replay_start(
    spec: &ArmSpec,
    a: &ReplayArgs,
    scenario: Option<&crate::scenario::Scenario>,
) -> Result<State> {
    if let Some(s) = &a.start {
        return Ok(State::at_rest(&parse_angles("--start", s, spec.dof())?));
    }
    match scenario {
        Some(sc) if sc.start().q.len() != spec.dof() => Err(Error::invalid(
            sc.path().display().to_string(),
            "start",
            format!("{:?}", sc.start().q),
            format!(
                "has {} joints, the replayed arm {} (--model) has {}",
                sc.start().q.len(),
                spec.name,
                spec.dof()
            ),
        )),
        Some(sc) => Ok(sc.start().clone()),
        None => Ok(State::at_rest(&vec![0.0; spec.dof()])),
    }
}

/// The engine `--engine` names with its options; an option the engine does not have is
/// refused, with the rule that scenario files follow
/// ([`crate::scenario::engine_option_refused`]).
fn make_engine(
    spec: &ArmSpec,
    a: &ReplayArgs,
    obstacles: &[crate::base::geometry::Obstacle],
) -> Result<(Box<dyn Engine>, f64)> {
    let kind = EngineKind::parse(&a.engine).ok_or_else(|| {
        Error::invalid(
            "replay",
            "--engine",
            &a.engine,
            "must be reference, mujoco or rapier",
        )
    })?;
    use crate::scenario::EngineOption;
    let given = [
        (EngineOption::Integrator, a.integrator.clone()),
        (EngineOption::Substeps, a.substeps.map(|n| n.to_string())),
        (
            EngineOption::Mjcf,
            a.mjcf.as_ref().map(|p| p.display().to_string()),
        ),
    ];
    for (option, value) in given {
        if let (Some(v), Some(why)) = (value, crate::scenario::engine_option_refused(kind, option))
        {
            return Err(Error::invalid(
                "replay",
                format!("--{}", option.name()),
                v,
                format!("{why} (--engine {kind})"),
            ));
        }
    }
    let mut cfg = EngineConfig::defaults(kind);
    if let Some(dt) = a.dt {
        if let Some(why) = crate::scenario::dt_refused(dt) {
            return Err(Error::invalid("replay", "--dt", dt, why));
        }
        cfg.dt = dt;
    }
    if let (Some(i), Some(m)) = (&a.integrator, cfg.mujoco_mut()) {
        m.integrator = i.parse::<Integrator>().map_err(|_| {
            Error::invalid(
                "replay",
                "--integrator",
                i,
                "must be rk4, euler or implicit",
            )
        })?;
    }
    if let Some(n) = a.substeps {
        if !(1..=1000).contains(&n) {
            return Err(Error::invalid(
                "replay",
                "--substeps",
                n,
                "must be 1 ..= 1000",
            ));
        }
        if let Some(r) = cfg.rapier_mut() {
            r.substeps = n;
        }
    }
    // Without --mjcf, MuJoCo gets the model generated from --model's file.
    Ok((cfg.build(spec, a.mjcf.as_deref(), obstacles)?, cfg.dt))
}

/// The options `suite` and `global` share: which engines replay, and where the files go.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Only these engines, comma separated: reference,mujoco,rapier.
    #[arg(long, value_delimiter = ',')]
    pub engines: Option<Vec<String>>,
    /// Output folder: one .rrd recording and CSV files per scenario (and for `suite`,
    /// suite.csv and suite.json).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

impl RunArgs {
    /// `scenario` with only the engines `--engines` names, if it names any (an unknown
    /// name is an error of command `cmd`).
    fn select(
        &self,
        scenario: &crate::scenario::Scenario,
        cmd: &str,
    ) -> Result<crate::scenario::Scenario> {
        Ok(match &self.engines {
            Some(list) => scenario.with_engines(&engine_list(list, cmd)?),
            None => scenario.clone(),
        })
    }
}

/// `toparm suite` arguments.
#[derive(clap::Args, Debug)]
pub struct SuiteArgs {
    /// Scenario files or folders of them (`*.toml`, not recursive).
    #[arg(default_value = "scenarios")]
    pub inputs: Vec<PathBuf>,
    #[command(flatten)]
    pub run: RunArgs,
    /// The whole result as one JSON object on stdout (instead of the table).
    #[arg(long)]
    pub json: bool,
}

/// The engines `--engines` names; an unknown name is an error of command `cmd`.
fn engine_list(list: &[String], cmd: &str) -> Result<Vec<EngineKind>> {
    list.iter()
        .map(|e| {
            EngineKind::parse(e).ok_or_else(|| {
                Error::invalid(cmd, "--engines", e, "must be reference, mujoco or rapier")
            })
        })
        .collect()
}

/// One scenario's outcome in the suite.
#[derive(serde::Serialize)]
pub struct SuiteRow {
    pub scenario: String,
    pub plan: Option<String>,
    #[serde(rename = "T")]
    pub t_final: Option<f64>,
    #[serde(rename = "paper_T")]
    pub paper_t: Option<f64>,
    pub solve_s: Option<f64>,
    /// Global plans: T of the search's B-spline motion (s).
    #[serde(rename = "T_search", skip_serializing_if = "Option::is_none")]
    pub t_search: Option<f64>,
    /// Global and optimal plans: the direct transcription's report.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refinement: Option<crate::plan::direct::optimal::Refinement>,
    /// Optimal plans of any chain: the exact bang-bang extremal and its certificate
    /// (costates from the adjoint), where it made the plan.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extremal: Option<crate::plan::indirect::extremal::Extremal>,
    /// Global searches of arms other than the 2-link one: the grid's fastest path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lattice: Option<crate::plan::search::lattice::LatticePath>,
    pub engines: Vec<serde_json::Value>,
    pub trials: Vec<crate::pipeline::Trial>,
    pub recording: Option<PathBuf>,
    pub passed: bool,
}

/// `toparm suite`: plans and replays every scenario, writes `out`, prints the table.
/// Returns whether every trial passed.
/// Runs and judges every trial of `run` (telling `trial` as each starts), then writes the
/// recording and the CSV files to `out`: the one path of the suite and `toparm global`.
/// A global search that found no path still gets its recording, to show why (CO(b), the
/// shadows, the start and the goal); any other scenario without a plan gets none.
pub fn run_and_record<'a>(
    run: crate::pipeline::Run<'a>,
    out: &Path,
    trial: &(dyn Fn(&str) + Sync),
) -> Result<(
    crate::pipeline::Run<'a>,
    Vec<crate::pipeline::Trial>,
    Option<PathBuf>,
)> {
    use rayon::prelude::*;
    let s = run.scenario;
    // The plan first: planning runs rayon joins, and a trial blocked on the plan's cell
    // must not wait for a join that its own thread would have to run. The trials then
    // replay in parallel; their replays are plain loops, each computed once and shared.
    let _ = run.plan();
    let ts: Vec<crate::pipeline::Trial> = crate::pipeline::trials(s)
        .par_iter()
        .map(|t| {
            trial(t);
            run.trial(t)
        })
        .collect();
    std::fs::create_dir_all(out).map_err(|source| Error::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let recording = out.join(format!("{}.rrd", s.name()));
    let wrote = match run.plan() {
        Ok(_) => {
            crate::output::record::write_scenario(&recording, &run, &ts)?;
            crate::output::write_files(out, &run)?;
            Some(recording)
        }
        Err(_) if s.is_global() => {
            crate::output::record::write_scenario(&recording, &run, &ts)?;
            Some(recording)
        }
        Err(_) => None,
    };
    Ok((run, ts, wrote))
}

/// `warn`: print the plausibility warnings of the scenarios' models.
pub fn suite(a: &SuiteArgs, warn: bool) -> Result<bool> {
    use crate::pipeline::{trials, Run};
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let paths = crate::scenario::collect(&a.inputs)?;
    if paths.is_empty() {
        return Err(Error::invalid(
            "suite",
            "inputs",
            format!("{:?}", a.inputs),
            "no scenario files (*.toml) found",
        ));
    }
    let scenarios = crate::scenario::load_all(&paths)?;
    if warn {
        warn_scenario_models(&scenarios);
    }
    let scenarios =
        (scenarios.iter().map(|s| a.run.select(s, "suite"))).collect::<Result<Vec<_>>>()?;
    for e in EngineKind::ALL {
        if !e.built() {
            eprintln!("note: engine {e} is not built into this binary: its trials are skipped");
        }
    }
    let scenarios: Vec<_> = scenarios.iter().map(|s| s.built_engines_only()).collect();
    std::fs::create_dir_all(&a.run.out).map_err(|source| Error::Io {
        path: a.run.out.clone(),
        source,
    })?;
    let n_trials: usize = scenarios.iter().map(|s| trials(s).len()).sum();
    let bar = indicatif::ProgressBar::new(n_trials as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "suite {bar:40} {pos}/{len} trials  {elapsed_precise}  {msg}",
        )
        .expect("template"),
    );
    let rows: Vec<Result<SuiteRow>> = scenarios
        .par_iter()
        .map(|s| {
            let (run, ts, wrote) = run_and_record(Run::new(s), &a.run.out, &|t| {
                bar.set_message(format!("{}/{t}", s.name()));
                bar.inc(1);
            })?;
            let plan = run.plan().ok();
            let engines = s
                .engines()
                .iter()
                .filter_map(|e| crate::output::suite::engine_json(&run, e.kind()))
                .collect();
            Ok(SuiteRow {
                scenario: s.name().to_string(),
                plan: plan.map(|p| p.label.clone()),
                t_final: plan.map(|p| p.t_final),
                paper_t: s.expect().t_s,
                solve_s: plan.map(|p| p.solve_s),
                t_search: plan.and_then(|p| p.search_t()),
                refinement: plan.and_then(|p| p.refinement().cloned()),
                extremal: plan.and_then(|p| p.adjoint().cloned()),
                lattice: plan.and_then(|p| p.lattice().cloned()),
                engines,
                passed: ts.iter().all(|t| t.passed),
                trials: ts,
                recording: wrote,
            })
        })
        .collect();
    bar.finish_and_clear();
    let rows: Vec<SuiteRow> = rows.into_iter().collect::<Result<_>>()?;
    let passed = rows.iter().all(|r| r.passed);
    let wall = t0.elapsed().as_secs_f64();
    write_atomic(&a.run.out.join("suite.csv"), suite_csv(&rows).as_bytes())?;
    let v = json!({"passed": passed, "wall_s": wall, "scenarios": rows});
    let text = serde_json::to_string_pretty(&v).expect("json");
    write_atomic(&a.run.out.join("suite.json"), text.as_bytes())?;
    if a.json {
        println!("{text}");
    } else {
        print_suite_table(&rows, wall, &a.run.out);
    }
    Ok(passed)
}

fn engine_field(r: &SuiteRow, e: &str, f: &str) -> Option<serde_json::Value> {
    r.engines
        .iter()
        .find(|x| x["engine"] == e)
        .map(|x| x[f].clone())
}

fn min_clearance(r: &SuiteRow) -> Option<f64> {
    r.engines
        .iter()
        .filter_map(|x| x["min_clearance"].as_f64())
        .reduce(f64::min)
}

fn max_torque(r: &SuiteRow) -> Vec<f64> {
    let mut m: Vec<f64> = Vec::new();
    for x in &r.engines {
        for (j, v) in x["max_abs_torque"]
            .as_array()
            .into_iter()
            .flatten()
            .enumerate()
        {
            let v = v.as_f64().unwrap_or(f64::NAN);
            if m.len() <= j {
                m.push(v);
            } else {
                m[j] = m[j].max(v);
            }
        }
    }
    m
}

fn suite_csv(rows: &[SuiteRow]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "scenario",
        "plan",
        "T_s",
        "paper_T_s",
        "reference_error",
        "mujoco_error",
        "rapier_error",
        "max_u1_Nm",
        "max_u2_Nm",
        "min_clearance_m",
        "trials",
        "failed_trials",
        "passed",
        // Extensions: each engine's error apart in positions (rad) and rates (rad/s), and
        // the step its replay needed (crate::output::suite).
        "reference_error_position_rad",
        "reference_error_velocity_rad_s",
        "mujoco_error_position_rad",
        "mujoco_error_velocity_rad_s",
        "rapier_error_position_rad",
        "rapier_error_velocity_rad_s",
        "reference_dt_s",
        "mujoco_dt_s",
        "rapier_dt_s",
        "rapier_substeps",
        "reference_refinements",
        "mujoco_refinements",
        "rapier_refinements",
    ])
    .expect("csv");
    let num = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:e}"));
    for r in rows {
        let err = |e| num(engine_field(r, e, "error_vs_plan").and_then(|v| v.as_f64()));
        let field = |e, f| num(engine_field(r, e, f).and_then(|v| v.as_f64()));
        let count = |e, f| {
            engine_field(r, e, f)
                .and_then(|v| v.as_u64())
                .map_or(String::new(), |n| n.to_string())
        };
        let mut ext = Vec::new();
        for e in ["reference", "mujoco", "rapier"] {
            ext.push(field(e, "error_vs_plan_position"));
            ext.push(field(e, "error_vs_plan_velocity"));
        }
        for e in ["reference", "mujoco", "rapier"] {
            ext.push(field(e, "dt_s"));
        }
        ext.push(count("rapier", "substeps"));
        for e in ["reference", "mujoco", "rapier"] {
            ext.push(count(e, "refinements"));
        }
        let mt = max_torque(r);
        w.write_record(
            [
                r.scenario.clone(),
                r.plan.clone().unwrap_or_default(),
                num(r.t_final),
                num(r.paper_t),
                err("reference"),
                err("mujoco"),
                err("rapier"),
                num(mt.first().copied()),
                num(mt.get(1).copied()),
                num(min_clearance(r)),
                r.trials.len().to_string(),
                r.trials
                    .iter()
                    .filter(|t| !t.passed)
                    .map(|t| t.trial.clone())
                    .collect::<Vec<_>>()
                    .join(" "),
                r.passed.to_string(),
            ]
            .into_iter()
            .chain(ext),
        )
        .expect("csv");
    }
    String::from_utf8(w.into_inner().expect("csv")).expect("utf8")
}

fn print_suite_table(rows: &[SuiteRow], wall: f64, out: &Path) {
    println!(
        "{:<24} {:<34} {:>12} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>13} {:>9}  result",
        "scenario",
        "plan",
        "T (s)",
        "paper",
        "ref q",
        "ref q'",
        "mujoco q",
        "mujoco q'",
        "rapier q",
        "rapier q'",
        "rapier dt",
        "max|u| (N m)",
        "min clr"
    );
    let f = |v: Option<f64>, p: usize, e: bool| match v {
        Some(x) if e => format!("{x:.1e}"),
        Some(x) => format!("{x:.p$}"),
        None => "-".into(),
    };
    for r in rows {
        let err = |e, part| f(engine_field(r, e, part).and_then(|v| v.as_f64()), 0, true);
        let (q, qd) = ("error_vs_plan_position", "error_vs_plan_velocity");
        let step = r
            .engines
            .iter()
            .find(|x| x["engine"] == "rapier")
            .map_or("-".into(), crate::output::suite::step_label);
        let mt = max_torque(r);
        let failed: Vec<&str> = r
            .trials
            .iter()
            .filter(|t| !t.passed)
            .map(|t| t.trial.as_str())
            .collect();
        let expect_fail = r.trials.iter().any(|t| t.checks.iter().any(|c| !c.passed));
        println!(
            "{:<24} {:<34} {:>12} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>13} {:>9}  {}",
            r.scenario,
            r.plan.as_deref().unwrap_or("(no plan)"),
            f(r.t_final, 9, false),
            f(r.paper_t, 4, false),
            err("reference", q),
            err("reference", qd),
            err("mujoco", q),
            err("mujoco", qd),
            err("rapier", q),
            err("rapier", qd),
            step,
            if mt.is_empty() {
                "-".into()
            } else {
                // Every joint's, so a 6-link row is wider than the column.
                let each: Vec<String> = mt.iter().map(|u| format!("{u:.2}")).collect();
                each.join("/")
            },
            f(min_clearance(r), 4, false),
            if !failed.is_empty() {
                format!("FAIL ({})", failed.join(", "))
            } else if expect_fail {
                "pass (failed as expected)".into()
            } else {
                "pass".into()
            }
        );
    }
    let bad: Vec<&crate::pipeline::Trial> = rows
        .iter()
        .flat_map(|r| &r.trials)
        .filter(|t| !t.passed)
        .collect();
    for t in &bad {
        println!("FAILED {}/{}:", t.scenario, t.trial);
        for p in &t.problems {
            println!("  {p}");
        }
    }
    println!(
        "{} scenarios, {} trials, {} failed, in {wall:.1} s (q, q': max |q(T) - q_plan(T)| in rad and max |q'(T) - q'_plan(T)| in rad/s; rapier dt: s / substeps, * where refined; min clr: smallest signed clearance in any engine, m)",
        rows.len(),
        rows.iter().map(|r| r.trials.len()).sum::<usize>(),
        bad.len()
    );
    println!("wrote {}/{{<scenario>.rrd, <scenario>.trajectory.csv, <scenario>.schedule.csv, suite.csv, suite.json}}", out.display());
}

/// `toparm path` arguments.
#[derive(clap::Args, Debug)]
pub struct PathArgs {
    /// Waypoints CSV, one angle column per joint (`phi_rad,psi_rad` for the 2-link arm,
    /// `q1_rad,...,qN_rad` for others): a cubic spline through them (2 rows: a line).
    pub path: PathBuf,
    /// Integration steps over lambda on the first pass.
    #[arg(long, default_value_t = 1000)]
    pub grid: usize,
    /// Refine (double the grid) until T changes by less than this (s); `inf`: one pass.
    #[arg(long, default_value_t = 1e-6)]
    pub tol: f64,
    /// Path speed dlambda/dt at the start and at the end (1/s).
    #[arg(long, default_value_t = 0.0)]
    pub mu_start: f64,
    #[arg(long, default_value_t = 0.0)]
    pub mu_end: f64,
    /// Write the torques as a schedule CSV with arcs of `--resolution` seconds.
    #[arg(long)]
    pub schedule_out: Option<PathBuf>,
    /// Arc length of `--schedule-out` (s).
    #[arg(long, default_value_t = 1e-3)]
    pub resolution: f64,
    /// Solve this many times and report the median solve time (for timing).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    #[arg(long)]
    pub json: bool,
}

/// `toparm path`.
pub fn path(spec: &ArmSpec, a: &PathArgs) -> Result<()> {
    spec.validate(&spec.name)?;
    crate::with_dof!(spec.dof(), N => path_n::<N>(spec, a), else spec.any_chain().map(|_| ()))
}

/// `toparm path` for an arm of `N` joints.
fn path_n<const N: usize>(spec: &ArmSpec, a: &PathArgs) -> Result<()> {
    use crate::plan::path::{self as phase, PhaseOptions};
    let chain = spec.chain::<N>()?;
    let p = crate::base::path::CubicSpline::<N>::from_csv(&a.path)?;
    crate::base::path::check_limits(&p, &chain.position_limits, &a.path.display().to_string())?;
    let opts = PhaseOptions {
        grid: a.grid,
        tol: a.tol,
        mu_start: a.mu_start,
        mu_end: a.mu_end,
        ..Default::default()
    };
    let mut times = Vec::new();
    let mut s = None;
    for _ in 0..a.repeat.max(1) {
        let t0 = std::time::Instant::now();
        s = Some(phase::solve(&chain, &p, &opts)?);
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let solve_s = times[times.len() / 2];
    let mut s = s.expect("solved");
    s.bounds = phase::lower_bounds(&chain, &p, &s);
    // An unconverged T is reported (JSON `converged: false`) but never written as a
    // schedule, and the command fails after the report.
    if let (Some(out), true) = (&a.schedule_out, s.converged) {
        s.schedule(&chain, &p, a.resolution)?.write_csv(out)?;
    }
    if a.json {
        let mut v = serde_json::to_value(&s).expect("json");
        v["solve_s"] = json!(solve_s);
        v["path"] = json!(crate::base::path::JointPath::describe(&p));
        println!("{}", serde_json::to_string_pretty(&v).expect("json"));
    } else {
        println!("path: {}", crate::base::path::JointPath::describe(&p));
        println!(
            "T = {:.10} s  (grid {}, |T - T(grid/2)| = {:.1e} s, tol {:e} s; solved in {:.3} ms)",
            s.t_final,
            s.grid,
            s.t_change,
            s.tol,
            solve_s * 1e3
        );
        println!("convergence (grid, T): {:?}", s.convergence);
        println!(
            "lower bounds t1 {:.6} <= t2 {:.6} <= t3 {:.6} <= t4 {:.6} s",
            s.bounds[0], s.bounds[1], s.bounds[2], s.bounds[3]
        );
        println!(
            "saturated (some |u_i| at its limit): {:.1}% of the time",
            100.0 * s.saturated_fraction
        );
        for sp in &s.switch_points {
            println!(
                "  switch at lambda = {:.6}, mu = {:.6} 1/s: {:?}",
                sp.lambda, sp.mu, sp.kind
            );
        }
    }
    if !s.converged {
        return Err(not_converged(&a.path, &s, a.schedule_out.as_deref()));
    }
    Ok(())
}

/// The error of `toparm path` when the doublings ran out before T settled to `--tol`.
fn not_converged(
    path: &Path,
    s: &crate::plan::path::PhaseSolution,
    schedule_out: Option<&Path>,
) -> Error {
    let n = s.convergence.len();
    Error::Unconverged(format!(
        "{}: the phase-plane T did not converge: |T(grid {}) - T(grid {})| = {:.3e} s > \
         --tol {:e} s after {} grid doublings (T = {:.9} s is the last pass's){}; \
         raise --grid, or loosen --tol",
        path.display(),
        s.grid,
        s.grid / 2,
        s.t_change,
        s.tol,
        n.saturating_sub(1),
        s.t_final,
        schedule_out.map_or(String::new(), |o| format!("; {} not written", o.display())),
    ))
}

/// `toparm global` arguments.
#[derive(clap::Args, Debug)]
pub struct GlobalArgs {
    /// A scenario file with `planner.kind = "global"`.
    pub scenario: PathBuf,
    /// Override the grid: this many cells per joint over the search box (m = 16, 32, ...).
    #[arg(long)]
    pub cells: Option<usize>,
    #[command(flatten)]
    pub run: RunArgs,
    /// One JSON object on stdout: `T`, `T_search`, `refinement`, `min_clearance` per
    /// engine, `candidates`, `search`, `solve_s`, and the checks.
    #[arg(long)]
    pub json: bool,
}

/// `toparm global`: the global search among the scenario's obstacles, its replays in
/// the engines and their checks. Returns whether every check passed.
/// `warn`: print the plausibility warnings of the scenario's model.
pub fn global(a: &GlobalArgs, warn: bool) -> Result<bool> {
    use crate::output::global::{print_json, GlobalReport, LatticeReport, Verdict};
    let s = global_scenario(a, warn)?;
    let (run, ts, wrote) = plan_and_record(&s, &a.run.out)?;
    let passed = ts.iter().all(|t| t.passed);
    let recording = wrote.unwrap_or_else(|| a.run.out.join(format!("{}.rrd", s.name())));
    if run.plan().is_err() {
        return Err(global_no_plan(run, &ts, &recording, a.json));
    }
    let Ok(p) = run.plan() else {
        return Ok(false);
    };
    let clear = min_clearances(&run);
    let verdict = Verdict {
        passed,
        trials: &ts,
        recording: &recording,
    };
    // Any other arm's global search: the grid path seeded the direct transcription.
    if let Some(l) = p.lattice() {
        if a.json {
            print_json(&LatticeReport::new(s.name(), p, l, &clear, verdict));
        } else {
            print_lattice(s.name(), p, l, verdict);
        }
        return Ok(passed);
    }
    let Some(g) = p.global().map(|o| &o.search) else {
        return Err(Error::invalid(
            s.name(),
            "planner.kind",
            format!("{:?}", s.planner().kind()),
            format!("the plan is not a global search's ({})", p.label),
        ));
    };
    if a.json {
        print_json(&GlobalReport::new(s.name(), p, g, &clear, verdict));
        return Ok(passed);
    }
    print_search(s.name(), p, g);
    print_refinement(p, g);
    for (e, c) in &clear {
        println!("{e}: min clearance {c}");
    }
    for t in &ts {
        for c in t.checks.iter().filter(|c| !c.passed) {
            println!("FAILED {}/{}: {}", s.name(), t.trial, c.detail);
        }
    }
    println!(
        "{}; wrote {}",
        if passed { "pass" } else { "FAIL" },
        recording.display()
    );
    Ok(passed)
}

/// The scenario of `toparm global`, loaded and checked to be a global search's, with the
/// command line's grid and engines.
fn global_scenario(a: &GlobalArgs, warn: bool) -> Result<crate::scenario::Scenario> {
    let mut s = crate::scenario::Scenario::from_file(&a.scenario)?;
    if warn {
        warn_scenario_models(std::slice::from_ref(&s));
    }
    if !s.searches_grid() {
        return Err(Error::invalid(
            a.scenario.display().to_string(),
            "planner.kind",
            format!("{:?}", s.planner().kind()),
            "`toparm global` needs planner.kind = \"global\"",
        ));
    }
    if let Some(m) = a.cells {
        s = s.with_grid_cells(m)?;
    }
    Ok(a.run.select(&s, "global")?.built_engines_only())
}

/// Plans `s` behind a spinner, then judges every trial and records the run to `out`
/// ([`run_and_record`]).
fn plan_and_record<'a>(
    s: &'a crate::scenario::Scenario,
    out: &Path,
) -> Result<(
    crate::pipeline::Run<'a>,
    Vec<crate::pipeline::Trial>,
    Option<PathBuf>,
)> {
    use crate::pipeline::{plan_with, Run};
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("global {spinner} {elapsed_precise}  {msg}")
            .expect("template"),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(100));
    let plan = plan_with(s, &|stage| bar.set_message(stage.to_string()));
    let recorded = run_and_record(Run::with_plan(s, plan), out, &|t| {
        bar.set_message(format!("trial {t}"))
    })?;
    bar.finish_and_clear();
    Ok(recorded)
}

/// A global search without a plan: its report (JSON, or the recording's path on
/// stderr), and the plan's own error, of its own kind, for the exit code.
fn global_no_plan(
    run: crate::pipeline::Run,
    ts: &[crate::pipeline::Trial],
    recording: &Path,
    json: bool,
) -> Error {
    use crate::output::global::{print_json, NoPlanReport, Verdict};
    let name = run.scenario.name().to_string();
    let e = match run.into_plan() {
        Err(e) => e,
        Ok(p) => Error::invalid(name.clone(), "plan", p.label, "was made after it failed"),
    };
    if json {
        print_json(&NoPlanReport {
            scenario: &name,
            error: e.to_string(),
            verdict: Verdict {
                passed: false,
                trials: ts,
                recording,
            },
        });
    } else {
        eprintln!(
            "wrote {} (joint space, obstacles and shadows)",
            recording.display()
        );
    }
    e
}

/// Each engine's minimum signed clearance (m), by engine name.
fn min_clearances(run: &crate::pipeline::Run) -> serde_json::Map<String, serde_json::Value> {
    let mut clear = serde_json::Map::new();
    for e in run.scenario.engines() {
        if let Some(Ok(r)) = run.replay(e.kind()) {
            clear.insert(e.kind().to_string(), json!(r.min_clearance));
        }
    }
    clear
}

/// A 3-link global search's summary: the plan, the lattice search, the verdict.
fn print_lattice(
    name: &str,
    p: &crate::plan::outcome::Plan,
    l: &crate::plan::search::lattice::LatticePath,
    v: crate::output::global::Verdict,
) {
    let (passed, recording) = (v.passed, v.recording);
    println!("{}: T = {:.6} s ({})", name, p.t_final, p.label);
    println!(
        "grid: {} nodes ({} free), {} directions, spacing {:?} rad; {} states settled, \
         {} edges evaluated; fastest grid path {} nodes, t2 = {:.6} s, in {:.2} s",
        l.nodes,
        l.free_nodes,
        l.directions,
        l.spacing_rad,
        l.settled,
        l.edges_evaluated,
        l.points.len(),
        l.t2_s,
        l.search_s
    );
    println!(
        "solve {:.2} s; {}; wrote {}",
        p.solve_s,
        if passed {
            "all checks pass"
        } else {
            "CHECKS FAIL"
        },
        recording.display()
    );
}

/// A 2-link global search's summary: the plan, the search and its candidates.
fn print_search(name: &str, p: &crate::plan::outcome::Plan, g: &crate::plan::global::GlobalPlan) {
    println!(
        "{}: T = {:.6} s to {:?} rad ({} control points){}",
        name,
        p.t_final,
        g.goal,
        g.path.control.len(),
        p.free().map_or(String::new(), |f| format!(
            "; free optimum {:.6} s (+{:.2} %)",
            f.t_final,
            100.0 * (p.t_final / f.t_final - 1.0)
        ))
    );
    let st = &g.search;
    println!(
        "search: {} nodes ({} free), {} edges ({} free); {} states expanded, {} edges relaxed; \
         bounded out: {} by t1, {} by t2",
        st.nodes,
        st.free_nodes,
        st.edges,
        st.free_edges,
        st.expanded,
        st.relaxed,
        st.bounded_t1,
        st.bounded_t2
    );
    println!(
        "upper bound {:.6} s (epsilon {:.2e} s{}), V_max {:.3} rad/s",
        g.upper_bound,
        g.epsilon,
        if g.epsilon_from_sensitivity {
            ", sensitivity test"
        } else {
            ", given"
        },
        g.v_max
    );
    println!(
        "{:>4}  {:>9} {:>9}  {:>9} {:>9} {:>9} {:>9}  {:>9}  {:>8}  verdict",
        "cand", "grid t1", "grid t2", "t1", "t2", "t3", "t4", "local T", "min clr"
    );
    for (k, c) in g.candidates.iter().enumerate() {
        let o = c.optimised.as_ref();
        println!(
            "{:>4}  {:>9.4} {:>9.4}  {:>9.4} {:>9.4} {:>9.4} {:>9.4}  {:>9}  {:>8}  {}{}",
            k,
            c.grid_path.t1,
            c.grid_path.t2,
            c.bounds[0],
            c.bounds[1],
            c.bounds[2],
            c.bounds[3],
            o.map_or("-".into(), |o| format!("{:.5}", o.t)),
            o.map_or("-".into(), |o| format!("{:.4}", o.min_clearance)),
            c.verdict,
            if k == g.best { " (best)" } else { "" }
        );
    }
}

/// The stages' times and the refinement of a 2-link global search.
fn print_refinement(p: &crate::plan::outcome::Plan, g: &crate::plan::global::GlobalPlan) {
    let sg = &g.stages;
    println!(
        "stages: grid {:.3} s, branch and bound {:.3} s, local optimisation {:.3} s, final {:.3} s, refinement {:.3} s",
        sg.grid_s, sg.search_s, sg.optimise_s, sg.final_s, sg.refine_s
    );
    if let Some(r) = p.refinement() {
        println!(
            "refinement: T = {:.9} s ({:.2} % below the search's B-spline motion, T_search = {:.6} s); \
             {} on {} intervals ({} IPOPT iterations), KKT residual {:.1e}, violation {:.1e}",
            r.t_final,
            100.0 * (1.0 - r.t_final / g.solution.t_final),
            g.solution.t_final,
            r.structure,
            r.intervals,
            r.iterations,
            r.kkt_residual,
            r.max_violation
        );
        for c in &r.contacts {
            println!(
                "  {:?} of link {} with obstacles[{}] at t = {:.6} s (multiplier {:.3})",
                c.kind, c.link, c.obstacle, c.time, c.multiplier
            );
        }
        println!(
            "  exact: {} ({})",
            if r.exact { "yes" } else { "no" },
            r.exact_note
        );
    } else if let Some(e) = p.refinement_error() {
        println!("refinement failed, the plan is the search's motion: {e}");
    }
}

/// `toparm mjcf MODEL.toml [-o FILE]`: MuJoCo's model of the arm in `model`, generated
/// (checked by loading it in MuJoCo where the engine is built), on stdout or written
/// atomically to `out`.
/// `warn`: print the model's plausibility warnings.
pub fn mjcf(model: &Path, out: Option<&Path>, warn: bool) -> Result<()> {
    let spec = ArmSpec::from_file(model)?;
    if warn {
        warn_implausible(&spec, model);
    }
    let text = crate::sim::mjcf::generate(&spec, &model.display().to_string());
    // The text as written, loaded and checked by MuJoCo (under the name it gets).
    #[cfg(feature = "mujoco")]
    {
        let name = out.map_or_else(|| model.with_extension("xml"), Path::to_path_buf);
        crate::sim::mujoco::MujocoEngine::from_text(&spec, &name, &text, &[], Integrator::Rk4)?;
    }
    match out {
        Some(path) => write_atomic(path, text.as_bytes()),
        None => {
            print!("{text}");
            Ok(())
        }
    }
}
