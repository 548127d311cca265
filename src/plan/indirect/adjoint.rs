//! The minimum principle for a chain of any number of links: costates from the adjoint
//! of the model, and the certificate of a bang-bang schedule.
//!
//! State x = [q, q'] (2N), H = 1 + p . f(x, u) with f = [q', a(q, q', u)]. Costates
//! follow the adjoint p' = -(df/dx)^T p, with df/dx the model's Jacobian of a
//! ([`Dynamics::accel_jacobians`]: any model, a `Chain`'s in closed form); the switching
//! functions are h = dH/du = M^-1 p_q' (p_q' the costates of q'), and a time-optimal
//! extremal has u_i = -u_i,max sign(h_i).
//!
//! [`certify`] takes a bang-bang schedule whose switch times were solved exactly (by the
//! direct family's exact solve), fits p(0) so that every h_i vanishes at the switches
//! of u_i with H(0) = 0 (linear least squares through the adjoint's transition matrix),
//! then integrates state and costate from that p(0) and checks the principle
//! along the motion: the 2-link shooting planner's [`Certificate`], generalised.

use crate::base::dynamics::Dynamics;
use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use crate::plan::common::JointArcs;
use crate::plan::common::State;
use crate::plan::common::{arcs, replay};
use crate::plan::indirect::pmp::{Certificate, HAMILTONIAN_TOL, SWITCH_TOL, TERMINAL_TOL};
use nalgebra::{DMatrix, DVector};

/// Longest RK4 step of the fit and of the certificate's propagation (s), cut at every
/// switch: the prediction's, so that the switching functions land on the plan's samples
/// ([`certify_dt`] halves it where the replay needs shorter steps).
pub const CERTIFY_DT: f64 = crate::plan::common::PREDICTION_DT;

pub use super::extremal::Extremal;
use super::extremal::{Fit, Found};

/// One classical RK4 step of y' = f(y) on a vector of any length.
fn rk4_vec(y: &[f64], h: f64, f: impl Fn(&[f64]) -> Vec<f64>) -> Vec<f64> {
    let axpy =
        |s: f64, k: &[f64]| -> Vec<f64> { y.iter().zip(k).map(|(a, b)| a + s * b).collect() };
    let k1 = f(y);
    let k2 = f(&axpy(0.5 * h, &k1));
    let k3 = f(&axpy(0.5 * h, &k2));
    let k4 = f(&axpy(h, &k3));
    (0..y.len())
        .map(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
        .collect()
}

/// y = [q, q', then costate columns of 2N each]: the state's rhs and the adjoint's for
/// every column.
pub(crate) fn rhs<const N: usize>(chain: &impl Dynamics<N>, y: &[f64], u: &[f64; N]) -> Vec<f64> {
    let q: [f64; N] = std::array::from_fn(|i| y[i]);
    let qd: [f64; N] = std::array::from_fn(|i| y[N + i]);
    let (a, dq, dqd, _) = chain.accel_jacobians(&q, &qd, u, false);
    let mut out = vec![0.0; y.len()];
    out[..N].copy_from_slice(&qd);
    out[N..2 * N].copy_from_slice(&a);
    for (col, o) in y[2 * N..].chunks(2 * N).zip(out[2 * N..].chunks_mut(2 * N)) {
        let (pq, pv) = col.split_at(N);
        for j in 0..N {
            // p_q' = -(da/dq)^T p_v, p_v' = -(p_q + (da/dq')^T p_v).
            let (mut sq, mut sv) = (0.0, 0.0);
            for i in 0..N {
                sq += pv[i] * dq[i][j];
                sv += pv[i] * dqd[i][j];
            }
            o[j] = -sq;
            o[N + j] = -(pq[j] + sv);
        }
    }
    out
}

/// The torques of an arc as an array.
fn torques<const N: usize>(u: &[f64]) -> [f64; N] {
    std::array::from_fn(|j| u[j])
}

/// The joints whose torque changes between arc `k` and the next.
fn switching_joints(sched: &Schedule, k: usize) -> Vec<usize> {
    let arcs = sched.arcs();
    match arcs.get(k + 1) {
        Some(next) => (0..next.u.len())
            .filter(|&i| next.u[i] != arcs[k].u[i])
            .collect(),
        None => vec![],
    }
}

/// Integrates `y` along every arc of `sched` in RK4 steps of at most `dt`, calling
/// `visit(arc, t, arc_ends, y)` after every step.
fn integrate<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    mut y: Vec<f64>,
    dt: f64,
    mut visit: impl FnMut(usize, f64, bool, &[f64]),
) -> Vec<f64> {
    for (k, a) in sched.arcs().iter().enumerate() {
        let u = torques::<N>(&a.u);
        let n = crate::base::ode::steps_for(a.end - a.start, dt);
        let h = (a.end - a.start) / n as f64;
        for s in 0..n {
            y = rk4_vec(&y, h, |y| rhs(chain, y, &u));
            visit(k, a.start + (s + 1) as f64 * h, s + 1 == n, &y);
        }
    }
    y
}

/// h = M^-1 p_v at the state and costate of `y` (first column).
fn switching_functions<const N: usize>(chain: &impl Dynamics<N>, y: &[f64]) -> [f64; N] {
    let q: [f64; N] = std::array::from_fn(|i| y[i]);
    mass_inverse_times(&chain.mass_matrix_inverse(&q), &y[3 * N..4 * N])
}

/// M^-1 v: the switching functions of a costate's q' part v (and dx(T)/du along an
/// adjoint).
pub(crate) fn mass_inverse_times<const N: usize>(mi: &[[f64; N]; N], v: &[f64]) -> [f64; N] {
    std::array::from_fn(|i| (0..N).map(|j| mi[i][j] * v[j]).sum())
}

/// The arcs of each joint of a bang-bang schedule: signs (+1: u at its upper limit) and
/// switch times (s).
pub fn joint_arcs(sched: &Schedule) -> Vec<JointArcs> {
    let arcs = sched.arcs();
    (0..sched.dof())
        .map(|i| {
            let mut a = JointArcs {
                signs: vec![arcs[0].u[i].signum() as i8],
                switches: vec![],
            };
            for k in 0..arcs.len() {
                if switching_joints(sched, k).contains(&i) {
                    a.signs.push(arcs[k + 1].u[i].signum() as i8);
                    a.switches.push(arcs[k].end);
                }
            }
            a
        })
        .collect()
}

/// The initial costates that make every h_i vanish at u_i's switches with H(0) = 0:
/// with the state trajectory fixed by the schedule, p(t) = Psi(t) p(0), so the switch
/// conditions are linear in p(0); least squares on the normalised rows, H(0) = 0 exact
/// (minimum-norm where the rows leave p(0) free).
pub fn fit_costates<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: &State<[f64; N]>,
    dt: f64,
) -> Result<Vec<f64>> {
    let m = 2 * N;
    let mut y = vec![0.0; m + m * m];
    y[..N].copy_from_slice(&start.q);
    y[N..m].copy_from_slice(&start.qd);
    for c in 0..m {
        y[m + c * m + c] = 1.0;
    }
    let mut rows: Vec<Vec<f64>> = vec![];
    integrate(chain, sched, y, dt, |k, _, arc_ends, y| {
        if !arc_ends {
            return;
        }
        let q: [f64; N] = std::array::from_fn(|i| y[i]);
        let mi = chain.mass_matrix_inverse(&q);
        // h(t) = M^-1 p_v(t) with p(t) = Psi(t) p(0): column c of Psi gives h's column c.
        let cols: Vec<[f64; N]> = (0..m)
            .map(|c| mass_inverse_times(&mi, &y[m + c * m + N..m + (c + 1) * m]))
            .collect();
        for i in switching_joints(sched, k) {
            rows.push(cols.iter().map(|h| h[i]).collect());
        }
    });
    let a0 = &sched.arcs()[0].u;
    let acc = chain.accel(&start.q, &start.qd, &torques::<N>(a0));
    let f0: Vec<f64> = start.qd.iter().chain(acc.iter()).copied().collect();
    // min sum (r . p / |r|)^2 subject to f0 . p = -1, on the normalised rows themselves
    // (their Gram matrix would square their condition: the 6-link chain's switch rows
    // span singular values down to ~1e-7, which the Gram's SVD cut off at 1e-13 and
    // left the switching functions 1.5e-4 (relative) off zero at the switches). With
    // p = p_part + Z y, p_part = -f0 / |f0|^2 and Z an orthonormal basis of f0's
    // complement (a Householder reflection), the minimum-norm least-squares y gives the
    // minimum-norm p.
    let f0n2: f64 = f0.iter().map(|v| v * v).sum();
    if !f0n2.is_finite() || f0n2 <= 0.0 {
        return Err(Error::NoConvergence(
            "H(0) = 0 cannot hold: the state does not move at t = 0".into(),
        ));
    }
    let f0n = f0n2.sqrt();
    let mut hv = DVector::<f64>::from_vec(f0.clone());
    hv[0] += if f0[0] >= 0.0 { f0n } else { -f0n };
    let hh = hv.dot(&hv);
    let reflect = DMatrix::<f64>::identity(m, m) - (&hv * hv.transpose()) * (2.0 / hh);
    let z = reflect.columns(1, m - 1).into_owned();
    let p_part = DVector::<f64>::from_vec(f0.iter().map(|v| -v / f0n2).collect());
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::NoConvergence(
            "the costates' transition matrix is not finite".into(),
        ));
    }
    let mut r_mat = DMatrix::<f64>::zeros(rows.len(), m);
    for (k, r) in rows.iter().enumerate() {
        let nn = r.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-300);
        for i in 0..m {
            r_mat[(k, i)] = r[i] / nn;
        }
    }
    let sol = if rows.is_empty() {
        p_part
    } else {
        let a = &r_mat * &z;
        let b = -(&r_mat * &p_part);
        let y = a
            .svd(true, true)
            .solve(&b, 1e-13)
            .map_err(|e| Error::NoConvergence(format!("costate fit: {e}")))?;
        p_part + z * y
    };
    let p0: Vec<f64> = sol.iter().take(m).copied().collect();
    if p0.iter().any(|v| !v.is_finite()) {
        return Err(Error::NoConvergence(
            "the switches do not determine the costates".into(),
        ));
    }
    Ok(p0)
}

/// Checks the minimum principle along a bang-bang schedule from `start` to `goal`, with
/// the costates [`fit_costates`] gives (RK4 steps of at most [`CERTIFY_DT`]).
pub fn certify<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: &State<[f64; N]>,
    goal: &State<[f64; N]>,
) -> Result<Extremal> {
    let p0 = fit_costates(chain, sched, start, CERTIFY_DT)?;
    Ok(certify_with(chain, sched, start, goal, p0, CERTIFY_DT))
}

/// The certificate of a bang-bang schedule with the initial costates `p0`.
pub fn certify_with<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: &State<[f64; N]>,
    goal: &State<[f64; N]>,
    p0: Vec<f64>,
    dt: f64,
) -> Extremal {
    let m = 2 * N;
    let mut y = vec![0.0; 2 * m];
    y[..N].copy_from_slice(&start.q);
    y[N..m].copy_from_slice(&start.qd);
    y[m..].copy_from_slice(&p0);
    let t_final = sched.duration();
    let hamiltonian = |y: &[f64], u: &[f64; N]| -> f64 {
        let q: [f64; N] = std::array::from_fn(|i| y[i]);
        let qd: [f64; N] = std::array::from_fn(|i| y[N + i]);
        let a = chain.accel(&q, &qd, u);
        1.0 + (0..N)
            .map(|j| y[m + j] * qd[j] + y[m + N + j] * a[j])
            .sum::<f64>()
    };
    let mut hmax = hamiltonian(&y, &torques::<N>(&sched.arcs()[0].u)).abs();
    // (t, h, u) per step; |h_i| at each switch of u_i.
    let mut track: Vec<(f64, [f64; N], [f64; N])> = vec![];
    let h0 = switching_functions(chain, &y);
    let mut at_switch: Vec<(usize, f64)> = vec![];
    let mut limit_violations = 0;
    let lim = chain.position_limits();
    let arcs = sched.arcs();
    let y_end = integrate(chain, sched, y, dt, |k, t, arc_ends, y| {
        let h = switching_functions(chain, y);
        if arc_ends {
            for i in switching_joints(sched, k) {
                at_switch.push((i, h[i]));
            }
        }
        let u = torques::<N>(&arcs[k].u);
        // NaN-aware: a non-finite H anywhere reads as infinity and fails.
        let hk = hamiltonian(y, &u).abs();
        hmax = if hk.is_finite() {
            hmax.max(hk)
        } else {
            f64::INFINITY
        };
        track.push((t, h, u));
        if (0..N).any(|j| !(lim[j][0]..=lim[j][1]).contains(&y[j])) {
            limit_violations += 1;
        }
    });
    let scale: [f64; N] =
        std::array::from_fn(|i| track.iter().map(|s| s.1[i].abs()).fold(0.0, f64::max));
    let switch_residual_max = crate::base::ode::max_abs(
        &at_switch
            .iter()
            .map(|(i, h)| h / scale[*i].max(1e-300))
            .collect::<Vec<_>>(),
    );
    let joints = joint_arcs(sched);
    let switches: Vec<Vec<f64>> = joints.iter().map(|j| j.switches.clone()).collect();
    let near_switch = |i: usize, t: f64| switches[i].iter().any(|ts| (t - ts).abs() < 2.0 * dt);
    let (mut sign_violations, mut near_singular) = (0, 0);
    for (t, h, u) in &track {
        for i in 0..N {
            // u_i = -u_max sign(h_i): u_i h_i <= 0, up to the switch times' accuracy next
            // to a switch.
            if u[i] * h[i] > SIGN_TOL * scale[i] * chain.torque_limits()[i] {
                sign_violations += 1;
            }
            if h[i].abs() < 1e-7 * scale[i] && !near_switch(i, *t) && *t < t_final - dt {
                near_singular += 1;
            }
        }
    }
    let terminal_error = crate::base::ode::max_abs(
        &(0..N)
            .flat_map(|j| [y_end[j] - goal.q[j], y_end[N + j] - goal.qd[j]])
            .collect::<Vec<_>>(),
    );
    let n_switch: usize = switches.iter().map(Vec::len).sum();
    let consistent = sign_violations == 0 && near_singular == 0 && switch_residual_max < SWITCH_TOL;
    let structure = arcs::Arcs {
        joints,
        contacts: vec![],
        smooth: vec![],
        holds: vec![],
    }
    .structure();
    Extremal {
        structure,
        goal: goal.to_dynamic(),
        t_final,
        switches,
        p0,
        found: Found::Fit(Fit {
            redundant_switches: n_switch as i64 - (m as i64 - 1),
            certify_dt_s: dt,
            switching: std::iter::once((0.0, h0.to_vec()))
                .chain(track.iter().map(|(t, h, _)| (*t, h.to_vec())))
                .collect(),
        }),
        certificate: Certificate {
            hamiltonian_max_abs: hmax,
            switch_residual_max,
            sign_violations,
            near_singular_samples: near_singular,
            consistent,
            joint_limit_violations: limit_violations,
            terminal_error,
            optimal: consistent
                && limit_violations == 0
                && hmax < HAMILTONIAN_TOL
                && terminal_error < TERMINAL_TOL,
        },
    }
}

/// How far u_i h_i may rise above 0, relative to max |h_i| u_i,max: next to a switch the
/// sign of h_i is as good as the switch time (the exact solve's, to ~1e-10 s).
pub const SIGN_TOL: f64 = 1e-8;

/// Integrates state and costate from `start` with costates `p0`, the torques following
/// `signs` and switching where s_i h_i crosses zero (located by Brent's method inside an
/// RK4 step), on `n` equal steps to `t_final`. Returns the end and the switch times.
fn propagate<const N: usize>(
    chain: &impl Dynamics<N>,
    signs: &[Vec<i8>],
    start: &State<[f64; N]>,
    p0: &[f64],
    t_final: f64,
    n: usize,
) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut y: Vec<f64> = start.q.iter().chain(&start.qd).chain(p0).copied().collect();
    let mut arc = [0usize; N];
    let mut u: [f64; N] = std::array::from_fn(|i| signs[i][0] as f64 * chain.torque_limits()[i]);
    let mut switches = vec![vec![]; N];
    let step_len = t_final / n as f64;
    let mut t = 0.0;
    let mut h_old = switching_functions(chain, &y);
    for k in 0..n {
        let t_end = if k + 1 == n {
            t_final
        } else {
            (k + 1) as f64 * step_len
        };
        while t_end > t {
            let dt = t_end - t;
            let uu = u;
            let step = |tau: f64| rk4_vec(&y, tau, |y| rhs(chain, y, &uu));
            let y_new = step(dt);
            let h_new = switching_functions(chain, &y_new);
            let mut first: Option<(f64, usize)> = None;
            for i in 0..N {
                if arc[i] + 1 >= signs[i].len() {
                    continue;
                }
                let si = signs[i][arc[i]] as f64;
                let (g0, g1) = (si * h_old[i], si * h_new[i]);
                if g0 <= 0.0 && g1 > 0.0 {
                    let tau = crate::plan::indirect::pmp::locate(
                        |tau| si * switching_functions(chain, &step(tau))[i],
                        dt,
                        g0,
                        g1,
                    );
                    if first.is_none_or(|(b, _)| tau < b) {
                        first = Some((tau, i));
                    }
                }
            }
            match first {
                None => {
                    (y, h_old, t) = (y_new, h_new, t_end);
                }
                Some((tau, i)) => {
                    y = step(tau);
                    t += tau;
                    h_old = switching_functions(chain, &y);
                    switches[i].push(t);
                    arc[i] += 1;
                    u[i] = signs[i][arc[i]] as f64 * chain.torque_limits()[i];
                }
            }
        }
    }
    (y, switches)
}

/// Newton's method on the shooting problem of a structure: unknowns p(0) and T,
/// conditions x(T) = goal and H(0) = 0, the switches where the switching functions say
/// (forward-difference Jacobian). From the costates [`fit_costates`] gives and the exact
/// solve's T, it moves the switch times onto the zeros of h (the exact solve places them
/// to its own tolerance, ~1e-9 s). Returns p(0), the switch times and T.
pub fn shoot<const N: usize>(
    chain: &impl Dynamics<N>,
    signs: &[Vec<i8>],
    start: &State<[f64; N]>,
    goal: &State<[f64; N]>,
    p0: &[f64],
    t_final: f64,
    dt: f64,
) -> Result<(Vec<f64>, Vec<Vec<f64>>, f64)> {
    let m = 2 * N;
    let n = crate::base::ode::steps_for(t_final, dt);
    let u0: [f64; N] = std::array::from_fn(|i| signs[i][0] as f64 * chain.torque_limits()[i]);
    let a0 = chain.accel(&start.q, &start.qd, &u0);
    let f0: Vec<f64> = start.qd.iter().chain(a0.iter()).copied().collect();
    let complete = |sw: &[Vec<f64>]| (0..N).all(|i| sw[i].len() + 1 == signs[i].len());
    let residual = |z: &[f64]| -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
        let (y, sw) = propagate(chain, signs, start, &z[..m], z[m], n);
        if !complete(&sw) || y.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut r: Vec<f64> = (0..N)
            .map(|j| y[j] - goal.q[j])
            .chain((0..N).map(|j| y[N + j] - goal.qd[j]))
            .collect();
        r.push(1.0 + (0..m).map(|i| z[i] * f0[i]).sum::<f64>());
        Some((r, sw))
    };
    let norm = |r: &[f64]| crate::base::ode::max_abs(r);
    let mut z: Vec<f64> = p0.iter().copied().chain([t_final]).collect();
    let fail = |why: &str| Error::NoConvergence(format!("shooting from the exact solve: {why}"));
    let (mut r, mut sw) = residual(&z).ok_or_else(|| fail("the structure is not followed"))?;
    for _ in 0..SHOOT_ITERATIONS {
        if norm(&r) < SHOOT_TOL {
            return Ok((z[..m].to_vec(), sw, z[m]));
        }
        let mut jac = DMatrix::<f64>::zeros(m + 1, m + 1);
        for c in 0..=m {
            let e = 1e-7 * z[c].abs().max(1e-3);
            let mut zc = z.clone();
            zc[c] += e;
            let (rc, _) =
                residual(&zc).ok_or_else(|| fail("a Jacobian column leaves the structure"))?;
            for k in 0..=m {
                jac[(k, c)] = (rc[k] - r[k]) / e;
            }
        }
        let dz = jac
            .lu()
            .solve(&-DVector::from_vec(r.clone()))
            .ok_or_else(|| fail("singular Jacobian"))?;
        // Halve the step until the residual falls.
        let mut s = 1.0;
        loop {
            let zt: Vec<f64> = z.iter().zip(dz.iter()).map(|(a, d)| a + s * d).collect();
            match residual(&zt) {
                Some((rt, swt)) if norm(&rt) < norm(&r) => {
                    (z, r, sw) = (zt, rt, swt);
                    break;
                }
                _ if s > 1e-3 => s *= 0.5,
                _ => return Err(fail(&format!("stalled at residual {:.1e}", norm(&r)))),
            }
        }
    }
    if norm(&r) < SHOOT_TOL {
        Ok((z[..m].to_vec(), sw, z[m]))
    } else {
        Err(fail(&format!(
            "residual {:.1e} after {SHOOT_ITERATIONS} iterations",
            norm(&r)
        )))
    }
}

/// Shooting stops at this max |residual| (rad, rad/s, and H).
pub const SHOOT_TOL: f64 = 1e-10;
const SHOOT_ITERATIONS: usize = 12;

/// The certificate's RK4 step for `sched` (s): [`CERTIFY_DT`], halved while the model's
/// replay misses `goal` by more than TERMINAL_TOL / 10 and keeps converging
/// ([`replay::converged_dense_check`]). The 2- and 3-link motions keep 1e-4; the 6-link
/// chain's light wrist misses by 1.4e-7 at 1e-4 and certifies at 1.25e-5.
pub fn certify_dt<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: &State<[f64; N]>,
    goal: &State<[f64; N]>,
) -> f64 {
    replay::converged_dense_check(CERTIFY_DT, TERMINAL_TOL / 10.0, |dt| {
        replay::dense_check(chain, &[], &[], sched, *start, *goal, dt)
    })
    .1
}

/// The certified extremal of a bang-bang schedule solved exactly (switch times to the
/// exact solve's tolerance), at the step [`certify_dt`] chooses: the costates fitted
/// ([`fit_costates`]) and the minimum principle checked along the schedule with them
/// ([`certify_with`]); where that fails, the switches moved onto the zeros of h by
/// [`shoot`] and the principle checked along the shot schedule.
pub fn extremal<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: &State<[f64; N]>,
    goal: &State<[f64; N]>,
) -> Result<(Schedule, Extremal)> {
    let joints = joint_arcs(sched);
    let signs: Vec<Vec<i8>> = joints.iter().map(|j| j.signs.clone()).collect();
    let dt = certify_dt(chain, sched, start, goal);
    let p0 = fit_costates(chain, sched, start, dt)?;
    let fitted = certify_with(chain, sched, start, goal, p0.clone(), dt);
    let (sched, mut e) = if fitted.certificate.optimal {
        (sched.clone(), fitted)
    } else {
        let (p0, switches, t_final) = shoot(chain, &signs, start, goal, &p0, sched.duration(), dt)?;
        let shot =
            arcs::bang_bang_schedule(chain, &arcs::with_switches(&joints, &switches), t_final)?;
        let e = certify_with(chain, &shot, start, goal, p0, dt);
        (shot, e)
    };
    // The switching functions shown with the plan lie on the prediction's steps.
    if dt != CERTIFY_DT {
        let fine = certify_with(chain, &sched, start, goal, e.p0.clone(), CERTIFY_DT);
        if let (Found::Fit(f), Found::Fit(g)) = (&mut e.found, fine.found) {
            f.switching = g.switching;
        }
    }
    Ok((sched, e))
}
