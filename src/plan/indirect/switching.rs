//! Second, independent method: switching-time optimisation for a given arc structure.
//!
//! Unknowns: the switch times of u1 and u2 and T; only the state is integrated. With
//! `m` unknowns and the 4 terminal conditions x(T) = goal, `m - 4` degrees of freedom
//! remain. For none (square system) Newton solves x(T) = goal. For one, the minimum of
//! T on the solution curve is where the Lagrange condition holds: grad T = -J^T lambda
//! with T's gradient (0, ..., 0, 1), i.e. the 4x4 Jacobian of x(T) with respect to the
//! switch times alone is singular. Newton solves [x(T) - goal, det J_s] = 0. Shares no
//! code with the shooting method but the model and RK4.

use crate::base::model::Chain;
use crate::base::ode::rk4;
use crate::error::{Error, Result};
use crate::plan::common::structure::{Goal, Structure};
use nalgebra::{DMatrix, DVector, Matrix4};
use rayon::prelude::*;

/// Default RK4 step (s): the state error at T is ~1e-11 (RK4 with steps cut at the
/// switches: 2.3e-10 at 1e-3, falling 16x per halving, so ~1.4e-11 here).
pub const DEFAULT_DT: f64 = 5e-4;

/// A solution of the switching-time problem.
#[derive(Clone, Debug)]
pub struct SwitchingSolution {
    pub t_final: f64,
    pub switches: [Vec<f64>; 2],
    /// max |x(T) - goal|.
    pub terminal_error: f64,
    pub iterations: usize,
}

struct Problem<'a> {
    chain: &'a Chain<2>,
    s: &'a Structure,
    goal: [f64; 4],
    n: usize,
}

impl Problem<'_> {
    fn split(&self, z: &[f64]) -> ([Vec<f64>; 2], f64) {
        let k1 = self.s.switches(0);
        let k2 = self.s.switches(1);
        ([z[..k1].to_vec(), z[k1..k1 + k2].to_vec()], z[k1 + k2])
    }

    /// x(T) for switch times and T in z; None if the switches are not ordered in (0, T).
    fn terminal(&self, z: &[f64]) -> Option<[f64; 4]> {
        let (sw, t_final) = self.split(z);
        for v in &sw {
            let mut last = 0.0;
            for &t in v {
                if !(t > last && t < t_final) {
                    return None;
                }
                last = t;
            }
        }
        let mut events: Vec<(f64, usize)> = sw
            .iter()
            .enumerate()
            .flat_map(|(i, v)| v.iter().map(move |&t| (t, i)))
            .collect();
        events.sort_by(|a, b| a.0.total_cmp(&b.0));
        let sign = |i: usize, k: usize| self.s.u[i][k] as f64 * self.chain.umax[i];
        let mut arc = [0usize; 2];
        let mut u = [sign(0, 0), sign(1, 0)];
        let mut x = [0.0; 4];
        let mut t = 0.0;
        let mut ev = events.iter().peekable();
        let h = t_final / self.n as f64;
        let f = |x: &[f64; 4], u: &[f64; 2]| crate::base::model::xdot(self.chain, x, u);
        for k in 0..self.n {
            let t_end = if k + 1 == self.n {
                t_final
            } else {
                (k + 1) as f64 * h
            };
            while let Some(&&(te, i)) = ev.peek() {
                if te >= t_end {
                    break;
                }
                let uu = u;
                x = rk4(&x, te - t, |x| f(x, &uu));
                t = te;
                arc[i] += 1;
                u[i] = sign(i, arc[i]);
                ev.next();
            }
            let uu = u;
            x = rk4(&x, t_end - t, |x| f(x, &uu));
            t = t_end;
        }
        Some(x)
    }

    fn g(&self, z: &[f64]) -> Option<[f64; 4]> {
        self.terminal(z)
            .map(|x| std::array::from_fn(|i| x[i] - self.goal[i]))
    }

    /// 4 x m Jacobian of x(T) by central differences.
    fn jacobian(&self, z: &[f64], d: f64) -> Option<DMatrix<f64>> {
        let m = z.len();
        // The columns in parallel: each is two integrations of the whole motion.
        let cols: Vec<([f64; 4], [f64; 4])> = (0..m)
            .into_par_iter()
            .map(|c| {
                let mut zp = z.to_vec();
                let mut zm = z.to_vec();
                zp[c] += d;
                zm[c] -= d;
                Some((self.terminal(&zp)?, self.terminal(&zm)?))
            })
            .collect::<Option<_>>()?;
        let mut j = DMatrix::zeros(4, m);
        for (c, (a, b)) in cols.iter().enumerate() {
            for r in 0..4 {
                j[(r, c)] = (a[r] - b[r]) / (2.0 * d);
            }
        }
        Some(j)
    }

    /// The equations: x(T) - goal, and for one free parameter det of the switch-time
    /// Jacobian, normalised by its column norms.
    fn equations(&self, z: &[f64]) -> Option<Vec<f64>> {
        let mut r = self.g(z)?.to_vec();
        if z.len() == 5 {
            let j = self.jacobian(z, 1e-5)?;
            let js = Matrix4::from_fn(|a, b| j[(a, b)]);
            let scale: f64 = (0..4).map(|c| js.column(c).norm()).product();
            r.push(js.determinant() / scale);
        }
        Some(r)
    }
}

/// Minimises T over the switch times of structure `s`, from a guess.
pub fn solve(
    chain: &Chain<2>,
    goal: &Goal,
    s: &Structure,
    switches: &[Vec<f64>; 2],
    t_final: f64,
    dt: f64,
) -> Result<SwitchingSolution> {
    let m = s.switches(0) + s.switches(1) + 1;
    if !(4..=5).contains(&m) {
        return Err(Error::NotCertified(format!(
            "{s}: the switching-time method handles 0 or 1 free parameters; this structure has {}",
            m as i64 - 4
        )));
    }
    if switches[0].len() != s.switches(0) || switches[1].len() != s.switches(1) {
        return Err(Error::invalid(
            "switching",
            "switches",
            format!("{switches:?}"),
            format!("{s} needs {} and {} switches", s.switches(0), s.switches(1)),
        ));
    }
    let p = Problem {
        chain,
        s,
        goal: goal.state(),
        n: crate::base::ode::steps_for(t_final, dt),
    };
    let mut z: Vec<f64> = switches
        .iter()
        .flatten()
        .copied()
        .chain([t_final])
        .collect();
    let bad = |why: &str| Error::NoConvergence(format!("switching-time method, {s}: {why}"));
    let mut r = p
        .equations(&z)
        .ok_or_else(|| bad("the guess has switches outside (0, T)"))?;
    let mut iterations = 0;
    // Stop at 1e-12 on x(T) and the normalised determinant (Newton converges
    // quadratically here; the last step typically lands below 1e-13).
    while crate::base::ode::max_abs(&r) > 1e-12 {
        iterations += 1;
        if iterations > 30 {
            return Err(bad(&format!("no convergence, residual {:?}", r)));
        }
        let d = 1e-6;
        let cols: Vec<Vec<f64>> = (0..m)
            .into_par_iter()
            .map(|c| {
                let mut zc = z.clone();
                zc[c] += d;
                p.equations(&zc)
            })
            .collect::<Option<_>>()
            .ok_or_else(|| bad("a perturbed guess leaves (0, T)"))?;
        let mut jac = DMatrix::zeros(m, m);
        for (c, rc) in cols.iter().enumerate() {
            for i in 0..m {
                jac[(i, c)] = (rc[i] - r[i]) / d;
            }
        }
        let dz = jac
            .lu()
            .solve(&(-DVector::from_vec(r.clone())))
            .ok_or_else(|| bad("singular Jacobian"))?;
        let r0 = crate::base::ode::max_abs(&r);
        let mut alpha = 1.0;
        loop {
            let zt: Vec<f64> = z
                .iter()
                .zip(dz.iter())
                .map(|(a, b)| a + alpha * b)
                .collect();
            if let Some(rt) = p.equations(&zt) {
                if crate::base::ode::max_abs(&rt) < r0 {
                    z = zt;
                    r = rt;
                    break;
                }
            }
            alpha *= 0.5;
            if alpha < 1e-6 {
                return Err(bad("line search failed"));
            }
        }
    }
    let (sw, t) = p.split(&z);
    let terminal_error = p.g(&z).expect("converged point is valid").to_vec();
    let terminal_error = crate::base::ode::max_abs(&terminal_error);
    Ok(SwitchingSolution {
        t_final: t,
        switches: sw,
        terminal_error,
        iterations,
    })
}
