//! What a planner hands on: the torque schedule, the motion it predicts, and what the
//! planner knows about it ([`Planned`], one variant per planner).

use crate::base::dynamics::Dynamics;
use crate::base::model::{to_array, Chain, State};
use crate::base::ode::rk4_second_order;
use crate::base::path::JointPath;
use crate::base::schedule::Schedule;
use crate::error::Result;
use crate::plan::common::structure::paper_type;
use crate::plan::direct::optimal::{Optimal, Refinement};
use crate::plan::global::GlobalPlan;
use crate::plan::indirect::extremal::Extremal;
use crate::plan::path::PhaseSolution;

pub use crate::plan::common::PREDICTION_DT;

/// One sample of the plan's own predicted motion.
#[derive(Clone, Debug)]
pub struct PlanSample {
    pub t: f64,
    pub state: State,
    pub u: Vec<f64>,
    /// Switching functions h1..hn (certified bang-bang plans, 1/(N m)).
    pub h: Option<Vec<f64>>,
}

/// What each planner knows about its plan.
#[derive(Clone, Debug)]
pub enum Planned {
    /// A certified bang-bang extremal of the minimum principle.
    BangBang { extremal: Box<Extremal> },
    /// A schedule file, replayed as given.
    Schedule,
    /// The phase-plane solution along the scenario's path.
    Path { phase: Box<PhaseSolution> },
    /// The global search, and its refinement.
    Global(Box<GlobalOutcome>),
    /// The direct transcription alone.
    Optimal {
        refinement: Box<Refinement>,
        /// The 2-link arm's exact extremal, shot by the minimum principle, where it made
        /// the plan.
        extremal: Option<Box<Extremal>>,
        /// Any other chain's exact bang-bang extremal, its costates fitted from the
        /// adjoint, where it made the plan.
        adjoint: Option<Box<crate::plan::indirect::extremal::Extremal>>,
        /// The grid search's fastest path, where it seeded the transcription (the global
        /// search of an arm other than the 2-link one).
        lattice: Option<Box<crate::plan::search::lattice::LatticePath>>,
    },
}

/// What the global search found and what became of its refinement.
#[derive(Clone, Debug)]
pub struct GlobalOutcome {
    /// The search: candidates, statistics, the grid, the B-spline motion.
    pub search: GlobalPlan,
    /// The refinement's report where it made the plan; `Err`: why it failed and the
    /// B-spline motion is the plan; `None`: no refinement was asked for.
    pub refinement: Option<std::result::Result<Refinement, std::sync::Arc<crate::error::Error>>>,
    /// The exact extremal, where the minimum principle made the refined plan.
    pub extremal: Option<Extremal>,
    /// The certified bang-bang optimum between the same states, obstacles ignored.
    pub free: Option<Plan>,
}

/// Independent answers that checks compare the plan with, solved in the plan stage.
#[derive(Clone, Debug, Default)]
pub struct Evidence {
    /// The switching-time method's T (s), where the plan's goal is the paper's; `Err`:
    /// its error, the kind kept.
    pub second_method: Option<std::result::Result<f64, std::sync::Arc<crate::error::Error>>>,
    /// The tie's other extremal: (T in s, its description), or why it was not found: a
    /// bare [`Error::NotCertified`](crate::error::Error::NotCertified) holding the
    /// description where it was found but not certified, else the solve's error within
    /// the description.
    pub tie: Option<std::result::Result<(f64, String), std::sync::Arc<crate::error::Error>>>,
}

/// A plan: the schedule the engines replay, its predicted motion, and its planner's
/// knowledge.
#[derive(Clone, Debug)]
pub struct Plan {
    pub label: String,
    pub schedule: Schedule,
    pub t_final: f64,
    /// The goal the plan ends at (for `same_pose`, the winding that won).
    pub goal: Option<State>,
    pub samples: Vec<PlanSample>,
    pub solve_s: f64,
    /// Arc length of torques sampled from a continuous profile (s): path plans and
    /// unrefined global plans; the default final-state tolerances allow for it.
    pub sampled_s: Option<f64>,
    /// The final state by an integrator independent of the reference engine's
    /// ([`predict_final`]), where the samples are the reference's own RK4 (plans of a
    /// schedule as it is): the state the engines' `final_vs_plan` compares with.
    pub independent_final: Option<State>,
    pub planned: Planned,
    pub evidence: Evidence,
}

impl Plan {
    /// The plan's predicted final state: the independent integrator's where the samples
    /// are the reference's own RK4, else the last sample's.
    pub fn predicted_final(&self) -> &State {
        self.independent_final
            .as_ref()
            .unwrap_or_else(|| &self.samples.last().expect("a plan has samples").state)
    }
    /// The certified extremal behind a bang-bang plan, refined plans included.
    pub fn extremal(&self) -> Option<&Extremal> {
        match &self.planned {
            Planned::BangBang { extremal } => Some(extremal),
            Planned::Global(g) => g.extremal.as_ref(),
            Planned::Optimal { extremal, .. } => extremal.as_deref(),
            _ => None,
        }
    }
    /// The minimum principle's certificate of the plan: the 2-link extremal's, or any
    /// chain's from the adjoint.
    pub fn certificate(&self) -> Option<&crate::plan::indirect::extremal::Certificate> {
        match &self.planned {
            Planned::Optimal {
                adjoint: Some(a), ..
            } => Some(&a.certificate),
            _ => self.extremal().map(|e| &e.certificate),
        }
    }
    /// Any chain's certified extremal (costates from the adjoint).
    pub fn adjoint(&self) -> Option<&crate::plan::indirect::extremal::Extremal> {
        match &self.planned {
            Planned::Optimal { adjoint, .. } => adjoint.as_deref(),
            _ => None,
        }
    }
    /// The grid search's fastest path of a global search of any arm.
    pub fn lattice(&self) -> Option<&crate::plan::search::lattice::LatticePath> {
        match &self.planned {
            Planned::Optimal { lattice, .. } => lattice.as_deref(),
            _ => None,
        }
    }
    /// A path plan's phase plane.
    pub fn phase(&self) -> Option<&PhaseSolution> {
        match &self.planned {
            Planned::Path { phase } => Some(phase),
            _ => None,
        }
    }
    pub fn global(&self) -> Option<&GlobalOutcome> {
        match &self.planned {
            Planned::Global(g) => Some(g),
            _ => None,
        }
    }
    /// A global plan's free optimum.
    pub fn free(&self) -> Option<&Plan> {
        self.global().and_then(|g| g.free.as_ref())
    }
    /// The refinement's report, where one made the plan.
    pub fn refinement(&self) -> Option<&Refinement> {
        match &self.planned {
            Planned::Global(g) => g.refinement.as_ref().and_then(|r| r.as_ref().ok()),
            Planned::Optimal { refinement, .. } => Some(refinement),
            _ => None,
        }
    }
    /// Why a refinement that was asked for failed.
    pub fn refinement_error(&self) -> Option<&crate::error::Error> {
        self.global()
            .and_then(|g| g.refinement.as_ref())
            .and_then(|r| r.as_ref().err())
            .map(|e| &**e)
    }
    /// A global plan's search: T of its B-spline motion (s).
    pub fn search_t(&self) -> Option<f64> {
        self.global().map(|g| g.search.solution.t_final)
    }

    fn new(
        label: String,
        schedule: Schedule,
        goal: Option<State>,
        samples: Vec<PlanSample>,
        planned: Planned,
    ) -> Plan {
        Plan {
            label,
            t_final: schedule.duration(),
            schedule,
            goal,
            samples,
            solve_s: 0.0,
            sampled_s: None,
            independent_final: None,
            planned,
            evidence: Evidence::default(),
        }
    }
}

/// The plan of a certified extremal: its bang-bang schedule and its own samples, with
/// the switching functions.
pub fn extremal_plan(chain: &Chain<2>, e: Extremal) -> Result<Plan> {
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
            h: Some(x.h.to_vec()),
        })
        .collect();
    let ty = paper_type(&e.structure).map_or(String::new(), |t| format!("type {t}, "));
    let mut p = Plan::new(
        format!("{ty}{}", e.structure),
        e.schedule(chain)?,
        Some(State::at_rest(&[e.rest_goal().phi_b, e.rest_goal().psi_b])),
        samples,
        Planned::Schedule,
    );
    p.t_final = e.t_final;
    p.planned = Planned::BangBang {
        extremal: Box::new(e),
    };
    Ok(p)
}

/// The motion of a schedule from `start`, predicted by the model's RK4 with steps of at
/// most [`PREDICTION_DT`] cut at every arc (the reference engine's own integration).
pub fn predict<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: &State,
) -> Vec<PlanSample> {
    let (mut q, mut qd): ([f64; N], [f64; N]) = (to_array(&start.q), to_array(&start.qd));
    let sample = |t: f64, q: &[f64; N], qd: &[f64; N]| PlanSample {
        t,
        state: State {
            q: q.to_vec(),
            qd: qd.to_vec(),
        },
        u: sched.at(t.min(sched.duration() * (1.0 - 1e-15))).to_vec(),
        h: None,
    };
    let mut out = vec![sample(0.0, &q, &qd)];
    for (arc, h, t) in sched.steps(PREDICTION_DT) {
        let u: [f64; N] = to_array(&sched.arcs()[arc].u);
        (q, qd) = rk4_second_order(&q, &qd, h, |q, qd| chain.accel(q, qd, &u));
        out.push(sample(t, &q, &qd));
    }
    out
}

/// The plan of a torque schedule as it is, its motion predicted from `start`: samples by
/// [`predict`], the final state by [`predict_final`], so that the reference engine (the
/// same RK4 as [`predict`]) is not compared with itself.
pub fn schedule_plan<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: Schedule,
    start: &State,
    goal: Option<State>,
    label: String,
) -> Plan {
    let samples = predict(chain, &sched, start);
    let end = predict_final(chain, &sched, start);
    let mut p = Plan::new(label, sched, goal, samples, Planned::Schedule);
    p.independent_final = Some(end);
    p
}

/// The largest step of [`predict_final`]'s first pass (s).
pub const FINAL_DT: f64 = 1e-3;

/// How far [`predict_final`]'s last two passes may differ (rad, rad/s): RK6's error
/// falls 2^6 = 64 x per halving, so the finer pass is then within about 1e-12 of the
/// exact final state.
pub const FINAL_AGREEMENT: f64 = 63e-12;

/// The final state of a schedule from `start` by Butcher's 6th-order Runge-Kutta method
/// (another integrator than the reference engine's RK4, at other steps), steps cut at
/// every arc: from steps of at most [`FINAL_DT`], halved until two successive passes
/// agree to [`FINAL_AGREEMENT`] (at most 10 halvings, i.e. 1e-6 s; the finest pass is
/// returned).
pub fn predict_final<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: &State,
) -> State {
    let pass = |dt: f64| {
        let (mut q, mut qd): ([f64; N], [f64; N]) = (to_array(&start.q), to_array(&start.qd));
        for (arc, h, _) in sched.steps(dt) {
            let u: [f64; N] = to_array(&sched.arcs()[arc].u);
            (q, qd) = rk6_second_order(&q, &qd, h, |q, qd| chain.accel(q, qd, &u));
        }
        State {
            q: q.to_vec(),
            qd: qd.to_vec(),
        }
    };
    let mut dt = FINAL_DT;
    let mut coarse = pass(dt);
    for _ in 0..10 {
        dt *= 0.5;
        let fine = pass(dt);
        // Positions and rates alike; a non-finite state never reads as agreeing.
        let d: Vec<f64> = (fine.interleaved().iter().zip(coarse.interleaved()))
            .map(|(a, b)| a - b)
            .collect();
        let apart = crate::base::ode::max_abs(&d);
        coarse = fine;
        if apart <= FINAL_AGREEMENT {
            break;
        }
    }
    coarse
}

/// One step of Butcher's 7-stage, 6th-order Runge-Kutta method (1964; the tableau of
/// [`crate::base::ode::rk6`]) for q'' = a(q, q').
fn rk6_second_order<const N: usize>(
    q: &[f64; N],
    qd: &[f64; N],
    h: f64,
    a: impl Fn(&[f64; N], &[f64; N]) -> [f64; N],
) -> ([f64; N], [f64; N]) {
    const A: [&[f64]; 7] = [
        &[],
        &[1.0 / 3.0],
        &[0.0, 2.0 / 3.0],
        &[1.0 / 12.0, 1.0 / 3.0, -1.0 / 12.0],
        &[-1.0 / 16.0, 9.0 / 8.0, -3.0 / 16.0, -3.0 / 8.0],
        &[0.0, 9.0 / 8.0, -3.0 / 8.0, -3.0 / 4.0, 0.5],
        &[
            9.0 / 44.0,
            -9.0 / 11.0,
            63.0 / 44.0,
            18.0 / 11.0,
            0.0,
            -16.0 / 11.0,
        ],
    ];
    const B: [f64; 7] = [
        11.0 / 120.0,
        0.0,
        27.0 / 40.0,
        27.0 / 40.0,
        -4.0 / 15.0,
        -4.0 / 15.0,
        11.0 / 120.0,
    ];
    // Stage i: its rates (the derivative of q) and its accelerations.
    let mut kq = [[0.0; N]; 7];
    let mut kv = [[0.0; N]; 7];
    for i in 0..7 {
        let (mut qi, mut vi) = (*q, *qd);
        for (j, &aij) in A[i].iter().enumerate() {
            for d in 0..N {
                qi[d] += h * aij * kq[j][d];
                vi[d] += h * aij * kv[j][d];
            }
        }
        kq[i] = vi;
        kv[i] = a(&qi, &vi);
    }
    let (mut qn, mut vn) = (*q, *qd);
    for i in 0..7 {
        for d in 0..N {
            qn[d] += h * B[i] * kq[i][d];
            vn[d] += h * B[i] * kv[i][d];
        }
    }
    (qn, vn)
}

/// A plan from a phase-plane solution on `path`: its bounds, its torques as a schedule of
/// arcs of `resolution` (s), and its samples.
pub fn path_plan<const N: usize>(
    chain: &impl Dynamics<N>,
    path: &dyn JointPath<N>,
    mut sol: PhaseSolution,
    resolution: f64,
    goal: Option<State>,
) -> Result<Plan> {
    sol.bounds = crate::plan::path::lower_bounds(chain, path, &sol);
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
    let mut p = Plan::new(
        format!("path, {} switch points", sol.switch_points.len()),
        schedule,
        goal,
        samples,
        Planned::Schedule,
    );
    p.t_final = sol.t_final;
    p.sampled_s = Some(resolution);
    p.planned = Planned::Path {
        phase: Box::new(sol),
    };
    Ok(p)
}

/// The plan of a refinement, its report and its extremal: the exact extremal's plan
/// where the minimum principle made it, else its schedule as it is. The caller sets
/// [`Plan::planned`].
pub fn refined_plan(
    chain: &Chain<2>,
    start: &State,
    o: Optimal<2>,
) -> Result<(Plan, Refinement, Option<Extremal>)> {
    let r = o.report;
    let what = match (r.exact, r.contacts.is_empty()) {
        (true, true) => "exact",
        (true, false) => "exact with touches",
        _ => "direct",
    };
    let mut p = match o.free {
        Some(e) => extremal_plan(chain, e)?,
        None => schedule_plan(
            chain,
            o.schedule,
            start,
            Some(State::at_rest(&o.goal.q)),
            String::new(),
        ),
    };
    let extremal = match std::mem::replace(&mut p.planned, Planned::Schedule) {
        Planned::BangBang { extremal } => Some(*extremal),
        _ => None,
    };
    p.label = format!("{what} {}, {} contact(s)", r.structure, r.contacts.len());
    Ok((p, r, extremal))
}
