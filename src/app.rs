//! What the commands do, behind the thin CLI in `main.rs`.

use crate::error::{Error, Result};
use crate::model::{ArmSpec, Chain};
use crate::plan::map;
use crate::plan::pmp::{self, Extremal, Options};
use crate::plan::structure::{candidates, fmt_angle, paper_type, Goal, Structure};
use crate::plan::switching;
use crate::report::{extremal_json, map_csv, map_json, map_png, write_atomic};
use crate::schedule::Schedule;
use crate::sim::{self, reference::Reference, Engine, State};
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

/// `toparm solve`.
pub fn solve(
    spec: &ArmSpec,
    goal: &Goal,
    structure: Option<Structure>,
    all: bool,
    json_out: bool,
    schedule_out: Option<&Path>,
) -> Result<()> {
    let chain = spec.chain::<2>()?;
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
    let (ok, failed) = pmp::solve_these(&chain, goal, &list, &opts);
    let failures: Vec<String> = failed.iter().map(|(s, e)| format!("{s}: {e}")).collect();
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
                fmt_angle(f.goal.psi_b),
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
    let chain = spec.chain::<2>()?;
    crate::report::load_font()?;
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
    /// Largest step (s); steps are cut at every switch.
    #[arg(long)]
    pub dt: Option<f64>,
    /// MuJoCo integrator: rk4 | euler | implicit.
    #[arg(long, default_value = "rk4")]
    pub integrator: String,
    /// Rapier solver substeps.
    #[arg(long)]
    pub substeps: Option<usize>,
    /// Scenario file with obstacles (TOML).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// MJCF of the arm for MuJoCo.
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    /// Goal joint angles `PHI,PSI` (rad, multiples of pi accepted) to check the final
    /// state against (at rest).
    #[arg(long, allow_hyphen_values = true)]
    pub goal: Option<String>,
    #[arg(long)]
    pub json: bool,
}

/// Parses `PHI,PSI` (rad).
fn parse_goal(s: &str) -> Result<[f64; 2]> {
    let bad = |why: String| Error::invalid("replay", "--goal", s, why);
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 2 {
        return Err(bad("expected PHI,PSI, e.g. 0.76,-2pi".into()));
    }
    let phi = crate::plan::structure::parse_angle(parts[0]).map_err(bad)?;
    let psi = crate::plan::structure::parse_angle(parts[1]).map_err(bad)?;
    Ok([phi, psi])
}

/// `toparm replay`.
pub fn replay(spec: &ArmSpec, a: &ReplayArgs) -> Result<()> {
    let sched = Schedule::read_csv(&a.schedule, &spec.torque_limits())?;
    let goal = a.goal.as_deref().map(parse_goal).transpose()?;
    let (mut engine, dt) = make_engine(spec, a)?;
    let x0 = State::rest(&vec![0.0; spec.dof()]);
    let r = sim::replay(engine.as_mut(), &sched, &x0, dt)?;
    let fs = r.final_state.interleaved();
    // What the plan predicts: the reference RK4 of the model at dt = 1e-4, steps cut at
    // every switch (exact to ~1e-13 for these schedules).
    let predicted =
        sim::replay(&mut Reference::new(spec.chain::<2>()?), &sched, &x0, 1e-4)?.final_state;
    let err_ref = r.final_state.max_abs_diff(&predicted);
    let err_goal = goal.map(|g| r.final_state.max_abs_diff(&State::rest(&g)));
    if a.json {
        let v = json!({
            "predicted_final_state": predicted.interleaved(),
            "error_vs_predicted": err_ref,
            "goal": goal,
            "error_vs_goal": err_goal,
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
        println!("final state [phi, phi', psi, psi'] = {fs:?}");
        println!("max |x(T) - predicted (reference RK4, dt 1e-4)| = {err_ref:.3e}");
        if let Some(e) = err_goal {
            println!("max |x(T) - goal| = {e:.3e}");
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
    Ok(())
}

fn make_engine(spec: &ArmSpec, a: &ReplayArgs) -> Result<(Box<dyn Engine>, f64)> {
    let obstacles = match &a.scenario {
        Some(p) => crate::scenario::Scenario::from_file(p)?.obstacles,
        None => Vec::new(),
    };
    match a.engine.as_str() {
        "reference" => {
            if !obstacles.is_empty() {
                return Err(Error::invalid("replay", "--engine", "reference", "the reference integrator has no obstacles; use mujoco or rapier with --scenario"));
            }
            Ok((
                Box::new(Reference::new(spec.chain::<2>()?)),
                a.dt.unwrap_or(1e-3),
            ))
        }
        "mujoco" => {
            use crate::sim::mujoco::{Integrator, MujocoEngine};
            let integrator: Integrator = a.integrator.parse()?;
            let default_xml = PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/models/geering_arm.xml"
            ));
            let xml = a.mjcf.clone().unwrap_or(default_xml);
            Ok((
                Box::new(MujocoEngine::new(spec, &xml, &obstacles, integrator)?),
                a.dt.unwrap_or(1e-3),
            ))
        }
        "rapier" => {
            use crate::sim::rapier::{RapierEngine, RapierOptions, DEFAULT_DT};
            let mut o = RapierOptions::default();
            if let Some(n) = a.substeps {
                o.substeps = n;
            }
            Ok((
                Box::new(RapierEngine::new(spec, &obstacles, o)?),
                a.dt.unwrap_or(DEFAULT_DT),
            ))
        }
        other => Err(Error::invalid(
            "replay",
            "--engine",
            other,
            "must be reference, mujoco or rapier",
        )),
    }
}

/// The default job: the paper's four examples (and twins) by both methods, the map, and
/// a reference replay of every plan; everything written to `out`.
pub fn paper_suite(spec: &ArmSpec, out: &Path) -> Result<()> {
    let chain = spec.chain::<2>()?;
    crate::report::load_font()?;
    let opts = Options::default();
    println!(
        "toparm paper suite: the 2-link arm of section 4 (|u1| <= {} N m, |u2| <= {} N m)",
        chain.umax[0], chain.umax[1]
    );
    println!(
        "{:<6} {:<20} {:>7} {:>13} {:>8} {:>13} {:>10} {:>9}  switches u1 | u2 (s)",
        "type", "structure", "phi_b", "T (s)", "paper T", "T switching", "|dT|", "replay"
    );
    let mut rows = Vec::new();
    let mut engine_rows = Vec::new();
    for e in crate::paper::examples() {
        let base = crate::plan::structure::paper_structures()[(e.kind - 1) as usize]
            .1
            .clone();
        let mut structures = vec![base.clone()];
        if base.mirror() != base {
            structures.push(base.mirror());
        }
        for s in structures {
            let goal = Goal {
                phi_b: e.phi_b,
                psi_b: e.psi_b,
            };
            let x = pmp::solve_structure(&chain, &goal, &s, &opts)?;
            if !x.certificate.optimal {
                return Err(Error::NotCertified(format!(
                    "paper type {} ({s}): {:?}",
                    e.kind, x.certificate
                )));
            }
            let (_, sw, t) = pmp::anchor(&s).expect("paper structures have anchors");
            let b = switching::solve(&chain, &goal, &s, &sw, t, switching::DEFAULT_DT)?;
            let sched = x.schedule(&chain)?;
            let mut eng = Reference::new(chain.clone());
            let rep = sim::replay(&mut eng, &sched, &State::rest(&[0.0, 0.0]), 1e-4)?;
            let err = rep
                .final_state
                .max_abs_diff(&State::rest(&[goal.phi_b, goal.psi_b]));
            let engine_err = |eng: &mut dyn Engine, dt: f64| -> Result<(f64, usize)> {
                let r = sim::replay(eng, &sched, &State::rest(&[0.0, 0.0]), dt)?;
                Ok((
                    r.final_state.max_abs_diff(&rep.final_state),
                    r.torque_violations,
                ))
            };
            let xml = PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/models/geering_arm.xml"
            ));
            let (mj_err, mj_viol) = engine_err(
                &mut crate::sim::mujoco::MujocoEngine::new(
                    spec,
                    &xml,
                    &[],
                    crate::sim::mujoco::Integrator::Rk4,
                )?,
                1e-3,
            )?;
            let (ra_err, ra_viol) = engine_err(
                &mut crate::sim::rapier::RapierEngine::new(spec, &[], Default::default())?,
                crate::sim::rapier::DEFAULT_DT,
            )?;
            engine_rows.push(format!(
                "{:<6} mujoco rk4 dt 1e-3: {mj_err:.1e} ({mj_viol} torque violations)   rapier dt {:e}: {ra_err:.1e} ({ra_viol} torque violations)",
                paper_type(&s).unwrap_or_default(),
                crate::sim::rapier::DEFAULT_DT
            ));
            let name = paper_type(&s).unwrap_or_default();
            let sched_path = out.join(format!("type{}.csv", name.replace('\'', "_twin")));
            sched.write_csv(&sched_path)?;
            println!(
                "{:<6} {:<20} {:>7.4} {:>13.9} {:>8} {:>13.9} {:>10.1e} {:>9.1e}  {:?} | {:?}",
                name,
                s.to_string(),
                e.phi_b,
                x.t_final,
                e.t_final,
                b.t_final,
                (x.t_final - b.t_final).abs(),
                err,
                x.switches[0]
                    .iter()
                    .map(|v| (v * 1e4).round() / 1e4)
                    .collect::<Vec<_>>(),
                x.switches[1]
                    .iter()
                    .map(|v| (v * 1e4).round() / 1e4)
                    .collect::<Vec<_>>()
            );
            let mut j = extremal_json(&x);
            j["paper_T"] = json!(e.t_final);
            j["paper_switches_u1"] = json!(e.switches_u1);
            j["paper_switches_u2"] = json!(e.switches_u2);
            j["switching_method_T"] = json!(b.t_final);
            j["reference_replay_final_error"] = json!(err);
            j["schedule_file"] = json!(sched_path);
            rows.push(j);
        }
    }
    write_atomic(
        &out.join("paper_examples.json"),
        serde_json::to_string_pretty(&rows)
            .expect("json")
            .as_bytes(),
    )?;
    println!("(replay: max |x(T) - goal| of the plan replayed in the reference RK4 at dt = 1e-4)");
    println!("open-loop replays of the same plans, max |x(T) - x_reference(T)|:");
    for r in &engine_rows {
        println!("  {r}");
    }
    let t0 = std::time::Instant::now();
    let m = run_map(&chain)?;
    let wall = t0.elapsed().as_secs_f64();
    write_map(&m, &chain, out)?;
    print_map_summary(&m, wall, out);
    Ok(())
}
