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
}
