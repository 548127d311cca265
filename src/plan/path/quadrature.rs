//! The motion time T = integral of dlambda / mu (eq. 3.9) over the profile.

#[allow(unused_imports)]
use super::*;

/// 3-point Gauss-Legendre on [0, 1] (exact for degree 5).
pub(super) const GL: [(f64, f64); 3] = [
    (0.112_701_665_379_258_3, 5.0 / 18.0),
    (0.5, 8.0 / 18.0),
    (0.887_298_334_620_741_7, 5.0 / 18.0),
];

/// Quadrature points (lambda, weight) for integral of g dlambda / sqrt(x) over [a, b]
/// where x may vanish at an end: substitution lambda = a + (b - a) s^2 (or from b),
/// which removes the 1/sqrt singularity of a motion from or to rest.
pub(super) fn quad_points(a: f64, b: f64, zero_at_a: bool, zero_at_b: bool) -> [(f64, f64); 3] {
    let h = b - a;
    GL.map(|(s, w)| {
        if zero_at_a {
            (a + h * s * s, w * 2.0 * h * s)
        } else if zero_at_b {
            (b - h * s * s, w * 2.0 * h * s)
        } else {
            (a + h * s, w * h)
        }
    })
}
