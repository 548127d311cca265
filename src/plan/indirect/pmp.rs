//! Indirect method: the minimum principle for the 2-link arm, solved by shooting.
//!
//! State x = [phi, phi', psi, psi'], costate p, H = 1 + p . f(x, u). Costates follow
//! p' = -(df/dx)^T p with df/dx exact (the model's closed form). Switching
//! functions h = M^-1 [p2, p4] (= dH/du); u_i = -u_i,max sign(h_i). The controls follow
//! a given arc structure and switch where h_i crosses zero (located to ~1e-14 s inside
//! a fixed RK6 grid). Unknowns: p(0) and T; conditions: x(T) = goal and H(0) = 0.
//!
//! Everything here takes the 2-link [`Chain<2>`], not any
//! [`Dynamics`](crate::base::dynamics::Dynamics): the costate equations use the paper's
//! closed-form Jacobians ([`Chain::accel_jacobian`]) and the 2-link arc structures. The
//! n-link minimum principle on any model is [`adjoint`](super::adjoint).

use crate::base::model::{to_array, Chain};
use crate::base::ode::{rk4, rk6};
use crate::base::schedule::Schedule;
use crate::base::state::State;
use crate::error::{Error, Result};
use crate::plan::common::structure::{candidates, paper_structures, Goal, Structure};
use nalgebra::{SMatrix, SVector};
use serde::Serialize;

/// Solver settings.
#[derive(Clone, Debug)]
pub struct Options {
    /// Nominal RK6 step of the fine shooting grid (s).
    pub dt: f64,
    /// Newton stops when max |residual| is below this (rad, rad/s, and H).
    pub tol: f64,
    pub max_iter: usize,
    /// First continuation step in goal space (rad).
    pub continuation_step: f64,
}

impl Default for Options {
    fn default() -> Self {
        // dt = 5e-3 with RK6: plans replayed in the reference RK4 at dt = 2e-5 land
        // within 3.4e-11 of the goal (1.9e-9 at 1e-2, 1e-13 at 2e-3), T within 6e-13 s of
        // its dt -> 0 limit.
        Options {
            dt: 5e-3,
            tol: 1e-10,
            max_iter: 12,
            continuation_step: 0.1,
        }
    }
}

/// A sample of an extremal on the shooting grid.
#[derive(Clone, Debug, Serialize)]
pub struct Sample {
    pub t: f64,
    pub x: [f64; 4],
    pub p: [f64; 4],
    pub h: [f64; 2],
    pub u: [f64; 2],
    pub hamiltonian: f64,
}

pub use super::extremal::{Certificate, Extremal};
use super::extremal::{Found, Shooting};

/// Certificate thresholds. H drifts with the RK6 error of the joint state-costate
/// system: measured max |H| <= 2.2e-11 with RK6 at dt = 5e-3 on the paper's examples.
pub const HAMILTONIAN_TOL: f64 = 1e-8;
/// Switches are located to ~1e-14 s; measured relative residuals <= 8.7e-15.
pub const SWITCH_TOL: f64 = 1e-8;
/// The terminal error asked of a plan (rad, rad/s); Newton stops at 1e-10.
pub const TERMINAL_TOL: f64 = 1e-9;

impl Extremal {
    /// The torque schedule (N m).
    pub fn schedule(&self, chain: &Chain<2>) -> Result<Schedule> {
        let first = [self.structure.u[0][0] as f64, self.structure.u[1][0] as f64];
        Schedule::bang_bang(self.t_final, &self.switches, &first, &chain.umax)
    }

    /// The recorded trajectory with costates and switching functions.
    pub fn samples(&self, chain: &Chain<2>) -> Vec<Sample> {
        propagate(
            chain,
            &self.structure,
            &p0(self),
            self.t_final,
            grid_steps(self),
            true,
        )
        .samples
    }
}

/// The 2-link initial costates [p_phi, p_phi', p_psi, p_psi'].
fn p0(e: &Extremal) -> [f64; 4] {
    to_array(&e.p0)
}

/// Steps of the shooting grid that found `e`, or of the default grid for its T.
fn grid_steps(e: &Extremal) -> usize {
    e.shooting()
        .map_or_else(|| fine_steps(e.t_final, &Options::default()), |s| s.n_steps)
}

#[inline]
fn state_costate_rhs(chain: &Chain<2>, y: &[f64; 8], u: &[f64; 2]) -> [f64; 8] {
    let (a, dq, dqd) = chain.accel_jacobian(&[y[0], y[2]], &[y[1], y[3]], u);
    let c = costate_rhs(&dq, &dqd, &[y[4], y[5], y[6], y[7]]);
    [y[1], a[0], y[3], a[1], c[0], c[1], c[2], c[3]]
}

/// p' = -(df/dx)^T p for f = [phi', a1, psi', a2].
#[inline]
fn costate_rhs(dq: &[[f64; 2]; 2], dqd: &[[f64; 2]; 2], p: &[f64; 4]) -> [f64; 4] {
    [
        -(p[1] * dq[0][0] + p[3] * dq[1][0]),
        -(p[0] + p[1] * dqd[0][0] + p[3] * dqd[1][0]),
        -(p[1] * dq[0][1] + p[3] * dq[1][1]),
        -(p[2] + p[1] * dqd[0][1] + p[3] * dqd[1][1]),
    ]
}

/// Switching functions h = dH/du = M^-1 [p2, p4].
#[inline]
pub fn switching_functions(chain: &Chain<2>, x: &[f64], p: &[f64]) -> [f64; 2] {
    let mi = chain.mass_matrix_inverse(&[x[0], x[2]]);
    [
        mi[0][0] * p[1] + mi[0][1] * p[3],
        mi[1][0] * p[1] + mi[1][1] * p[3],
    ]
}

/// H = 1 + p . f(x, u).
pub fn hamiltonian(chain: &Chain<2>, x: &[f64], p: &[f64], u: &[f64; 2]) -> f64 {
    let a = chain.accel(&[x[0], x[2]], &[x[1], x[3]], u);
    1.0 + p[0] * x[1] + p[1] * a[0] + p[2] * x[3] + p[3] * a[1]
}

struct Propagation {
    y: [f64; 8],
    switches: [Vec<f64>; 2],
    /// |h_i| at each switch, relative to max |h_i| (filled when recording).
    switch_h: Vec<f64>,
    samples: Vec<Sample>,
}

/// Integrates state and costate from rest with controls following `s`, switching at the
/// zero crossings of h_i, on a grid of `n` equal steps to `t_final`.
fn propagate(
    chain: &Chain<2>,
    s: &Structure,
    p0: &[f64; 4],
    t_final: f64,
    n: usize,
    record: bool,
) -> Propagation {
    let umax = chain.umax;
    let mut y = [0.0, 0.0, 0.0, 0.0, p0[0], p0[1], p0[2], p0[3]];
    let mut arc = [0usize; 2];
    let mut u = [s.u[0][0] as f64 * umax[0], s.u[1][0] as f64 * umax[1]];
    let mut switches = [Vec::new(), Vec::new()];
    let mut switch_h_abs = Vec::new();
    let mut samples = Vec::new();
    let hs = |y: &[f64; 8]| switching_functions(chain, &y[..4], &y[4..]);
    let sample = |t: f64, y: &[f64; 8], u: &[f64; 2], samples: &mut Vec<Sample>| {
        if record {
            samples.push(Sample {
                t,
                x: [y[0], y[1], y[2], y[3]],
                p: [y[4], y[5], y[6], y[7]],
                h: hs(y),
                u: *u,
                hamiltonian: hamiltonian(chain, &y[..4], &y[4..], u),
            });
        }
    };
    sample(0.0, &y, &u, &mut samples);
    let h = t_final / n as f64;
    let mut t = 0.0;
    let mut h_old = hs(&y);
    for k in 0..n {
        let t_end = if k + 1 == n {
            t_final
        } else {
            (k + 1) as f64 * h
        };
        loop {
            let dt = t_end - t;
            if dt <= 0.0 {
                break;
            }
            let uu = u;
            let step = |tau: f64| rk6(&y, tau, |y| state_costate_rhs(chain, y, &uu));
            let y_new = step(dt);
            let h_new = hs(&y_new);
            let mut first: Option<(f64, usize)> = None;
            for i in 0..2 {
                if arc[i] + 1 >= s.u[i].len() {
                    continue;
                }
                let si = s.u[i][arc[i]] as f64;
                let (g0, g1) = (si * h_old[i], si * h_new[i]);
                if g0 <= 0.0 && g1 > 0.0 {
                    let tau = locate(|tau| si * hs(&step(tau))[i], dt, g0, g1);
                    if first.is_none_or(|(b, _)| tau < b) {
                        first = Some((tau, i));
                    }
                }
            }
            match first {
                None => {
                    y = y_new;
                    h_old = h_new;
                    t = t_end;
                }
                Some((tau, i)) => {
                    y = step(tau);
                    t += tau;
                    h_old = hs(&y);
                    switches[i].push(t);
                    switch_h_abs.push((i, h_old[i].abs()));
                    arc[i] += 1;
                    u[i] = s.u[i][arc[i]] as f64 * umax[i];
                    sample(t, &y, &u, &mut samples);
                }
            }
        }
        sample(t, &y, &u, &mut samples);
    }
    let mut switch_h = Vec::new();
    if record {
        for (i, v) in switch_h_abs {
            let scale = samples.iter().map(|s| s.h[i].abs()).fold(0.0, f64::max);
            switch_h.push(v / scale.max(f64::MIN_POSITIVE));
        }
    }
    Propagation {
        y,
        switches,
        switch_h,
        samples,
    }
}

/// Root of g on (0, b] with g(0) = g0 <= 0 < g(b) = gb, by Brent's method (inverse
/// quadratic interpolation, secant and bisection), to ~1e-15 s: about 4 evaluations
/// (partial steps) per switch.
pub(crate) fn locate(mut g: impl FnMut(f64) -> f64, b: f64, g0: f64, gb: f64) -> f64 {
    let tol = 1e-15;
    let (mut a, mut fa, mut b, mut fb) = (0.0, g0, b, gb);
    let (mut c, mut fc) = (b, fb);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..100 {
        if (fb > 0.0) == (fc > 0.0) {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 2.0 * f64::EPSILON * b.abs() + 0.5 * tol;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return b;
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * xm * s;
                q = 1.0 - s;
            } else {
                let qq = fa / fc;
                let r = fb / fc;
                p = s * (2.0 * xm * qq * (qq - r) - (b - a) * (r - 1.0));
                q = (qq - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            }
            p = p.abs();
            let min1 = 3.0 * xm * q - (tol1 * q).abs();
            let min2 = (e * q).abs();
            if 2.0 * p < min1.min(min2) {
                e = d;
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = g(b);
    }
    b
}

/// Shooting residual: [x(T) - goal, H(0)].
fn residual(
    chain: &Chain<2>,
    goal: &Goal,
    s: &Structure,
    z: &[f64; 5],
    n: usize,
    record: bool,
) -> ([f64; 5], Propagation) {
    let p0 = [z[0], z[1], z[2], z[3]];
    let prop = propagate(chain, s, &p0, z[4], n, record);
    let g = goal.state();
    let u0 = [
        s.u[0][0] as f64 * chain.umax[0],
        s.u[1][0] as f64 * chain.umax[1],
    ];
    let h0 = hamiltonian(chain, &[0.0; 4], &p0, &u0);
    let r = [
        prop.y[0] - g[0],
        prop.y[1] - g[1],
        prop.y[2] - g[2],
        prop.y[3] - g[3],
        h0,
    ];
    (r, prop)
}

fn norm_inf(r: &[f64]) -> f64 {
    crate::base::ode::max_abs(r)
}

type Jac = SMatrix<f64, 5, 5>;

/// Forward-difference shooting Jacobian on grid `n`.
fn fd_jacobian(chain: &Chain<2>, goal: &Goal, s: &Structure, z: &[f64; 5], n: usize) -> Jac {
    let (r, _) = residual(chain, goal, s, z, n, false);
    let mut jac = Jac::zeros();
    for j in 0..5 {
        let mut zj = *z;
        let d = 1e-7 * z[j].abs().max(1e-2);
        zj[j] += d;
        let (rj, _) = residual(chain, goal, s, &zj, n, false);
        for i in 0..5 {
            jac[(i, j)] = (rj[i] - r[i]) / d;
        }
    }
    jac
}

/// Newton on grid `n` with Broyden updates of a (possibly inherited) Jacobian; a fresh
/// finite-difference Jacobian (on grid `n_jac`) and a line search when a step does not
/// reduce the residual by 10%.
#[allow(clippy::too_many_arguments)]
fn newton(
    chain: &Chain<2>,
    goal: &Goal,
    s: &Structure,
    mut z: [f64; 5],
    n: usize,
    jac: Option<Jac>,
    tol: f64,
    max_iter: usize,
    iterations: &mut usize,
    record: bool,
    n_jac: usize,
    broyden: bool,
) -> Result<([f64; 5], [f64; 5], Propagation, Jac)> {
    let fail = |why: String| {
        Error::NoConvergence(format!(
            "{s} to phi_b = {}, psi_b = {}: {why}",
            goal.phi_b, goal.psi_b
        ))
    };
    let (mut r, mut prop) = residual(chain, goal, s, &z, n, record);
    let mut fresh = jac.is_none();
    let mut jac = jac.unwrap_or_else(|| fd_jacobian(chain, goal, s, &z, n_jac));
    let mut it = 0;
    while norm_inf(&r) > tol || !complete(s, &prop) {
        if it >= max_iter {
            return Err(fail(format!(
                "{it} Newton steps leave max residual {:.3e}",
                norm_inf(&r)
            )));
        }
        it += 1;
        *iterations += 1;
        let dz = jac
            .lu()
            .solve(&(-SVector::<f64, 5>::from(r)))
            .ok_or_else(|| fail("singular shooting Jacobian".into()))?;
        let r0 = norm_inf(&r);
        let zt: [f64; 5] = std::array::from_fn(|i| z[i] + dz[i]);
        let (rt, pt) = if zt[4] > 0.0 {
            residual(chain, goal, s, &zt, n, record)
        } else {
            ([f64::INFINITY; 5], prop_empty())
        };
        if norm_inf(&rt) < 0.9 * r0 || (norm_inf(&rt) <= tol && complete(s, &pt)) {
            // Broyden's update: J += (dr - J dz) dz^T / |dz|^2.
            let dr = SVector::<f64, 5>::from(rt) - SVector::<f64, 5>::from(r);
            if broyden {
                let corr = (dr - jac * dz) / dz.norm_squared();
                jac += corr * dz.transpose();
            }
            z = zt;
            r = rt;
            prop = pt;
            fresh = false;
            continue;
        }
        if !fresh {
            jac = fd_jacobian(chain, goal, s, &z, n_jac);
            fresh = true;
            continue;
        }
        let mut alpha = 0.5;
        loop {
            let zt: [f64; 5] = std::array::from_fn(|i| z[i] + alpha * dz[i]);
            if zt[4] > 0.0 {
                let (rt, pt) = residual(chain, goal, s, &zt, n, record);
                if norm_inf(&rt) < r0 * (1.0 - 1e-4 * alpha) {
                    z = zt;
                    r = rt;
                    prop = pt;
                    break;
                }
            }
            alpha *= 0.5;
            if alpha < 1e-4 {
                return Err(fail(format!("line search failed at residual {r0:.3e}")));
            }
        }
        jac = fd_jacobian(chain, goal, s, &z, n_jac);
    }
    Ok((z, r, prop, jac))
}

fn prop_empty() -> Propagation {
    Propagation {
        y: [f64::NAN; 8],
        switches: [Vec::new(), Vec::new()],
        switch_h: Vec::new(),
        samples: Vec::new(),
    }
}

/// Steps of the fine grid: dt, and at least 160 steps (short motions are fast ones:
/// T ~ sqrt(phi_b), costates ~ 1/sqrt(phi_b)).
fn fine_steps(t_final: f64, opts: &Options) -> usize {
    crate::base::ode::steps_for(t_final, opts.dt).max(160)
}

/// Steps of the grid for finite-difference Jacobians: an eighth of the fine one, at
/// least 24.
fn jacobian_steps(t_final: f64, opts: &Options) -> usize {
    crate::base::ode::steps_for(t_final, 8.0 * opts.dt).max(24)
}

/// Steps of the coarse grid: a quarter of the fine one, and at least 40.
fn coarse_steps(t_final: f64, opts: &Options) -> usize {
    crate::base::ode::steps_for(t_final, 4.0 * opts.dt).max(40)
}

/// Solves the boundary value problem for structure `s` from a guess of p(0) and T.
/// Takes `Chain<2>` for its closed-form Jacobians (see the module).
pub fn shoot(
    chain: &Chain<2>,
    goal: &Goal,
    s: &Structure,
    p0: [f64; 4],
    t_final: f64,
    opts: &Options,
) -> Result<Extremal> {
    shoot_warm(chain, goal, s, p0, t_final, None, opts)
}

/// As [`shoot`], with the shooting Jacobian of a neighbouring solution to start from.
/// Newton runs first on a grid 4x coarser (to 1e-6), then on the fine grid.
pub fn shoot_warm(
    chain: &Chain<2>,
    goal: &Goal,
    s: &Structure,
    p0: [f64; 4],
    t_final: f64,
    jac: Option<[[f64; 5]; 5]>,
    opts: &Options,
) -> Result<Extremal> {
    if !(t_final.is_finite() && t_final > 0.0) || p0.iter().any(|v| !v.is_finite()) {
        return Err(Error::NoConvergence(format!(
            "{s}: guess T = {t_final}, p0 = {p0:?} is not usable"
        )));
    }
    let z = [p0[0], p0[1], p0[2], p0[3], t_final];
    let jac = jac.map(|j| Jac::from_fn(|r, c| j[r][c]));
    let mut iterations = 0;
    // Newton runs on a grid 4x coarser until the residual is ~1e-6 (the coarse root is
    // ~1e-8 from the fine one), then chord iterations on the fine grid. Jacobians
    // (finite differences) are taken on coarser grids (see below).
    let coarse = coarse_steps(t_final, opts);
    let (z, _, _, _) = newton(
        chain,
        goal,
        s,
        z,
        coarse,
        jac,
        1e-6,
        opts.max_iter,
        &mut iterations,
        false,
        coarse,
        true,
    )?;
    // A fresh Jacobian near the solution, on a grid 8x coarser than the fine one: the
    // fine grid's chord iterations converge at its ~1e-6 accuracy, and neighbours start
    // from it.
    let nj = jacobian_steps(z[4], opts);
    let jf = fd_jacobian(chain, goal, s, &z, nj);
    let n = fine_steps(z[4], opts);
    // Should the chord stall (near structural transitions the 8x grid is too coarse),
    // the Jacobian is recomputed on the 4x grid.
    let (z, r, prop, jf) = newton(
        chain,
        goal,
        s,
        z,
        n,
        Some(jf),
        opts.tol,
        opts.max_iter,
        &mut iterations,
        true,
        coarse_steps(z[4], opts),
        false,
    )?;
    let p0 = [z[0], z[1], z[2], z[3]];
    let mut e = Extremal {
        goal: State::at_rest(&[goal.phi_b, goal.psi_b]),
        structure: s.clone(),
        t_final: z[4],
        switches: prop.switches.to_vec(),
        p0: p0.to_vec(),
        certificate: Certificate {
            hamiltonian_max_abs: f64::NAN,
            switch_residual_max: f64::NAN,
            sign_violations: 0,
            near_singular_samples: 0,
            joint_limit_violations: 0,
            consistent: false,
            terminal_error: norm_inf(&r[..4]),
            optimal: false,
        },
        found: Found::Shooting(Shooting {
            iterations,
            n_steps: n,
            jacobian: Some(std::array::from_fn(|r| std::array::from_fn(|c| jf[(r, c)]))),
        }),
    };
    e.certificate = certify_propagation(chain, &e, &prop);
    Ok(e)
}

fn complete(s: &Structure, p: &Propagation) -> bool {
    p.switches[0].len() == s.switches(0) && p.switches[1].len() == s.switches(1)
}

/// Checks the minimum principle along an extremal (with `Chain<2>`'s closed-form
/// Jacobians, see the module).
pub fn certify(chain: &Chain<2>, e: &Extremal) -> Certificate {
    let prop = propagate(chain, &e.structure, &p0(e), e.t_final, grid_steps(e), true);
    certify_propagation(chain, e, &prop)
}

/// The certificate from a recorded propagation of `e`.
fn certify_propagation(chain: &Chain<2>, e: &Extremal, prop: &Propagation) -> Certificate {
    let g = e.rest_goal().state();
    // NaN-aware maxima: a non-finite value anywhere reads as infinity and fails.
    let terminal_error =
        crate::base::ode::max_abs(&std::array::from_fn::<f64, 4, _>(|i| prop.y[i] - g[i]));
    let hmax = crate::base::ode::max_abs(
        &prop
            .samples
            .iter()
            .map(|s| s.hamiltonian)
            .collect::<Vec<_>>(),
    );
    let switch_residual_max = crate::base::ode::max_abs(&prop.switch_h);
    let mut sign_violations = 0;
    let mut near_singular = 0;
    for i in 0..2 {
        let scale = prop
            .samples
            .iter()
            .map(|s| s.h[i].abs())
            .fold(0.0, f64::max);
        let near_switch = |t: f64| {
            prop.switches[i]
                .iter()
                .any(|&ts| (t - ts).abs() < 2.0 * e.t_final / grid_steps(e) as f64)
        };
        for smp in &prop.samples {
            // u_i = -u_max sign(h_i): u_i h_i must be <= 0 (up to round-off at a switch).
            if smp.u[i] * smp.h[i] > 1e-12 * scale * chain.umax[i] {
                sign_violations += 1;
            }
            if smp.h[i].abs() < 1e-7 * scale
                && !near_switch(smp.t)
                && smp.t > 0.0
                && smp.t < e.t_final
            {
                near_singular += 1;
            }
        }
    }
    let lim = &chain.position_limits;
    let joint_limit_violations = prop
        .samples
        .iter()
        .filter(|s| {
            !(lim[0][0]..=lim[0][1]).contains(&s.x[0]) || !(lim[1][0]..=lim[1][1]).contains(&s.x[2])
        })
        .count();
    let consistent = sign_violations == 0
        && near_singular == 0
        && switch_residual_max < SWITCH_TOL
        && complete(&e.structure, prop);
    Certificate {
        hamiltonian_max_abs: hmax,
        switch_residual_max,
        sign_violations,
        near_singular_samples: near_singular,
        consistent,
        joint_limit_violations,
        terminal_error,
        // A plan through a joint limit is not a feasible motion, let alone optimal.
        optimal: consistent
            && joint_limit_violations == 0
            && hmax < HAMILTONIAN_TOL
            && terminal_error < TERMINAL_TOL,
    }
}

/// Initial costates that best explain a guessed schedule: with the state trajectory of
/// the guess fixed, p(t) = Psi(t) p(0) is linear in p(0), so h_i(t_s) = 0 at every
/// guessed switch and H(0) = 0 form a linear least-squares problem (H(0) = 0 exact).
pub fn fit_costates(
    chain: &Chain<2>,
    s: &Structure,
    switches: &[Vec<f64>; 2],
    t_final: f64,
    dt: f64,
) -> Result<[f64; 4]> {
    let first = [s.u[0][0] as f64, s.u[1][0] as f64];
    let sched = Schedule::bang_bang(t_final, switches, &first, &chain.umax)?;
    // y = [x (4), Psi (4x4 row-major: Psi[r][c] at 4 + 4 r + c)].
    let mut y = [0.0; 20];
    for k in 0..4 {
        y[4 + 4 * k + k] = 1.0;
    }
    let rhs = |y: &[f64; 20], u: &[f64; 2]| -> [f64; 20] {
        let (a, dq, dqd) = chain.accel_jacobian(&[y[0], y[2]], &[y[1], y[3]], u);
        let mut out = [0.0; 20];
        out[..4].copy_from_slice(&[y[1], a[0], y[3], a[1]]);
        for c in 0..4 {
            let col = [y[4 + c], y[8 + c], y[12 + c], y[16 + c]];
            let d = costate_rhs(&dq, &dqd, &col);
            for r in 0..4 {
                out[4 + 4 * r + c] = d[r];
            }
        }
        out
    };
    let mut rows: Vec<[f64; 4]> = Vec::new();
    let arcs = sched.arcs();
    for (k, a) in arcs.iter().enumerate() {
        let u = [a.u[0], a.u[1]];
        let n = crate::base::ode::steps_for(a.end - a.start, dt);
        let h = (a.end - a.start) / n as f64;
        for _ in 0..n {
            y = rk4(&y, h, |y| rhs(y, &u));
        }
        if let Some(next) = arcs.get(k + 1) {
            let mi = chain.mass_matrix_inverse(&[y[0], y[2]]);
            for i in 0..2 {
                if next.u[i] != a.u[i] {
                    // h_i = Minv[i][0] p2 + Minv[i][1] p4, with p2 = Psi[1] p0, p4 = Psi[3] p0.
                    rows.push(std::array::from_fn(|c| {
                        mi[i][0] * y[8 + c] + mi[i][1] * y[16 + c]
                    }));
                }
            }
        }
    }
    let u0 = [first[0] * chain.umax[0], first[1] * chain.umax[1]];
    let a0 = chain.accel(&[0.0, 0.0], &[0.0, 0.0], &u0);
    let f0 = [0.0, a0[0], 0.0, a0[1]];
    // KKT of min |A p|^2 s.t. f0 . p = -1.
    let mut kkt = SMatrix::<f64, 5, 5>::zeros();
    for r in &rows {
        let norm = r.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
        for i in 0..4 {
            for j in 0..4 {
                kkt[(i, j)] += 2.0 * r[i] * r[j] / (norm * norm);
            }
        }
    }
    for i in 0..4 {
        kkt[(i, 4)] = f0[i];
        kkt[(4, i)] = f0[i];
    }
    let mut b = SVector::<f64, 5>::zeros();
    b[4] = -1.0;
    let sol = kkt.lu().solve(&b).ok_or_else(|| {
        Error::NoConvergence(format!(
            "{s}: the guessed switches do not determine the costates"
        ))
    })?;
    Ok([sol[0], sol[1], sol[2], sol[3]])
}

/// A starting point for a structure: a goal, switch times and T, from the paper's
/// printed examples (mirrored in time or negated for the twin structures).
pub fn anchor(s: &Structure) -> Option<(Goal, [Vec<f64>; 2], f64)> {
    for e in crate::plan::indirect::paper::examples() {
        let base = &paper_structures()[(e.kind - 1) as usize].1;
        let t = e.t_final;
        let printed = [e.switches_u1.clone(), e.switches_u2.clone()];
        let mirrored = printed
            .clone()
            .map(|v| v.iter().rev().map(|x| t - x).collect::<Vec<_>>());
        let goal = Goal {
            phi_b: e.phi_b,
            psi_b: e.psi_b,
        };
        let neg = Goal {
            phi_b: -e.phi_b,
            psi_b: -e.psi_b,
        };
        if s == base {
            return Some((goal, printed, t));
        }
        if *s == base.mirror() {
            return Some((goal, mirrored, t));
        }
        if *s == base.negated() {
            return Some((neg, printed, t));
        }
        if *s == base.mirror().negated() {
            return Some((neg, mirrored, t));
        }
    }
    None
}

/// Solves the anchor problem of a structure (no guess needed); `Chain<2>` for its
/// closed-form Jacobians (see the module).
pub fn solve_anchor(chain: &Chain<2>, s: &Structure, opts: &Options) -> Result<Extremal> {
    let (goal, sw, t) =
        anchor(s).ok_or_else(|| Error::NotCertified(format!("{s}: no built-in starting point for this structure; give one of the paper's structures or their twins")))?;
    let p0 = fit_costates(chain, s, &sw, t, opts.dt)?;
    shoot(chain, &goal, s, p0, t, opts)
}

/// Follows a solved extremal to another goal along the straight line in goal space,
/// with adaptive steps and secant prediction of (p0, T).
pub fn continuation(
    chain: &Chain<2>,
    from: &Extremal,
    to: &Goal,
    opts: &Options,
) -> Result<Extremal> {
    let mut cur = from.clone();
    let mut prev: Option<Extremal> = None;
    let mut step = opts.continuation_step;
    let dist =
        |a: &Goal, b: &Goal| ((a.phi_b - b.phi_b).powi(2) + (a.psi_b - b.psi_b).powi(2)).sqrt();
    while dist(&cur.rest_goal(), to) > 0.0 {
        let d = dist(&cur.rest_goal(), to);
        let frac = (step / d).min(1.0);
        let target = if frac >= 1.0 {
            *to
        } else {
            Goal {
                phi_b: cur.rest_goal().phi_b + frac * (to.phi_b - cur.rest_goal().phi_b),
                psi_b: cur.rest_goal().psi_b + frac * (to.psi_b - cur.rest_goal().psi_b),
            }
        };
        let z = |e: &Extremal| [e.p0[0], e.p0[1], e.p0[2], e.p0[3], e.t_final];
        let mut guess = z(&cur);
        if let Some(p) = &prev {
            let ratio = dist(&cur.rest_goal(), &target)
                / dist(&p.rest_goal(), &cur.rest_goal()).max(1e-300);
            let (zc, zp) = (z(&cur), z(p));
            guess = std::array::from_fn(|i| zc[i] + ratio * (zc[i] - zp[i]));
        }
        match shoot_warm(
            chain,
            &target,
            &cur.structure,
            [guess[0], guess[1], guess[2], guess[3]],
            guess[4],
            cur.shooting().and_then(|s| s.jacobian),
            opts,
        ) {
            Ok(e) if e.certificate.consistent => {
                prev = Some(std::mem::replace(&mut cur, e));
                step = (step * 1.5).min(0.4);
            }
            Ok(_) | Err(_) => {
                step *= 0.5;
                if step < 2e-4 {
                    return Err(Error::NoConvergence(format!(
                        "{} does not continue from phi_b = {:.4}, psi_b = {:.4} towards phi_b = {}, psi_b = {} (the structure ceases to be an extremal)",
                        cur.structure, cur.rest_goal().phi_b, cur.rest_goal().psi_b, to.phi_b, to.psi_b
                    )));
                }
            }
        }
    }
    Ok(cur)
}

/// Cold solve of one structure for a goal: the anchor, then continuation.
///
/// ```
/// use toparm::base::model::ArmSpec;
/// use toparm::plan::common::structure::{paper_structures, Goal};
/// use toparm::plan::indirect::{paper, pmp};
///
/// let chain = ArmSpec::geering().chain::<2>()?;
/// // The paper's type 3 motion: its structure, to its printed goal.
/// let ex = paper::examples().into_iter().find(|e| e.kind == 3).unwrap();
/// let (_, s) = &paper_structures()[2];
/// let goal = Goal { phi_b: ex.phi_b, psi_b: ex.psi_b };
/// let e = pmp::solve_structure(&chain, &goal, s, &pmp::Options::default())?;
/// assert!(e.certificate.optimal);
/// // 0.975644430 s against the printed 0.9755 (docs/results.md): the paper rounds.
/// assert!((e.t_final - 0.975644430).abs() < 1e-9);
/// assert!((e.t_final - ex.t_final).abs() < 2e-4);
/// # Ok::<(), toparm::Error>(())
/// ```
pub fn solve_structure(
    chain: &Chain<2>,
    goal: &Goal,
    s: &Structure,
    opts: &Options,
) -> Result<Extremal> {
    let a = solve_anchor(chain, s, opts)?;
    continuation(chain, &a, goal, opts)
}

/// Every candidate structure for the goal, solved in parallel: (structure, outcome).
pub fn solve_candidates(
    chain: &Chain<2>,
    goal: &Goal,
    structures: &[Structure],
    opts: &Options,
) -> Vec<(Structure, Result<Extremal>)> {
    use rayon::prelude::*;
    structures
        .par_iter()
        .map(|s| (s.clone(), solve_structure(chain, goal, s, opts)))
        .collect()
}

/// The certified extremals for a goal, fastest first, and the failures.
pub fn solve_all(
    chain: &Chain<2>,
    goal: &Goal,
    opts: &Options,
) -> (Vec<Extremal>, Vec<(Structure, Error)>) {
    solve_these(chain, goal, &candidates(goal.psi_b), opts)
}

/// As [`solve_all`], for the given structures.
pub fn solve_these(
    chain: &Chain<2>,
    goal: &Goal,
    structures: &[Structure],
    opts: &Options,
) -> (Vec<Extremal>, Vec<(Structure, Error)>) {
    let mut ok = Vec::new();
    let mut bad = Vec::new();
    for (s, r) in solve_candidates(chain, goal, structures, opts) {
        match r {
            Ok(e) if e.certificate.optimal => ok.push(e),
            Ok(e) => bad.push((
                s,
                Error::NotCertified(format!(
                    "{}: certificate fails: {:?}",
                    e.structure, e.certificate
                )),
            )),
            Err(err) => bad.push((s, err)),
        }
    }
    ok.sort_by(|a, b| a.t_final.total_cmp(&b.t_final));
    (ok, bad)
}
