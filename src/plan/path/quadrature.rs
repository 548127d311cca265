//! The motion time T = integral of dlambda / mu (eq. 3.9) over the profile.

use super::integrate::{hermite, Piece, Solver, TINY};
use crate::base::dynamics::Dynamics;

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

/// The profile's time and what the solution reports along it.
pub(super) struct MotionTime {
    /// (lambda, mu, t) at each profile node.
    pub(super) samples: Vec<(f64, f64, f64)>,
    /// T (s).
    pub(super) time: f64,
    /// Time during which a torque is within 1e-6 of its limit (s).
    pub(super) saturated_time: f64,
    /// Times where the schedule may be cut (s): the joins of the profile's pieces.
    pub(super) junctions: Vec<f64>,
}

/// T: per interval of each piece, Gauss-Legendre on the cubic Hermite of x, with the
/// square-root substitution at a rest end. Saturation at the nodes, weighted by time.
pub(super) fn motion_time<M: Dynamics<N>, const N: usize>(
    sv: &Solver<M, N>,
    pieces: &[Piece],
) -> MotionTime {
    let chain = sv.chain;
    let mut samples: Vec<(f64, f64, f64)> = Vec::new();
    let mut time = 0.0;
    let mut sat_time = 0.0;
    let mut junctions = Vec::new();
    let mut cursor = 0usize;
    for (k, p) in pieces.iter().enumerate() {
        // The fallback's stages join without a switch: no cut in the schedule there.
        if k > 0 && !(p.given && pieces[k - 1].given) {
            junctions.push(time);
        }
        for w in p.nodes.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b.l <= a.l {
                continue;
            }
            samples.push((a.l, a.x.max(0.0).sqrt(), time));
            // The grid node at n.l, if any: pieces run node to node, so look next to the
            // last one found before searching.
            let mut node_at = |l: f64| -> Option<usize> {
                for k in [cursor, cursor + 1] {
                    if sv.nodes.get(k) == Some(&l) {
                        cursor = k;
                        return Some(k);
                    }
                }
                let k = sv.nodes.binary_search_by(|v| v.total_cmp(&l)).ok()?;
                cursor = k;
                Some(k)
            };
            let ka = node_at(a.l);
            // The cubic Hermite of x, not clipped to the limit curve between the nodes:
            // clipping it at the quadrature points changes T by at most 4.4e-13 s at grid
            // 250 and 2.7e-14 s at 1000 on the shipped 2-, 3- and 6-link paths (whose T
            // changes by 1e-7 from grid 1000 to 16000), and by 5.4e-9 T at most on the
            // random paths of tests/phase.rs, for a fifth of a pass's time.
            let dt: f64 = quad_points(a.l, b.l, a.x <= TINY, b.x <= TINY && a.x > TINY)
                .iter()
                .map(|(l, wt)| wt / hermite(&a, &b, *l).max(0.0).sqrt())
                .sum();
            time += dt;
            let c = match ka {
                Some(k) => sv.cr[k],
                None => sv.co(a.l, false),
            };
            let mu = a.x.max(0.0).sqrt();
            let (lo, hi) = c.accel_bounds(&chain.torque_limits(), mu);
            let a = if p.given {
                0.5 * a.s
            } else if p.slide {
                0.5 * (lo + hi)
            } else if p.accel {
                hi
            } else {
                lo
            };
            let u = c.torque(a, mu);
            if (0..N).any(|i| u[i].abs() >= chain.torque_limits()[i] * (1.0 - 1e-6)) {
                sat_time += dt;
            }
        }
    }
    if let Some(n) = pieces.last().and_then(|p| p.nodes.last()) {
        samples.push((n.l, n.x.max(0.0).sqrt(), time));
    }
    MotionTime {
        samples,
        time,
        saturated_time: sat_time,
        junctions,
    }
}
