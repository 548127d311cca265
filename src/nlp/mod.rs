//! Nonlinear programs solved by IPOPT: the [`Nlp`] trait a problem implements, the
//! solver's settings, and [`solve`], which returns the solution with its own measure of
//! optimality (the KKT residual computed from IPOPT's multipliers, unscaled) or a typed
//! error that carries IPOPT's status name.
//!
//! IPOPT's conventions hold throughout: minimise f(x) subject to g_L <= g(x) <= g_U and
//! x_L <= x <= x_U; the Lagrangian is f + lambda^T g, so at a solution
//! grad f + J^T lambda - z_L + z_U = 0 with z_L, z_U >= 0, and a constraint active at its
//! lower bound has lambda <= 0. Bounds of +-1e19 or beyond are infinite.

pub mod ipopt_ffi;

/// IPOPT's return status; it lives beside [`Error`], which carries it, at the bottom layer.
pub use crate::error::IpoptStatus;

use crate::error::{Error, Result};
use ipopt_ffi::{OptionValue, RunError};
use serde::Serialize;

/// Variable and constraint bounds.
#[derive(Clone, Debug, Default)]
pub struct Bounds {
    pub x_lower: Vec<f64>,
    pub x_upper: Vec<f64>,
    pub g_lower: Vec<f64>,
    pub g_upper: Vec<f64>,
}

/// A nonlinear program with a sparse constraint Jacobian and, optionally, the exact
/// Hessian of its Lagrangian (else IPOPT's limited-memory quasi-Newton approximation).
pub trait Nlp {
    /// Number of variables.
    fn n(&self) -> usize;
    /// Number of constraints.
    fn m(&self) -> usize;
    fn bounds(&self) -> Bounds;
    fn objective(&mut self, x: &[f64]) -> f64;
    fn gradient(&mut self, x: &[f64], grad: &mut [f64]);
    fn constraints(&mut self, x: &[f64], g: &mut [f64]);
    /// (row, column) of every structurally nonzero Jacobian entry, in a fixed order.
    fn jacobian_structure(&self) -> Vec<(usize, usize)>;
    /// The Jacobian's values in the order of [`Nlp::jacobian_structure`].
    fn jacobian_values(&mut self, x: &[f64], values: &mut [f64]);
    /// (row, column), row >= column, of the Lagrangian Hessian's lower triangle; `None`:
    /// use the limited-memory approximation.
    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        None
    }
    /// sigma * Hess f + sum lambda_i Hess g_i in the order of [`Nlp::hessian_structure`].
    fn hessian_values(&mut self, _x: &[f64], _sigma: f64, _lambda: &[f64], _values: &mut [f64]) {}
}

/// Solver settings (IPOPT options of the same names).
#[derive(Clone, Debug)]
pub struct SolverOptions {
    /// IPOPT's (scaled) convergence tolerance `tol`.
    pub tol: f64,
    /// Absolute constraint violation allowed at convergence, `constr_viol_tol`.
    pub constraint_tol: f64,
    /// The solve's budget: IPOPT's `max_iter`. A plan is a function of its inputs, so
    /// every budget that can change a plan counts iterations, never seconds.
    pub max_iterations: usize,
    /// The initial barrier parameter `mu_init` (small for a start close to the solution).
    pub mu_init: f64,
    /// A safety net, not a budget (s of wall clock from the solve's start): a solve still
    /// running then ends with [`Error::TimeLimit`], which the planners pass on instead of
    /// trying something else, so the guard can end a plan but never change it. IPOPT's
    /// own `max_cpu_time` is not used: Ipopt 3.11 counts the CPU time of the whole process
    /// (`getrusage`), summed over every thread, so its limit shrank with the work running
    /// beside a solve.
    pub time_guard_s: f64,
    /// A start close to the solution (warm): the initial point is moved less far from
    /// its bounds (`bound_push`, `bound_frac` 1e-8 instead of 1e-2) and the barrier
    /// parameter falls monotonically from `mu_init` (else IPOPT's adaptive rule).
    pub warm: bool,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            tol: 1e-10,
            constraint_tol: 1e-10,
            max_iterations: 500,
            mu_init: 1e-1,
            // The slowest whole refining plan of the suite, arm3_global_discs at 8
            // threads on the 2-core VM, took 64 s, waits for the lock included: ten
            // times that for one solve.
            time_guard_s: 600.0,
            warm: false,
        }
    }
}

/// A converged solution and the evidence of its optimality.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Solution {
    #[serde(skip)]
    pub x: Vec<f64>,
    /// Constraint values at x.
    #[serde(skip)]
    pub g: Vec<f64>,
    pub objective: f64,
    /// Constraint multipliers (lambda) and bound multipliers (z_L, z_U >= 0).
    #[serde(skip)]
    pub mult_g: Vec<f64>,
    #[serde(skip)]
    pub mult_x_lower: Vec<f64>,
    #[serde(skip)]
    pub mult_x_upper: Vec<f64>,
    pub iterations: usize,
    /// max |grad f + J^T lambda - z_L + z_U| over the free variables (unscaled).
    pub stationarity: f64,
    /// Largest complementarity product: multiplier times distance to its bound.
    pub complementarity: f64,
    /// max(stationarity, complementarity).
    pub kkt_residual: f64,
    /// Largest violation of a constraint or variable bound (in their own units).
    pub max_violation: f64,
    /// Multipliers with the wrong sign for the bound they belong to, beyond 1e-8 of the
    /// largest multiplier (should be 0).
    pub sign_violations: usize,
    /// IPOPT's final scaled infeasibilities (its own measure).
    pub ipopt_inf_pr: f64,
    pub ipopt_inf_du: f64,
}

/// IPOPT treats bounds at or beyond this magnitude as infinite.
const INF: f64 = 1e19;

/// Solves `nlp` from `x0`. Any IPOPT status but `Solve_Succeeded` is
/// [`Error::Solver`] with the status name; the safety net is [`Error::TimeLimit`].
pub fn solve(nlp: &mut (dyn Nlp + Send), x0: &[f64], opts: &SolverOptions) -> Result<Solution> {
    let push = if opts.warm { 1e-8 } else { 1e-2 };
    let options = [
        ("bound_push", OptionValue::Num(push)),
        ("bound_frac", OptionValue::Num(push)),
        ("tol", OptionValue::Num(opts.tol)),
        ("constr_viol_tol", OptionValue::Num(opts.constraint_tol)),
        ("max_iter", OptionValue::Int(opts.max_iterations as i32)),
        ("mu_init", OptionValue::Num(opts.mu_init)),
        (
            "mu_strategy",
            OptionValue::Str(if opts.warm { "monotone" } else { "adaptive" }.into()),
        ),
        ("linear_solver", OptionValue::Str("mumps".into())),
        // Bounds are honoured exactly: torques stay within their limits.
        ("bound_relax_factor", OptionValue::Num(0.0)),
        ("honor_original_bounds", OptionValue::Str("yes".into())),
    ];
    let guard = std::time::Duration::from_secs_f64(opts.time_guard_s.clamp(0.0, 1e9));
    let raw = ipopt_ffi::run(nlp, x0, &options, guard).map_err(|e| match e {
        RunError::Create(m) => Error::Solver {
            status: IpoptStatus::InvalidProblemDefinition,
            iterations: 0,
            message: m,
        },
        RunError::Option(m) => Error::Solver {
            status: IpoptStatus::InvalidOption,
            iterations: 0,
            message: m,
        },
        RunError::Panic(m) => Error::Solver {
            status: IpoptStatus::UserRequestedStop,
            iterations: 0,
            message: format!("a callback panicked: {m}"),
        },
        RunError::TimeLimit {
            iterations,
            seconds,
        } => Error::TimeLimit(format!(
            "IPOPT stopped by the {:.0} s safety net after {iterations} iterations ({seconds:.1} s)",
            opts.time_guard_s
        )),
    })?;
    if !raw.status.succeeded() {
        return Err(Error::Solver {
            status: raw.status,
            iterations: raw.iterations,
            message: format!(
                "after {} iterations (IPOPT's scaled infeasibilities: primal {:.1e}, dual {:.1e})",
                raw.iterations, raw.inf_pr, raw.inf_du
            ),
        });
    }
    Ok(evidence(nlp, raw))
}

/// The KKT residual, the violation and the multiplier signs at IPOPT's answer.
fn evidence(nlp: &mut dyn Nlp, raw: ipopt_ffi::RawSolution) -> Solution {
    let b = nlp.bounds();
    let n = nlp.n();
    let mut grad = vec![0.0; n];
    nlp.gradient(&raw.x, &mut grad);
    let mut g = vec![0.0; nlp.m()];
    nlp.constraints(&raw.x, &mut g);
    let structure = nlp.jacobian_structure();
    let mut jac = vec![0.0; structure.len()];
    nlp.jacobian_values(&raw.x, &mut jac);
    let mut r = grad;
    for (k, &(i, j)) in structure.iter().enumerate() {
        r[j] += jac[k] * raw.mult_g[i];
    }
    let mut stationarity = 0.0f64;
    let mut complementarity = 0.0f64;
    let mut violation = 0.0f64;
    let mut sign_violations = 0;
    let scale = raw
        .mult_g
        .iter()
        .chain(&raw.mult_x_lower)
        .chain(&raw.mult_x_upper)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1.0);
    for j in 0..n {
        let (lo, hi) = (b.x_lower[j], b.x_upper[j]);
        violation = violation.max(lo - raw.x[j]).max(raw.x[j] - hi);
        if lo == hi {
            continue; // a fixed variable: its bound multiplier is free
        }
        let (zl, zu) = (raw.mult_x_lower[j], raw.mult_x_upper[j]);
        stationarity = stationarity.max((r[j] - zl + zu).abs());
        if lo > -INF {
            complementarity = complementarity.max((zl * (raw.x[j] - lo)).abs());
        }
        if hi < INF {
            complementarity = complementarity.max((zu * (hi - raw.x[j])).abs());
        }
        sign_violations += (zl < -1e-8 * scale) as usize + (zu < -1e-8 * scale) as usize;
    }
    for i in 0..g.len() {
        let (lo, hi, l) = (b.g_lower[i], b.g_upper[i], raw.mult_g[i]);
        violation = violation.max(lo - g[i]).max(g[i] - hi);
        if lo == hi {
            continue; // an equality: lambda of either sign
        }
        let mut c = f64::INFINITY;
        if lo > -INF {
            c = c.min((g[i] - lo).abs());
        }
        if hi < INF {
            c = c.min((hi - g[i]).abs());
        }
        if c.is_finite() {
            complementarity = complementarity.max((l * c).abs());
        }
        // Only a lower bound: lambda <= 0; only an upper bound: lambda >= 0.
        let wrong = (hi >= INF && l > 1e-8 * scale) || (lo <= -INF && l < -1e-8 * scale);
        sign_violations += wrong as usize;
    }
    Solution {
        objective: raw.objective,
        iterations: raw.iterations,
        stationarity,
        complementarity,
        kkt_residual: stationarity.max(complementarity),
        max_violation: violation.max(0.0),
        sign_violations,
        ipopt_inf_pr: raw.inf_pr,
        ipopt_inf_du: raw.inf_du,
        x: raw.x,
        g,
        mult_g: raw.mult_g,
        mult_x_lower: raw.mult_x_lower,
        mult_x_upper: raw.mult_x_upper,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hock-Schittkowski problem 71, IPOPT's own example, with its exact Hessian.
    pub(crate) struct Hs071 {
        pub exact_hessian: bool,
    }

    impl Nlp for Hs071 {
        fn n(&self) -> usize {
            4
        }
        fn m(&self) -> usize {
            2
        }
        fn bounds(&self) -> Bounds {
            Bounds {
                x_lower: vec![1.0; 4],
                x_upper: vec![5.0; 4],
                g_lower: vec![25.0, 40.0],
                g_upper: vec![2e19, 40.0],
            }
        }
        fn objective(&mut self, x: &[f64]) -> f64 {
            x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]
        }
        fn gradient(&mut self, x: &[f64], g: &mut [f64]) {
            g[0] = x[0] * x[3] + x[3] * (x[0] + x[1] + x[2]);
            g[1] = x[0] * x[3];
            g[2] = x[0] * x[3] + 1.0;
            g[3] = x[0] * (x[0] + x[1] + x[2]);
        }
        fn constraints(&mut self, x: &[f64], g: &mut [f64]) {
            g[0] = x[0] * x[1] * x[2] * x[3];
            g[1] = x.iter().map(|v| v * v).sum();
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            (0..2).flat_map(|i| (0..4).map(move |j| (i, j))).collect()
        }
        fn jacobian_values(&mut self, x: &[f64], v: &mut [f64]) {
            v[0] = x[1] * x[2] * x[3];
            v[1] = x[0] * x[2] * x[3];
            v[2] = x[0] * x[1] * x[3];
            v[3] = x[0] * x[1] * x[2];
            for j in 0..4 {
                v[4 + j] = 2.0 * x[j];
            }
        }
        fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
            self.exact_hessian
                .then(|| (0..4).flat_map(|i| (0..=i).map(move |j| (i, j))).collect())
        }
        fn hessian_values(&mut self, x: &[f64], s: f64, l: &[f64], v: &mut [f64]) {
            let mut h = [[0.0; 4]; 4];
            h[0][0] = s * 2.0 * x[3];
            h[1][0] = s * x[3];
            h[2][0] = s * x[3];
            h[3][0] = s * (2.0 * x[0] + x[1] + x[2]);
            h[3][1] = s * x[0];
            h[3][2] = s * x[0];
            h[1][0] += l[0] * x[2] * x[3];
            h[2][0] += l[0] * x[1] * x[3];
            h[3][0] += l[0] * x[1] * x[2];
            h[2][1] += l[0] * x[0] * x[3];
            h[3][1] += l[0] * x[0] * x[2];
            h[3][2] += l[0] * x[0] * x[1];
            for i in 0..4 {
                h[i][i] += l[1] * 2.0;
            }
            let mut k = 0;
            for i in 0..4 {
                for j in 0..=i {
                    v[k] = h[i][j];
                    k += 1;
                }
            }
        }
    }

    #[test]
    fn hs071_reaches_its_known_optimum_with_either_hessian() {
        for exact in [true, false] {
            let s = solve(
                &mut Hs071 {
                    exact_hessian: exact,
                },
                &[1.0, 5.0, 5.0, 1.0],
                &SolverOptions::default(),
            )
            .unwrap();
            // The published optimum f* = 17.0140172891 at (1, 4.743, 3.82115, 1.37941).
            assert!(
                (s.objective - 17.0140172891).abs() < 1e-8,
                "{}",
                s.objective
            );
            assert!(s.kkt_residual < 1e-7, "KKT {:e}", s.kkt_residual);
            assert!(s.max_violation < 1e-9, "violation {:e}", s.max_violation);
            assert_eq!(s.sign_violations, 0);
            // g1 >= 25 is active: its multiplier is negative in IPOPT's convention.
            assert!(s.mult_g[0] < -0.5, "{:?}", s.mult_g);
        }
    }

    #[test]
    fn a_status_other_than_success_is_an_error_with_its_name() {
        let opts = SolverOptions {
            max_iterations: 2,
            ..Default::default()
        };
        let e = solve(
            &mut Hs071 {
                exact_hessian: true,
            },
            &[1.0, 5.0, 5.0, 1.0],
            &opts,
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                Error::Solver {
                    status: IpoptStatus::MaximumIterationsExceeded,
                    ..
                }
            ),
            "{e}"
        );
    }

    /// HS071 whose objective is summed over a rayon parallel loop, as the direct
    /// transcription's callbacks evaluate their intervals.
    struct ParallelHs071(Hs071);

    /// The names of the threads that ran [`ParallelHs071`]'s objective.
    static CALLBACK_THREADS: std::sync::Mutex<std::collections::BTreeSet<Option<String>>> =
        std::sync::Mutex::new(std::collections::BTreeSet::new());

    impl Nlp for ParallelHs071 {
        fn n(&self) -> usize {
            self.0.n()
        }
        fn m(&self) -> usize {
            self.0.m()
        }
        fn bounds(&self) -> Bounds {
            self.0.bounds()
        }
        fn objective(&mut self, x: &[f64]) -> f64 {
            use rayon::prelude::*;
            // Four equal quarters, each long enough (about 50 us) that an idle worker
            // takes one while the caller works on another; collected in order, so the
            // same bits on any pool.
            let parts: Vec<f64> = (0..4)
                .into_par_iter()
                .map(|_| {
                    let name = std::thread::current().name().map(str::to_string);
                    CALLBACK_THREADS.lock().unwrap().insert(name);
                    let mut f = 0.25 * (x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]);
                    for _ in 0..20_000 {
                        f = std::hint::black_box(f);
                    }
                    f
                })
                .collect();
            parts.iter().sum()
        }
        fn gradient(&mut self, x: &[f64], g: &mut [f64]) {
            self.0.gradient(x, g)
        }
        fn constraints(&mut self, x: &[f64], g: &mut [f64]) {
            self.0.constraints(x, g)
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            self.0.jacobian_structure()
        }
        fn jacobian_values(&mut self, x: &[f64], v: &mut [f64]) {
            self.0.jacobian_values(x, v)
        }
        fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
            self.0.hessian_structure()
        }
        fn hessian_values(&mut self, x: &[f64], s: f64, l: &[f64], v: &mut [f64]) {
            self.0.hessian_values(x, s, l, v)
        }
    }

    #[test]
    fn solves_from_a_pool_whose_callbacks_run_parallel_loops_finish_and_agree() {
        use rayon::prelude::*;
        let one = || {
            solve(
                &mut ParallelHs071(Hs071 {
                    exact_hessian: true,
                }),
                &[1.0, 5.0, 5.0, 1.0],
                &SolverOptions::default(),
            )
            .unwrap()
        };
        let alone = one();
        // 32 solves among 64 jobs on a pool of 8, as `toparm suite` plans scenarios. With the lock
        // holder a worker of this pool, it took another solve's job while it waited in
        // its objective's loop, and that job waited for the lock its own thread held.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(8)
                .thread_name(|i| format!("caller-{i}"))
                .build()
                .unwrap();
            // Every other job works without IPOPT and ends, so that idle workers take
            // halves of the solves' loops, as the other planners of the suite did.
            let all: Vec<Option<Solution>> = pool.install(|| {
                (0..64)
                    .into_par_iter()
                    .map(|k| {
                        (k % 2 == 0).then(one).or_else(|| {
                            std::thread::sleep(std::time::Duration::from_millis(2));
                            None
                        })
                    })
                    .collect()
            });
            let _ = tx.send(all);
        });
        // 32 solves take about a second; a hang fails here.
        let all = rx
            .recv_timeout(std::time::Duration::from_secs(60))
            .expect("64 jobs on a pool of 8 did not finish in 60 s: a hang");
        // No callback ran on a thread of the caller's pool: none of them can take a
        // caller's job while it waits (on the old design every one did).
        let threads = CALLBACK_THREADS.lock().unwrap().clone();
        assert!(
            threads
                .iter()
                .all(|n| !n.as_deref().unwrap_or("").starts_with("caller-")),
            "callbacks ran on {threads:?}"
        );
        for s in all.iter().flatten() {
            assert_eq!(s.x, alone.x);
            assert_eq!(s.objective.to_bits(), alone.objective.to_bits());
            assert_eq!(s.iterations, alone.iterations);
        }
    }

    #[test]
    fn the_wall_clock_guard_ends_a_solve_with_a_typed_time_limit() {
        let opts = SolverOptions {
            time_guard_s: 0.0,
            ..Default::default()
        };
        let mut p = Hs071 {
            exact_hessian: true,
        };
        let e = solve(&mut p, &[1.0, 5.0, 5.0, 1.0], &opts).unwrap_err();
        assert!(matches!(e, Error::TimeLimit(_)), "{e}");
        // The default guard does not end the same solve (the control).
        assert!(solve(&mut p, &[1.0, 5.0, 5.0, 1.0], &SolverOptions::default()).is_ok());
    }

    #[test]
    fn a_panicking_callback_stops_the_solve_with_an_error() {
        struct Bad;
        impl Nlp for Bad {
            fn n(&self) -> usize {
                1
            }
            fn m(&self) -> usize {
                0
            }
            fn bounds(&self) -> Bounds {
                Bounds {
                    x_lower: vec![-1.0],
                    x_upper: vec![1.0],
                    ..Default::default()
                }
            }
            fn objective(&mut self, _x: &[f64]) -> f64 {
                panic!("objective exploded")
            }
            fn gradient(&mut self, _x: &[f64], g: &mut [f64]) {
                g[0] = 0.0;
            }
            fn constraints(&mut self, _x: &[f64], _g: &mut [f64]) {}
            fn jacobian_structure(&self) -> Vec<(usize, usize)> {
                vec![]
            }
            fn jacobian_values(&mut self, _x: &[f64], _v: &mut [f64]) {}
        }
        let e = solve(&mut Bad, &[0.0], &SolverOptions::default()).unwrap_err();
        assert!(e.to_string().contains("objective exploded"), "{e}");
    }

    #[test]
    fn two_solves_at_once_in_two_threads_do_not_crash() {
        // Unlocked, this aborts the process (sequential MUMPS is not thread-safe). Each
        // solve is deterministic: the four at once give, bit for bit, what each gives
        // alone (x, multipliers, objective, iterations).
        let one = |k: usize| {
            let s = solve(
                &mut Hs071 {
                    exact_hessian: k.is_multiple_of(2),
                },
                &[1.0, 5.0, 5.0, 1.0],
                &SolverOptions::default(),
            )
            .unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            (
                s.objective.to_bits(),
                s.iterations,
                bits(&s.x),
                bits(&s.mult_g),
                bits(&s.mult_x_lower),
                bits(&s.mult_x_upper),
            )
        };
        let alone: Vec<_> = (0..4).map(one).collect();
        let at_once: Vec<_> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..4).map(|k| s.spawn(move || one(k))).collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for (k, (a, b)) in alone.iter().zip(&at_once).enumerate() {
            assert!(
                (f64::from_bits(b.0) - 17.0140172891).abs() < 1e-7,
                "solve {k}"
            );
            assert_eq!(a, b, "solve {k}: alone vs four at once");
        }
    }
}
