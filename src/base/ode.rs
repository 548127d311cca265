//! Fixed-step Runge-Kutta 4: the one integrator behind the reference engine and the planners.

/// One classical RK4 step of `y' = f(y)` with step `h`.
#[inline]
pub fn rk4<const D: usize>(
    y: &[f64; D],
    h: f64,
    mut f: impl FnMut(&[f64; D]) -> [f64; D],
) -> [f64; D] {
    let axpy = |a: &[f64; D], s: f64, b: &[f64; D]| -> [f64; D] {
        std::array::from_fn(|i| a[i] + s * b[i])
    };
    let k1 = f(y);
    let k2 = f(&axpy(y, 0.5 * h, &k1));
    let k3 = f(&axpy(y, 0.5 * h, &k2));
    let k4 = f(&axpy(y, h, &k3));
    std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// One classical RK4 step of q'' = a(q, q') with step `h`, in any [`Real`] (for exact
/// derivatives of a step by AD).
#[inline]
pub fn rk4_second_order<T: crate::base::dual::Real, const N: usize>(
    q: &[T; N],
    qd: &[T; N],
    h: T,
    mut a: impl FnMut(&[T; N], &[T; N]) -> [T; N],
) -> ([T; N], [T; N]) {
    let half = h * 0.5;
    let axpy =
        |x: &[T; N], s: T, y: &[T; N]| -> [T; N] { std::array::from_fn(|i| x[i] + s * y[i]) };
    let k1v = a(q, qd);
    let (q2, v2) = (axpy(q, half, qd), axpy(qd, half, &k1v));
    let k2v = a(&q2, &v2);
    let (q3, v3) = (axpy(q, half, &v2), axpy(qd, half, &k2v));
    let k3v = a(&q3, &v3);
    let (q4, v4) = (axpy(q, h, &v3), axpy(qd, h, &k3v));
    let k4v = a(&q4, &v4);
    let sixth = h * (1.0 / 6.0);
    let qn = std::array::from_fn(|i| q[i] + sixth * (qd[i] + v2[i] * 2.0 + v3[i] * 2.0 + v4[i]));
    let vn =
        std::array::from_fn(|i| qd[i] + sixth * (k1v[i] + k2v[i] * 2.0 + k3v[i] * 2.0 + k4v[i]));
    (qn, vn)
}

/// One step of Butcher's 7-stage, 6th-order explicit Runge-Kutta method (1964), for
/// the shooting method's state-costate system: ~7x the accuracy per evaluation of RK4 at
/// the step sizes used there.
#[inline]
pub fn rk6<const D: usize>(
    y: &[f64; D],
    h: f64,
    mut f: impl FnMut(&[f64; D]) -> [f64; D],
) -> [f64; D] {
    #[inline(always)]
    fn comb<const D: usize, const M: usize>(
        y: &[f64; D],
        h: f64,
        ks: [&[f64; D]; M],
        a: [f64; M],
    ) -> [f64; D] {
        let mut out = *y;
        for m in 0..M {
            let s = h * a[m];
            for i in 0..D {
                out[i] += s * ks[m][i];
            }
        }
        out
    }
    let k1 = f(y);
    let k2 = f(&comb(y, h, [&k1], [1.0 / 3.0]));
    let k3 = f(&comb(y, h, [&k2], [2.0 / 3.0]));
    let k4 = f(&comb(
        y,
        h,
        [&k1, &k2, &k3],
        [1.0 / 12.0, 1.0 / 3.0, -1.0 / 12.0],
    ));
    let k5 = f(&comb(
        y,
        h,
        [&k1, &k2, &k3, &k4],
        [-1.0 / 16.0, 9.0 / 8.0, -3.0 / 16.0, -3.0 / 8.0],
    ));
    let k6 = f(&comb(
        y,
        h,
        [&k2, &k3, &k4, &k5],
        [9.0 / 8.0, -3.0 / 8.0, -3.0 / 4.0, 0.5],
    ));
    let k7 = f(&comb(
        y,
        h,
        [&k1, &k2, &k3, &k4, &k6],
        [
            9.0 / 44.0,
            -9.0 / 11.0,
            63.0 / 44.0,
            18.0 / 11.0,
            -16.0 / 11.0,
        ],
    ));
    comb(
        y,
        h,
        [&k1, &k3, &k4, &k5, &k6, &k7],
        [
            11.0 / 120.0,
            27.0 / 40.0,
            27.0 / 40.0,
            -4.0 / 15.0,
            -4.0 / 15.0,
            11.0 / 120.0,
        ],
    )
}

/// max |v_i|, or infinity if any entry is not finite (so NaN never reads as converged).
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m: f64, x| {
        if x.is_finite() {
            m.max(x.abs())
        } else {
            f64::INFINITY
        }
    })
}

/// Number of equal steps no longer than `dt` that cover `len` (at least one).
#[inline]
pub fn steps_for(len: f64, dt: f64) -> usize {
    ((len / dt) * (1.0 - 1e-12)).ceil().max(1.0) as usize
}

#[cfg(test)]
mod tests {
    #[test]
    fn rk4_is_fourth_order_on_a_harmonic_oscillator() {
        // y'' = -y from (1, 0) to t = 1: error must fall 16x when h halves.
        let err = |n: usize| {
            let h = 1.0 / n as f64;
            let mut y = [1.0, 0.0];
            for _ in 0..n {
                y = super::rk4(&y, h, |y| [y[1], -y[0]]);
            }
            (y[0] - 1f64.cos()).abs()
        };
        let ratio = err(20) / err(40);
        assert!((14.0..18.0).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn rk6_is_sixth_order_on_a_nonlinear_pendulum() {
        // theta'' = -sin(theta), against RK4 at a 100x smaller step as the truth.
        let f = |y: &[f64; 2]| [y[1], -y[0].sin()];
        let mut truth = [2.0, 0.0];
        for _ in 0..20000 {
            truth = super::rk4(&truth, 1e-4, f);
        }
        let err = |n: usize| {
            let h = 2.0 / n as f64;
            let mut y = [2.0, 0.0];
            for _ in 0..n {
                y = super::rk6(&y, h, f);
            }
            (y[0] - truth[0]).abs().max((y[1] - truth[1]).abs())
        };
        let ratio = err(20) / err(40);
        // 2^6 = 64 for a 6th-order method.
        assert!(
            (50.0..80.0).contains(&ratio),
            "ratio {ratio}, errors {} {}",
            err(20),
            err(40)
        );
    }
}
