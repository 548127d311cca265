//! The harness: plans a scenario, replays the plan in every engine, and judges each
//! replay by named checks. One [`Run`] per scenario computes the plan and each
//! engine's replay once (on first use), so the suite and the test runner share it.

use crate::base::geometry::arm_clearance;
use crate::base::model::Chain;
use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use crate::plan::pmp::{self, Extremal, Options};
use crate::plan::structure::{candidates, fmt_angle, paper_type, Goal};
use crate::scenario::{EngineSpec, PlannerSpec, Scenario};
use crate::sim::{self, reference::Reference, Engine, Replay, State, TORQUE_TOL};
use serde::Serialize;
use std::collections::BTreeSet;
use std::f64::consts::TAU;
use std::sync::OnceLock;

/// Every check's name, as scenario files and reports spell it.
pub const CHECKS: &[&str] = &[
    // the plan trial
    "plan",
    "certificate",
    "second_method",
    "plan_torque",
    "plan_joint_limits",
    "plan_clearance",
    "T",
    "switches",
    "type",
    "psi_b",
    "tie",
    "vs_free_optimum",
    "free_collides",
    "optimal",
    // each engine's trial
    "replay",
    "final_vs_plan",
    "final_vs_goal",
    "final_vs_reference",
    "final_vs_mujoco",
    "torque",
    "joint_limits",
    "clearance",
];

/// The trial names of a scenario: "plan", then its enabled engines.
pub fn trials(s: &Scenario) -> Vec<String> {
    let mut v = vec!["plan".to_string()];
    v.extend(s.file.engines.enabled().into_iter().map(String::from));
    v
}

/// Step of the reference integrator that predicts a schedule's motion (s): RK4 with
/// steps cut at every switch agrees with dt = 1e-5 to 6e-14 (measured on type 3).
pub const PREDICTION_DT: f64 = 1e-4;

/// The default tolerance of a final-state check (rad, rad/s), from measurements on the
/// paper's schedules (docs/testing.md, "Default tolerances"), plus [`sampling_allowance`] on
/// `final_vs_plan` and `final_vs_goal` for plans whose torques were sampled into arcs of
/// `sampled_s` (s); a scenario may set its own.
pub fn default_tolerance(
    engine: &str,
    setup: &EngineSetup,
    check: &str,
    sampled_s: Option<f64>,
) -> f64 {
    let sampling = match (sampled_s, check) {
        (Some(h), "final_vs_plan" | "final_vs_goal") => sampling_allowance(engine, h),
        _ => 0.0,
    };
    engine_tolerance(engine, setup) + sampling
}

/// The part of a path or global plan's final-state error that its torque arcs of
/// `resolution_s` (s) make, not the engine: the plan's motion follows the continuous
/// torque profile, the replay its arcs' midpoint torques. Measured at 1 ms arcs on the
/// suite: reference and MuJoCo <= 3.8e-4, Rapier <= 6.8e-4 (`global_winding`); on
/// `global_winding` at 0.5 / 1 / 2 / 4 ms arcs 1.0e-4 / 3.8e-4 / 6.9e-4 / 9.2e-4
/// (Rapier 1.2e-3 at 4 ms). Allowed: 1e-3 (Rapier 2e-3) per ms of arc, never less than
/// at 1 ms.
pub fn sampling_allowance(engine: &str, resolution_s: f64) -> f64 {
    let per_ms = if engine == "rapier" { 2e-3 } else { 1e-3 };
    per_ms * (resolution_s / 1e-3).max(1.0)
}

/// The engine's own part of a final-state tolerance (rad, rad/s).
fn engine_tolerance(engine: &str, setup: &EngineSetup) -> f64 {
    match engine {
        // RK4 at dt 1e-4 against the planner's RK6 prediction and the goal: <= 9.4e-11
        // on the suite; 1e-9 leaves a factor 10.
        "reference" => 1e-9,
        "mujoco" => match setup.integrator.as_deref().unwrap_or("rk4") {
            // RK4 cut at switches, dt 1e-3: <= 2.4e-9 on the suite (pi_psi0); RK4's error
            // goes as dt^4. 1e-8 at dt <= 1e-3 leaves a factor 4.
            "rk4" => 1e-8 * (setup.dt / 1e-3).powi(4).max(1.0),
            // Euler and implicit Euler are first order: 4.77e-3 at dt 1e-4 on type 4,
            // i.e. 48 dt; 100 dt leaves a factor 2.
            _ => 100.0 * setup.dt,
        },
        // Rapier is first order: <= 3.2e-4 at dt 1e-4 with 10 substeps on the suite
        // (3.2 dt); 10 dt leaves a factor 3.
        "rapier" => 10.0 * setup.dt,
        _ => 1e-9,
    }
}

/// The pass/fail of one named check, with the value it measured and its limit.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    pub name: &'static str,
    pub value: f64,
    pub limit: f64,
    pub passed: bool,
    pub detail: String,
}

impl Check {
    fn at_most(name: &'static str, value: f64, limit: f64, what: &str) -> Check {
        let passed = value <= limit;
        Check {
            name,
            value,
            limit,
            passed,
            detail: format!(
                "{what} = {value:.3e} {} {limit:.3e}",
                if passed { "<=" } else { "exceeds the limit" }
            ),
        }
    }
    fn at_least(name: &'static str, value: f64, limit: f64, what: &str) -> Check {
        let passed = value >= limit;
        Check {
            name,
            value,
            limit,
            passed,
            detail: format!(
                "{what} = {value:.6} {} {limit:.6}",
                if passed { ">=" } else { "is below the limit" }
            ),
        }
    }
    fn flag(name: &'static str, passed: bool, detail: String) -> Check {
        Check {
            name,
            value: if passed { 0.0 } else { 1.0 },
            limit: 0.0,
            passed,
            detail,
        }
    }
}

/// One sample of the plan's own predicted motion.
#[derive(Clone, Debug)]
pub struct PlanSample {
    pub t: f64,
    pub state: State,
    pub u: Vec<f64>,
    /// Switching functions h1, h2 (bang-bang plans).
    pub h: Option<[f64; 2]>,
}

/// What a planner produced for a scenario.
#[derive(Clone, Debug)]
pub struct Plan {
    pub label: String,
    pub schedule: Schedule,
    pub t_final: f64,
    /// The goal the plan ends at (for `same_pose`, the winding that won).
    pub goal: Option<State>,
    pub samples: Vec<PlanSample>,
    pub extremal: Option<Extremal>,
    pub solve_s: f64,
    /// The phase-plane solution (path plans): limit curve, profile, switching points.
    pub phase: Option<crate::plan::phase::PhaseSolution>,
    /// The global search (global plans): candidates, statistics, the grid.
    pub global: Option<Box<crate::plan::global::GlobalPlan>>,
    /// Global plans: the certified bang-bang optimum between the same states,
    /// obstacles ignored.
    pub free: Option<Box<Plan>>,
    /// The direct transcription's report (global and optimal plans), where it ran.
    pub refinement: Option<crate::plan::optimal::Refinement>,
    /// Why a refinement that was asked for failed (the plan is then the search's).
    pub refinement_error: Option<String>,
    /// Global plans: T of the search's own B-spline motion (s).
    pub search_t: Option<f64>,
    /// Arc length of torques sampled from a continuous profile (s): path plans and
    /// unrefined global plans; the default final-state tolerances allow for it.
    pub sampled_s: Option<f64>,
}

/// The geometric path of a `planner.kind = "path"` scenario.
pub fn scenario_path(s: &Scenario) -> Result<Box<dyn crate::base::path::JointPath<2>>> {
    let pts = s.path_points.clone().expect("validated");
    Ok(if s.path_is_bspline {
        Box::new(crate::base::path::BSpline::new(pts)?)
    } else {
        Box::new(crate::base::path::CubicSpline::new(
            pts,
            &s.path.display().to_string(),
        )?)
    })
}

impl Plan {
    /// The plan's predicted final state.
    pub fn predicted_final(&self) -> &State {
        &self.samples.last().expect("a plan has samples").state
    }
}

/// An engine as configured for a scenario.
#[derive(Clone, Debug, Serialize)]
pub struct EngineSetup {
    pub dt: f64,
    pub integrator: Option<String>,
    pub substeps: Option<usize>,
}

impl EngineSetup {
    pub fn of(engine: &str, e: &EngineSpec) -> Self {
        let dt = e.dt_s.unwrap_or(match engine {
            "rapier" => sim::rapier::DEFAULT_DT,
            "mujoco" => 1e-3,
            _ => PREDICTION_DT,
        });
        EngineSetup {
            dt,
            integrator: (engine == "mujoco")
                .then(|| e.integrator.clone().unwrap_or_else(|| "rk4".into())),
            substeps: (engine == "rapier").then(|| {
                e.substeps
                    .unwrap_or(sim::rapier::RapierOptions::default().substeps)
            }),
        }
    }
    pub fn describe(&self) -> String {
        let mut s = format!("dt {:e} s", self.dt);
        if let Some(i) = &self.integrator {
            s += &format!(", {i}");
        }
        if let Some(n) = self.substeps {
            s += &format!(", {n} substeps");
        }
        s
    }
}

/// Builds an engine for a scenario's arm and obstacles.
pub fn make_engine(s: &Scenario, engine: &str, setup: &EngineSetup) -> Result<Box<dyn Engine>> {
    build_engine(&s.spec, &s.mjcf, s.obstacles(), engine, setup)
}

/// Builds an engine for an arm (`mjcf`: MuJoCo's model of it) among `obstacles`; the
/// one constructor behind the suite and `toparm replay`.
pub fn build_engine(
    spec: &crate::base::model::ArmSpec,
    mjcf: &std::path::Path,
    obstacles: &[crate::base::geometry::Obstacle],
    engine: &str,
    setup: &EngineSetup,
) -> Result<Box<dyn Engine>> {
    let radii = spec.radii();
    Ok(match engine {
        "reference" => Box::new(Reference::with_obstacles(
            spec.chain::<2>()?,
            &radii,
            obstacles,
        )),
        #[cfg(not(feature = "mujoco"))]
        "mujoco" => {
            let _ = mjcf;
            return Err(sim::not_built("mujoco"));
        }
        #[cfg(feature = "mujoco")]
        "mujoco" => {
            let integrator = setup.integrator.as_deref().unwrap_or("rk4").parse()?;
            Box::new(sim::mujoco::MujocoEngine::new(
                spec, mjcf, obstacles, integrator,
            )?)
        }
        "rapier" => {
            let mut o = sim::rapier::RapierOptions::default();
            if let Some(n) = setup.substeps {
                o.substeps = n;
            }
            Box::new(sim::rapier::RapierEngine::new(spec, obstacles, o)?)
        }
        other => {
            return Err(Error::invalid(
                "harness",
                "engine",
                other,
                "must be reference, mujoco or rapier",
            ))
        }
    })
}

/// Plans a scenario with its planner.
pub fn plan(s: &Scenario) -> Result<Plan> {
    plan_with(s, &|_| {})
}

/// Plans a scenario; `progress` hears the global search's stages as they start.
pub fn plan_with(s: &Scenario, progress: &(dyn Fn(&str) + Sync)) -> Result<Plan> {
    let t0 = std::time::Instant::now();
    let chain = s.spec.chain::<2>()?;
    let mut p = match &s.file.planner {
        PlannerSpec::BangBang { same_pose, .. } => plan_bang_bang(s, &chain, *same_pose)?,
        PlannerSpec::Path {
            grid,
            tol_s,
            resolution_s,
            mu_start,
            mu_end,
            ..
        } => {
            let path = scenario_path(s)?;
            let opts = crate::plan::phase::PhaseOptions {
                grid: *grid,
                tol: *tol_s,
                mu_start: *mu_start,
                mu_end: *mu_end,
                ..Default::default()
            };
            let sol = crate::plan::phase::solve(&chain, path.as_ref(), &opts).map_err(|e| {
                Error::Other(format!("{}: phase-plane planner: {e}", s.path.display()))
            })?;
            path_plan(&chain, path.as_ref(), sol, *resolution_s, s.goal.clone())?
        }
        PlannerSpec::Global {
            spacing_rad,
            box_rad: _,
            turn_limit_deg,
            tube_rad,
            max_candidates,
            control_points,
            same_pose,
            opt_grid,
            epsilon_s,
            resolution_s,
            grid_halvings,
            ..
        } => {
            let radii = s.spec.radii();
            let world = crate::plan::global::World {
                chain: &chain,
                radii: &radii,
                obstacles: s.obstacles(),
            };
            let opts = crate::plan::global::GlobalOptions {
                bounds: s.box_rad(),
                spacing: *spacing_rad,
                turn_limit_deg: *turn_limit_deg,
                tube_rad: *tube_rad,
                max_candidates: *max_candidates,
                control_points: crate::scenario::search_control_points(
                    *control_points,
                    s.file.planner.refinement().is_some(),
                ),
                same_pose: *same_pose,
                margin: s.file.clearance_margin_m,
                opt_grid: *opt_grid,
                epsilon: *epsilon_s,
                refine: s.file.planner.refinement(),
                grid_halvings: *grid_halvings,
                ..Default::default()
            };
            let q = |st: &State| [st.q[0], st.q[1]];
            let goal = s.goal.as_ref().expect("validated");
            let mut g = crate::plan::global::plan(&world, q(&s.start), q(goal), &opts, progress)
                .map_err(|e| Error::Other(format!("{}: global planner: {e}", s.path.display())))?;
            let search = format!(
                "global, {} cand., {}-point spline",
                g.candidates.len(),
                g.path.control.len()
            );
            let mut p = match g.refined.take() {
                Some(Ok(o)) => {
                    let mut p = refined_plan(&chain, &s.start, o)?;
                    p.label = format!("global, {} cand., {}", g.candidates.len(), p.label);
                    p
                }
                other => {
                    let mut p = path_plan(
                        &chain,
                        &g.path,
                        g.solution.clone(),
                        *resolution_s,
                        Some(State::rest(&g.goal)),
                    )?;
                    p.label = search;
                    p.refinement_error = other.and_then(|r| r.err());
                    p
                }
            };
            p.search_t = Some(g.solution.t_final);
            // The free optimum between the same states: what the obstacles cost, and
            // the motion that would have hit them.
            p.free = g
                .free_optima
                .iter()
                .min_by(|a, b| a.t_final.total_cmp(&b.t_final))
                .map(|e| extremal_plan(&chain, e.clone()))
                .transpose()?
                .map(Box::new);
            p.global = Some(Box::new(g));
            p
        }
        PlannerSpec::Optimal { same_pose, .. } => {
            let opts = s
                .file
                .planner
                .refinement()
                .expect("an optimal planner refines");
            plan_optimal(s, &chain, *same_pose, &opts)?
        }
        PlannerSpec::Schedule { .. } => {
            let path = s.schedule_file.as_ref().expect("validated");
            // Not clipped: the torque checks judge what the file asks for.
            let sched = Schedule::read_csv(path, &vec![f64::INFINITY; s.spec.dof()])?;
            let label = format!(
                "schedule {}",
                path.file_name().unwrap_or_default().to_string_lossy()
            );
            schedule_plan(&chain, sched, &s.start, s.goal.clone(), label)?
        }
    };
    p.solve_s = t0.elapsed().as_secs_f64();
    Ok(p)
}

/// A plan from a phase-plane solution on `path`: its bounds, its torques as a schedule
/// of arcs of `resolution` (s), and its samples.
fn path_plan(
    chain: &Chain<2>,
    path: &dyn crate::base::path::JointPath<2>,
    mut sol: crate::plan::phase::PhaseSolution,
    resolution: f64,
    goal: Option<State>,
) -> Result<Plan> {
    sol.bounds = crate::plan::phase::lower_bounds(chain, path, &sol);
    let schedule = sol.schedule(chain, path, resolution)?;
    let samples = sol
        .samples()
        .iter()
        .map(|&(l, mu, t)| {
            let [f, fd, _] = path.eval(l);
            PlanSample {
                t,
                state: State {
                    q: f.to_vec(),
                    qd: fd.iter().map(|v| v * mu).collect(),
                },
                u: sol.torque_at(chain, path, t).to_vec(),
                h: None,
            }
        })
        .collect();
    Ok(Plan {
        label: format!("path, {} switch points", sol.switch_points.len()),
        t_final: sol.t_final,
        schedule,
        goal,
        samples,
        extremal: None,
        solve_s: 0.0,
        phase: Some(sol),
        global: None,
        free: None,
        refinement: None,
        refinement_error: None,
        search_t: None,
        sampled_s: Some(resolution),
    })
}

fn plan_bang_bang(s: &Scenario, chain: &Chain<2>, same_pose: bool) -> Result<Plan> {
    let g = s.goal.as_ref().expect("validated");
    let (phi, psi) = (g.q[0], g.q[1]);
    let mut windings = vec![psi];
    if same_pose {
        let [lo, hi] = chain.position_limits[1];
        windings.extend(
            [psi - TAU, psi + TAU]
                .into_iter()
                .filter(|v| (lo..=hi).contains(v)),
        );
    }
    let opts = Options::default();
    let mut best: Option<Extremal> = None;
    let mut failures = Vec::new();
    for (k, &w) in windings.iter().enumerate() {
        let goal = Goal::new(phi, w)?;
        let list = match (&s.structure, k) {
            (Some(st), 0) => vec![st.clone()],
            _ => candidates(w),
        };
        let (ok, failed) = pmp::solve_these(chain, &goal, &list, &opts);
        failures.extend(
            failed
                .iter()
                .map(|(st, e)| format!("psi_b {}: {st}: {e}", fmt_angle(w))),
        );
        for e in ok {
            if best.as_ref().is_none_or(|b| e.t_final < b.t_final) {
                best = Some(e);
            }
        }
    }
    let e = best.ok_or_else(|| {
        Error::NotCertified(format!(
            "{}: no certified extremal to phi_b = {phi}, psi_b = {}:\n  {}",
            s.path.display(),
            fmt_angle(psi),
            failures.join("\n  ")
        ))
    })?;
    extremal_plan(chain, e)
}

/// The plan of a certified extremal: its bang-bang schedule and its own samples, with
/// the switching functions.
fn extremal_plan(chain: &Chain<2>, e: Extremal) -> Result<Plan> {
    let samples = e
        .samples(chain)
        .into_iter()
        .map(|x| PlanSample {
            t: x.t,
            state: State {
                q: vec![x.x[0], x.x[2]],
                qd: vec![x.x[1], x.x[3]],
            },
            u: x.u.to_vec(),
            h: Some(x.h),
        })
        .collect();
    let ty = paper_type(&e.structure).map_or(String::new(), |t| format!("type {t}, "));
    Ok(Plan {
        label: format!("{ty}{}", e.structure),
        schedule: e.schedule(chain)?,
        t_final: e.t_final,
        goal: Some(State::rest(&[e.goal.phi_b, e.goal.psi_b])),
        samples,
        extremal: Some(e),
        solve_s: 0.0,
        phase: None,
        global: None,
        free: None,
        refinement: None,
        refinement_error: None,
        search_t: None,
        sampled_s: None,
    })
}

/// The plan of a torque schedule as it is: its motion predicted by the reference
/// integrator from `start`.
fn schedule_plan(
    chain: &Chain<2>,
    sched: Schedule,
    start: &State,
    goal: Option<State>,
    label: String,
) -> Result<Plan> {
    let r = sim::replay(
        &mut Reference::new(chain.clone()),
        &sched,
        start,
        PREDICTION_DT,
    )?;
    let samples = r
        .times
        .iter()
        .zip(&r.states)
        .map(|(&t, st)| PlanSample {
            t,
            state: st.clone(),
            u: sched.at(t.min(sched.duration() * (1.0 - 1e-15))).to_vec(),
            h: None,
        })
        .collect();
    Ok(Plan {
        label,
        t_final: sched.duration(),
        schedule: sched,
        goal,
        samples,
        extremal: None,
        solve_s: 0.0,
        phase: None,
        global: None,
        free: None,
        refinement: None,
        refinement_error: None,
        search_t: None,
        sampled_s: None,
    })
}

/// The direct transcription alone, seeded from the straight joint-space line to every
/// allowed winding (each timed by the phase plane) and from the scenario's path.
fn plan_optimal(
    s: &Scenario,
    chain: &Chain<2>,
    same_pose: bool,
    opts: &crate::plan::optimal::OptimalOptions,
) -> Result<Plan> {
    use crate::plan::direct::{State as S2, Trajectory};
    use crate::plan::optimal::{optimise, pmp_free_exact, Seed, Setting};
    use crate::plan::phase::{self, PhaseOptions};
    let ctx = s.path.display().to_string();
    let q = |st: &State| [st.q[0], st.q[1]];
    let (start, goal) = (q(&s.start), q(s.goal.as_ref().expect("validated")));
    let limits = chain.position_limits;
    let windings = crate::plan::global::goal_windings(goal, same_pose);
    let mut seeds = vec![];
    let mut timed = |label: String, path: &dyn crate::base::path::JointPath<2>, end: [f64; 2]| {
        let sol = phase::solve(chain, path, &PhaseOptions::default())
            .map_err(|e| Error::Other(format!("{ctx}: timing the seed {label}: {e}")))?;
        seeds.push(Seed {
            label: format!("{label}, T = {:.6} s", sol.t_final),
            goal: S2::rest(end),
            trajectory: Trajectory::from_phase(chain, path, &sol),
        });
        Ok::<(), Error>(())
    };
    for w in windings
        .iter()
        .filter(|g| (0..2).all(|i| g[i] >= limits[i][0] && g[i] <= limits[i][1]))
    {
        let line = crate::base::path::Line::new(start, *w)?;
        timed(
            format!("straight line to psi_b = {}", fmt_angle(w[1])),
            &line,
            *w,
        )?;
    }
    if let Some(pts) = &s.path_points {
        if s.path_is_bspline {
            timed(
                "the control points' B-spline".into(),
                &crate::base::path::BSpline::new(pts.clone())?,
                goal,
            )?;
        } else {
            timed(
                "the waypoints' spline".into(),
                &crate::base::path::CubicSpline::new(pts.clone(), &ctx)?,
                goal,
            )?;
        }
    }
    let radii = s.spec.radii();
    let setting = Setting {
        chain,
        radii: &radii,
        obstacles: s.obstacles(),
        margin: s.file.clearance_margin_m,
        start: S2::rest(start),
    };
    let o = optimise(
        &setting,
        &seeds,
        opts,
        &pmp_free_exact(chain, setting.start),
    )
    .map_err(|e| Error::Other(format!("{ctx}: optimal planner: {e}")))?;
    let mut p = refined_plan(chain, &s.start, o)?;
    p.label = format!("optimal, {}", p.label);
    Ok(p)
}

/// The plan of a refinement: the exact extremal where the minimum principle made it,
/// else its schedule as it is.
fn refined_plan(
    chain: &Chain<2>,
    start: &State,
    o: crate::plan::optimal::Optimal<2, Extremal>,
) -> Result<Plan> {
    let r = &o.report;
    let what = if r.exact {
        if r.contacts.is_empty() {
            "exact"
        } else {
            "exact with touches"
        }
    } else {
        "direct"
    };
    let mut p = match o.free {
        Some(e) => extremal_plan(chain, e)?,
        None => schedule_plan(
            chain,
            o.schedule,
            start,
            Some(State::rest(&o.goal.q)),
            String::new(),
        )?,
    };
    p.label = format!("{what} {}, {} contact(s)", r.structure, r.contacts.len());
    p.refinement = Some(o.report);
    Ok(p)
}

/// The smallest signed link-obstacle clearance over a plan's samples (m), exact capsule
/// geometry; infinite without obstacles.
fn samples_clearance(s: &Scenario, chain: &Chain<2>, samples: &[PlanSample]) -> f64 {
    let radii = s.spec.radii();
    samples
        .iter()
        .filter_map(|x| {
            arm_clearance(
                &chain.joint_positions(&[x.state.q[0], x.state.q[1]]),
                &radii,
                s.obstacles(),
            )
        })
        .fold(f64::INFINITY, f64::min)
}

/// Max excursion of any joint beyond its position limits over the states (rad, >= 0).
fn joint_limit_excursion<'a>(chain: &Chain<2>, states: impl Iterator<Item = &'a State>) -> f64 {
    let mut worst = 0.0f64;
    for st in states {
        for (j, q) in st.q.iter().enumerate() {
            let [lo, hi] = chain.position_limits[j];
            worst = worst.max(lo - q).max(q - hi);
        }
    }
    worst
}

/// Max over joints of max |u_j| - limit_j (N m): > 0 means a limit was exceeded.
fn torque_excess(limits: &[f64], max_abs: &[f64]) -> f64 {
    max_abs
        .iter()
        .zip(limits)
        .map(|(u, l)| u - l)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The KKT residual the `optimal` check allows (unscaled, s/rad and s per state unit):
/// measured <= 1.5e-11 on the suite's refined plans (IPOPT tol 1e-10); 1e-8 leaves a
/// factor of several hundred.
pub const KKT_LIMIT: f64 = 1e-8;
/// The constraint violation the `optimal` check allows (rad, rad/s, m): measured
/// <= 6e-13 on the suite's refined plans.
pub const VIOLATION_LIMIT: f64 = 1e-9;

/// `optimal`: the refinement converged to a KKT point of the transcription (residual and
/// violation within their limits, every clearance multiplier of the right sign); its
/// detail says whether the exact structure solve made the plan. A refinement that was
/// asked for and failed fails the check with its reason. Not reported where no
/// refinement was asked for.
fn optimal_check(p: &Plan) -> Option<Check> {
    if let Some(e) = &p.refinement_error {
        return Some(Check::flag(
            "optimal",
            false,
            format!(
                "not refined: {e}; the plan is the search's motion (T_search = {})",
                p.search_t.map_or("-".into(), |t| format!("{t:.6} s"))
            ),
        ));
    }
    let r = p.refinement.as_ref()?;
    let signs = &r.clearance_multipliers;
    let exact_ok = !r.exact
        || (r.exact_kkt_residual.is_none_or(|k| k <= KKT_LIMIT)
            && r.exact_max_violation.is_none_or(|v| v <= VIOLATION_LIMIT));
    let passed = r.kkt_residual <= KKT_LIMIT
        && r.max_violation <= VIOLATION_LIMIT
        && signs.wrong_sign == 0
        && exact_ok;
    let mut k = Check::flag(
        "optimal",
        passed,
        format!(
            "KKT residual {:.1e} (limit {KKT_LIMIT:.0e}), violation {:.1e} (limit \
             {VIOLATION_LIMIT:.0e}), {} clearance multiplier(s) of the wrong sign, on {} \
             intervals; structure {}, {} contact(s); exact: {}",
            r.kkt_residual,
            r.max_violation,
            signs.wrong_sign,
            r.intervals,
            r.structure,
            r.contacts.len(),
            if r.exact {
                format!("yes ({})", r.exact_note)
            } else {
                format!("no ({})", r.exact_note)
            }
        ),
    );
    k.value = r.kkt_residual;
    k.limit = KKT_LIMIT;
    Some(k)
}

/// The plan trial's checks.
pub fn plan_checks(s: &Scenario, p: &Plan) -> Result<Vec<Check>> {
    let chain = s.spec.chain::<2>()?;
    let x = &s.file.expect;
    let mut c = Vec::new();
    if let Some(e) = &p.extremal {
        let k = &e.certificate;
        c.push(Check::flag(
            "certificate",
            k.optimal,
            format!(
                "max |H| {:.1e}, switch residual {:.1e}, sign violations {}, terminal error {:.1e}: {}",
                k.hamiltonian_max_abs,
                k.switch_residual_max,
                k.sign_violations,
                k.terminal_error,
                if k.optimal { "certified extremal" } else { "NOT certified" }
            ),
        ));
    }
    if let Some(e) = &p.extremal {
        // The independent check: switching-time optimisation from the paper's printed
        // schedule, where the plan's goal is the paper's. Measured |dT| <= 7e-13 s.
        if let Some((g, sw, t)) = pmp::anchor(&e.structure).filter(|(g, ..)| *g == e.goal) {
            c.push(
                match crate::plan::switching::solve(
                    &chain,
                    &g,
                    &e.structure,
                    &sw,
                    t,
                    crate::plan::switching::DEFAULT_DT,
                ) {
                    Ok(b) => {
                        let mut k = Check::at_most(
                            "second_method",
                            (b.t_final - e.t_final).abs(),
                            1e-9,
                            "|T_shooting - T_switching-time| (s)",
                        );
                        k.detail += &format!(" (switching-time method T = {:.12} s)", b.t_final);
                        k
                    }
                    Err(err) => Check::flag(
                        "second_method",
                        false,
                        format!("switching-time method: {err}"),
                    ),
                },
            );
        }
    }
    let limits = s.spec.torque_limits();
    let mut max_abs = vec![0.0f64; limits.len()];
    for a in p.schedule.arcs() {
        for (m, u) in max_abs.iter_mut().zip(&a.u) {
            *m = m.max(u.abs());
        }
    }
    let excess = torque_excess(&limits, &max_abs);
    let mut t = Check::at_most("plan_torque", excess, TORQUE_TOL, "max |u| - limit (N m)");
    t.detail += &format!(" (max |u| {max_abs:?} against limits {limits:?} N m)");
    c.push(t);
    c.push(Check::at_most(
        "plan_joint_limits",
        joint_limit_excursion(&chain, p.samples.iter().map(|x| &x.state)),
        0.0,
        "max excursion beyond the joint limits (rad)",
    ));
    if !s.obstacles().is_empty() {
        let m = samples_clearance(s, &chain, &p.samples);
        c.push(Check::at_least(
            "plan_clearance",
            m,
            s.file.clearance_margin_m,
            "min signed clearance of the planned motion (m)",
        ));
    }
    if x.free_optimum_rel.is_some() || x.free_optimum_collides {
        match &p.free {
            None => c.push(Check::flag(
                "vs_free_optimum",
                false,
                "no certified bang-bang optimum between these states".into(),
            )),
            Some(f) => {
                if let Some(rel) = x.free_optimum_rel {
                    let r = (p.t_final - f.t_final) / f.t_final;
                    let mut k = Check::flag(
                        "vs_free_optimum",
                        // Never below the free optimum (to the phase plane's own 1e-6 s
                        // tolerance), at most `rel` above it.
                        r >= -1e-6 && r <= rel,
                        format!(
                            "(T - T_free) / T_free = {r:.3e}, allowed [-1e-6, {rel}] \
                             (T = {:.6} s, free optimum {} T = {:.6} s)",
                            p.t_final, f.label, f.t_final
                        ),
                    );
                    k.value = r;
                    k.limit = rel;
                    c.push(k);
                }
                if x.free_optimum_collides {
                    let m = samples_clearance(s, &chain, &f.samples);
                    let mut k = Check::flag(
                        "free_collides",
                        m < s.file.clearance_margin_m,
                        format!(
                            "the free optimum ({}, T = {:.6} s) comes within {m:.4} m of the \
                             obstacles (margin {} m)",
                            f.label, f.t_final, s.file.clearance_margin_m
                        ),
                    );
                    k.value = m;
                    k.limit = s.file.clearance_margin_m;
                    c.push(k);
                }
            }
        }
    }
    if let Some(k) = optimal_check(p) {
        c.push(k);
    }
    if let (Some(want), Some(tol)) = (x.t_s, x.t_tol_s) {
        let mut k = Check::at_most("T", (p.t_final - want).abs(), tol, "|T - expected T| (s)");
        k.detail += &format!(" (T = {:.10} s, expected {want} s)", p.t_final);
        c.push(k);
    }
    if let Some(most) = x.t_max_s {
        c.push(Check::at_most("T", p.t_final, most, "T (s)"));
    }
    if x.switches_u1_s.is_some() || x.switches_u2_s.is_some() {
        let tol = x.switch_tol_s.expect("validated");
        let got = p.extremal.as_ref().map(|e| e.switches.clone());
        match got {
            None => c.push(Check::flag(
                "switches",
                false,
                "the plan has no switch times".into(),
            )),
            Some(got) => {
                let mut worst = 0.0f64;
                let mut counts = Vec::new();
                for (i, want) in [&x.switches_u1_s, &x.switches_u2_s].into_iter().enumerate() {
                    if let Some(w) = want {
                        if w.len() != got[i].len() {
                            counts.push(format!(
                                "u{} has {} switches, expected {}",
                                i + 1,
                                got[i].len(),
                                w.len()
                            ));
                        } else {
                            for (a, b) in got[i].iter().zip(w) {
                                worst = worst.max((a - b).abs());
                            }
                        }
                    }
                }
                let mut k = if counts.is_empty() {
                    Check::at_most("switches", worst, tol, "max |switch - expected| (s)")
                } else {
                    Check::flag("switches", false, counts.join("; "))
                };
                k.detail += &format!(" (u1 {:.4?}, u2 {:.4?} s)", got[0], got[1]);
                c.push(k);
            }
        }
    }
    if let Some(want) = &x.paper_type {
        let got = p.extremal.as_ref().and_then(|e| paper_type(&e.structure));
        c.push(Check::flag(
            "type",
            got.as_deref() == Some(want.as_str()),
            format!(
                "plan is type {}, expected type {want}",
                got.as_deref().unwrap_or("(none)")
            ),
        ));
    }
    if let Some(want) = x.psi_b_rad {
        let got = p.goal.as_ref().map(|g| g.q[1]);
        c.push(Check::flag(
            "psi_b",
            got.is_some_and(|v| (v - want.0).abs() < 1e-9),
            format!(
                "plan ends at psi_b = {}, expected {}",
                got.map_or("(none)".into(), fmt_angle),
                fmt_angle(want.0)
            ),
        ));
    }
    if let (Some(tie), Some(st)) = (&x.tie, &s.tie_structure) {
        let g = s.goal.as_ref().expect("validated");
        let psi = tie.psi_b_rad.map_or(g.q[1], |a| a.0);
        let other = Goal::new(g.q[0], psi)
            .and_then(|goal| pmp::solve_structure(&chain, &goal, st, &Options::default()));
        c.push(match other {
            Ok(o) if o.certificate.optimal => {
                let mut k = Check::at_most(
                    "tie",
                    (p.t_final - o.t_final).abs(),
                    tie.tol_s,
                    "|T - T_other| (s)",
                );
                k.detail += &format!(
                    " (plan {} T = {:.9} s, {} to psi_b {} T = {:.9} s)",
                    p.label,
                    p.t_final,
                    st,
                    fmt_angle(psi),
                    o.t_final
                );
                k
            }
            Ok(_) => Check::flag(
                "tie",
                false,
                format!("{st} to psi_b {}: not certified", fmt_angle(psi)),
            ),
            Err(e) => Check::flag(
                "tie",
                false,
                format!("{st} to psi_b {}: {e}", fmt_angle(psi)),
            ),
        });
    }
    Ok(c)
}

/// One engine's replay of a plan.
pub fn replay(s: &Scenario, p: &Plan, engine: &str) -> Result<Replay> {
    let setup = EngineSetup::of(engine, s.file.engines.get(engine).expect("known engine"));
    let mut e = make_engine(s, engine, &setup)?;
    sim::replay(e.as_mut(), &p.schedule, &s.start, setup.dt)
}

/// An engine trial's checks; `reference` and `mujoco` are those engines' replays of the
/// same plan, where they ran.
pub fn engine_checks(
    s: &Scenario,
    p: &Plan,
    engine: &str,
    r: &Replay,
    reference: Option<&Replay>,
    mujoco: Option<&Replay>,
) -> Result<Vec<Check>> {
    let chain = s.spec.chain::<2>()?;
    let setup = EngineSetup::of(engine, s.file.engines.get(engine).expect("known engine"));
    let tol = s.file.tolerances.get(engine);
    let lim = |given: Option<f64>, check: &str| {
        given.unwrap_or_else(|| default_tolerance(engine, &setup, check, p.sampled_s))
    };
    let mut c = vec![Check::at_most(
        "final_vs_plan",
        r.final_state.max_abs_diff(p.predicted_final()),
        lim(tol.final_vs_plan, "final_vs_plan"),
        "max |x(T) - x_plan(T)|",
    )];
    if let Some(g) = &p.goal {
        c.push(Check::at_most(
            "final_vs_goal",
            r.final_state.max_abs_diff(g),
            lim(tol.final_vs_goal, "final_vs_goal"),
            "max |x(T) - goal|",
        ));
    }
    if let (Some(rf), true) = (reference, engine != "reference") {
        c.push(Check::at_most(
            "final_vs_reference",
            r.final_state.max_abs_diff(&rf.final_state),
            lim(tol.final_vs_reference, "final_vs_reference"),
            "max |x(T) - x_reference(T)|",
        ));
    }
    if let (Some(mj), true) = (mujoco, engine == "rapier") {
        c.push(Check::at_most(
            "final_vs_mujoco",
            r.final_state.max_abs_diff(&mj.final_state),
            lim(tol.final_vs_mujoco, "final_vs_mujoco"),
            "max |x(T) - x_mujoco(T)|",
        ));
    }
    let limits = s.spec.torque_limits();
    // The replay's own max |u| as applied, over every step.
    let max_abs = &r.max_abs_torque;
    let excess = torque_excess(&limits, max_abs);
    let mut t = Check::at_most(
        "torque",
        excess,
        TORQUE_TOL,
        "max |u applied| - limit (N m)",
    );
    t.detail += &format!(" (max |u| {max_abs:.4?} against limits {limits:?} N m)");
    c.push(t);
    c.push(Check::at_most(
        "joint_limits",
        joint_limit_excursion(&chain, r.states.iter()),
        0.0,
        "max excursion beyond the joint limits (rad)",
    ));
    if let Some(m) = r.min_clearance {
        c.push(Check::at_least(
            "clearance",
            m,
            s.file.clearance_margin_m,
            "min signed clearance (m)",
        ));
    }
    Ok(c)
}

/// Turns off the engines this build lacks (their trials are then not run).
pub fn disable_unbuilt(s: &mut Scenario) {
    if !sim::built("mujoco") {
        s.file.engines.mujoco.enabled = false;
    }
}

/// The verdict of one trial: pass when exactly the expected checks failed.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    pub scenario: String,
    pub trial: String,
    pub checks: Vec<Check>,
    pub passed: bool,
    /// Why it failed: each unexpected failure and each expected failure that passed.
    pub problems: Vec<String>,
}

/// The checks that must fail in `trial`.
pub fn expected_failures(s: &Scenario, trial: &str) -> BTreeSet<String> {
    s.file
        .expect
        .must_fail
        .iter()
        .filter(|m| match &m.trials {
            Some(t) => t.iter().any(|x| x == trial),
            None if m.check == "plan" => true,
            None => {
                let plan_check = CHECKS.iter().position(|c| *c == m.check)
                    < CHECKS.iter().position(|c| *c == "replay");
                (trial == "plan") == plan_check
            }
        })
        .map(|m| m.check.clone())
        .collect()
}

/// The reasons the scenario gives for `check` failing in `trial`.
fn reasons(s: &Scenario, trial: &str, check: &str) -> Vec<String> {
    s.file
        .expect
        .must_fail
        .iter()
        .filter(|m| {
            m.check == check
                && m.trials
                    .as_ref()
                    .is_none_or(|t| t.iter().any(|x| x == trial))
        })
        .filter_map(|m| m.reason.clone())
        .collect()
}

fn verdict(s: &Scenario, trial: &str, checks: Vec<Check>) -> Trial {
    let want = expected_failures(s, trial);
    let mut problems = Vec::new();
    for k in &checks {
        match (k.passed, want.contains(k.name)) {
            (false, false) => problems.push(format!("check `{}` failed: {}", k.name, k.detail)),
            (true, true) => problems.push(format!(
                "check `{}` was expected to fail but passed: {}",
                k.name, k.detail
            )),
            (false, true) => {
                for r in reasons(s, trial, k.name) {
                    if !k.detail.contains(&r) {
                        problems.push(format!(
                            "check `{}` failed, but not for the expected reason `{r}`: {}",
                            k.name, k.detail
                        ));
                    }
                }
            }
            _ => {}
        }
    }
    let partner_off = |w: &str| match w {
        "final_vs_mujoco" => !s.file.engines.mujoco.enabled,
        "final_vs_reference" => !s.file.engines.reference.enabled,
        _ => false,
    };
    for w in &want {
        if !checks.iter().any(|k| k.name == w) && !partner_off(w) {
            problems.push(format!("check `{w}` was expected to fail but did not run"));
        }
    }
    Trial {
        scenario: s.name().to_string(),
        trial: trial.to_string(),
        passed: problems.is_empty(),
        checks,
        problems,
    }
}

type Shared<T> = OnceLock<std::result::Result<T, String>>;

/// A scenario's plan and replays, each computed once on first use (thread-safe).
pub struct Run<'a> {
    pub scenario: &'a Scenario,
    plan: Shared<Plan>,
    replays: [Shared<Replay>; 3],
}

impl<'a> Run<'a> {
    pub fn new(scenario: &'a Scenario) -> Self {
        Run {
            scenario,
            plan: OnceLock::new(),
            replays: Default::default(),
        }
    }
    /// A run whose plan is already made (e.g. with a progress bar).
    pub fn with_plan(scenario: &'a Scenario, plan: Result<Plan>) -> Self {
        let run = Run::new(scenario);
        let _ = run.plan.set(plan.map_err(|e| e.to_string()));
        run
    }
    pub fn plan(&self) -> std::result::Result<&Plan, String> {
        self.plan
            .get_or_init(|| plan(self.scenario).map_err(|e| e.to_string()))
            .as_ref()
            .map_err(Clone::clone)
    }
    /// The engine's replay, if that engine is enabled in the scenario.
    pub fn replay(&self, engine: &str) -> Option<std::result::Result<&Replay, String>> {
        let k = crate::scenario::ENGINES.iter().position(|e| *e == engine)?;
        if !self.scenario.file.engines.get(engine)?.enabled {
            return None;
        }
        Some(
            self.replays[k]
                .get_or_init(|| {
                    let p = self.plan().map_err(|e| format!("no plan: {e}"))?;
                    replay(self.scenario, p, engine).map_err(|e| e.to_string())
                })
                .as_ref()
                .map_err(Clone::clone),
        )
    }
    /// Runs and judges one trial ("plan" or an engine).
    pub fn trial(&self, trial: &str) -> Trial {
        let s = self.scenario;
        let checks = match self.plan() {
            Err(e) => vec![Check::flag("plan", false, e)],
            Ok(p) if trial == "plan" => {
                let mut c = vec![Check::flag("plan", true, p.label.clone())];
                match plan_checks(s, p) {
                    Ok(v) => c.extend(v),
                    Err(e) => c.push(Check::flag("plan", false, e.to_string())),
                }
                c
            }
            Ok(p) => match self.replay(trial) {
                None => vec![Check::flag(
                    "replay",
                    false,
                    format!("engine {trial} is not enabled"),
                )],
                Some(Err(e)) => vec![Check::flag("replay", false, e)],
                Some(Ok(r)) => {
                    let other = |e: &str| self.replay(e).and_then(|x| x.ok());
                    let mut c = vec![Check::flag(
                        "replay",
                        true,
                        format!("{} steps in {:.3} s", r.steps, r.wall_s),
                    )];
                    match engine_checks(s, p, trial, r, other("reference"), other("mujoco")) {
                        Ok(v) => c.extend(v),
                        Err(e) => c.push(Check::flag("replay", false, e.to_string())),
                    }
                    c
                }
            },
        };
        verdict(s, trial, checks)
    }
}
