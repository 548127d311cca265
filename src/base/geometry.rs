//! Obstacles in the arm's plane (m). Engines turn them into their own colliders.

use crate::base::dual::Real;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// A static obstacle in the plane of the arm.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "shape", rename_all = "lowercase", deny_unknown_fields)]
pub enum Obstacle {
    /// A disc (m).
    Circle { center_m: [f64; 2], radius_m: f64 },
    /// A convex polygon, vertices counter-clockwise (m).
    Polygon { vertices_m: Vec<[f64; 2]> },
}

impl Obstacle {
    /// Checks the shape; `ctx` names the obstacle in errors (e.g. "scenarios/x.toml: obstacles[2]").
    pub fn validate(&self, ctx: &str) -> Result<()> {
        match self {
            Obstacle::Circle { center_m, radius_m } => {
                if !(center_m.iter().all(|v| v.is_finite())) {
                    return Err(Error::invalid(
                        ctx,
                        "center_m",
                        format!("{center_m:?}"),
                        "must be finite",
                    ));
                }
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return Err(Error::invalid(
                        ctx,
                        "radius_m",
                        radius_m,
                        "must be finite and > 0",
                    ));
                }
            }
            Obstacle::Polygon { vertices_m } => {
                if vertices_m.len() < 3 || vertices_m.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(Error::invalid(
                        ctx,
                        "vertices_m",
                        format!("{vertices_m:?}"),
                        "needs at least 3 finite vertices",
                    ));
                }
                let n = vertices_m.len();
                for i in 0..n {
                    let (a, b, c) = (
                        vertices_m[i],
                        vertices_m[(i + 1) % n],
                        vertices_m[(i + 2) % n],
                    );
                    let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
                    if cross <= 0.0 {
                        return Err(Error::invalid(
                            ctx,
                            "vertices_m",
                            format!("{vertices_m:?}"),
                            "must be convex and counter-clockwise",
                        ));
                    }
                }
                // Left turns alone admit a star (a pentagram turns left at every vertex
                // and goes round twice): a convex polygon's turns add up to one turn.
                let turning: f64 = (0..n)
                    .map(|i| {
                        let (a, b, c) = (
                            vertices_m[i],
                            vertices_m[(i + 1) % n],
                            vertices_m[(i + 2) % n],
                        );
                        let (u, v) = (sub(b, a), sub(c, b));
                        cross(u, v).atan2(dot(u, v))
                    })
                    .sum();
                if (turning - std::f64::consts::TAU).abs() > 1e-6 {
                    return Err(Error::invalid(
                        ctx,
                        "vertices_m",
                        format!("{vertices_m:?}"),
                        "must be convex and counter-clockwise (it winds round more than once)",
                    ));
                }
            }
        }
        Ok(())
    }
}

fn sub<T: Real>(a: [T; 2], b: [T; 2]) -> [T; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
fn dot<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[0] + a[1] * b[1]
}
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}
fn val(p: [impl Real; 2]) -> [f64; 2] {
    [p[0].val(), p[1].val()]
}
fn cst<T: Real>(p: [f64; 2]) -> [T; 2] {
    [T::cst(p[0]), T::cst(p[1])]
}
/// |v|, with zero derivatives at v = 0 (where the distance has a cone).
fn norm<T: Real>(v: [T; 2]) -> T {
    let n2 = dot(v, v);
    if n2.val() > 0.0 {
        n2.sqrt()
    } else {
        T::cst(0.0)
    }
}

/// Distance from point `p` to segment `a`-`b` (m).
pub fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    point_segment_distance_real(p, a, b)
}

/// [`point_segment_distance`] in any [`Real`]: the clamped projection's parameter is
/// differentiated where it is interior and constant where clamped, which is the
/// distance's own derivative (C1 away from the segment).
pub fn point_segment_distance_real<T: Real>(p: [T; 2], a: [T; 2], b: [T; 2]) -> T {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2.val() > 0.0 {
        let t = dot(sub(p, a), ab) / l2;
        if t.val() < 0.0 {
            T::cst(0.0)
        } else if t.val() > 1.0 {
            T::cst(1.0)
        } else {
            t
        }
    } else {
        T::cst(0.0)
    };
    norm(sub(p, [a[0] + t * ab[0], a[1] + t * ab[1]]))
}

/// Whether segments `a`-`b` and `c`-`d` share a point: a proper crossing, or an end of
/// one lying on the other (collinear segments only where they overlap).
fn segments_intersect(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let (d1, d2) = (cross(sub(b, a), sub(c, a)), cross(sub(b, a), sub(d, a)));
    let (d3, d4) = (cross(sub(d, c), sub(a, c)), cross(sub(d, c), sub(b, c)));
    // p, known to be on the line through s-t: whether it lies between them.
    let within = |s: [f64; 2], t: [f64; 2], p: [f64; 2]| {
        (0..2).all(|i| p[i] >= s[i].min(t[i]) && p[i] <= s[i].max(t[i]))
    };
    (d1 * d2 < 0.0 && d3 * d4 < 0.0)
        || (d1 == 0.0 && within(a, b, c))
        || (d2 == 0.0 && within(a, b, d))
        || (d3 == 0.0 && within(c, d, a))
        || (d4 == 0.0 && within(c, d, b))
}

/// Signed distance from the capsule of radius `r` around segment `a`-`b` to the
/// obstacle (m): positive = clear by that much, negative = penetration depth.
/// Exact for circles; for convex polygons exact when clear and the separating-axis
/// penetration depth when overlapping.
pub fn capsule_clearance(a: [f64; 2], b: [f64; 2], r: f64, o: &Obstacle) -> f64 {
    capsule_clearance_real(a, b, r, o)
}

/// [`capsule_clearance`] in any [`Real`], for exact derivatives (AD) of the clearance.
///
/// The value is the exact signed distance. Its witness features (which pair of features
/// is closest, or which separating axis gives the depth) are chosen at the value, and the
/// derivatives are those of that smooth piece: by the envelope theorem, the derivative
/// of the distance wherever the witness is unique. For circles that is everywhere off
/// the segment (the distance is C1 there); for polygons the pieces meet with kinks
/// where two witnesses tie (a link parallel to an edge), which an NLP solver crosses.
pub fn capsule_clearance_real<T: Real>(a: [T; 2], b: [T; 2], r: f64, o: &Obstacle) -> T {
    match o {
        Obstacle::Circle { center_m, radius_m } => {
            point_segment_distance_real(cst(*center_m), a, b) - T::cst(radius_m + r)
        }
        Obstacle::Polygon { vertices_m: v } => {
            let n = v.len();
            let (af, bf) = (val(a), val(b));
            let inside =
                |p: [f64; 2]| (0..n).all(|i| cross(sub(v[(i + 1) % n], v[i]), sub(p, v[i])) >= 0.0);
            let crosses = (0..n).any(|i| segments_intersect(af, bf, v[i], v[(i + 1) % n]));
            if inside(af) || inside(bf) || crosses {
                // Overlap along every candidate axis: the polygon's edge normals and the
                // segment's normal; the smallest is the penetration depth.
                let depth_along = |ax: [T; 2]| -> Option<T> {
                    let len = norm(ax);
                    if len.val() == 0.0 {
                        return None;
                    }
                    let ax = [ax[0] / len, ax[1] / len];
                    let proj: Vec<T> = v.iter().map(|p| dot(cst(*p), ax)).collect();
                    let lo = proj
                        .iter()
                        .copied()
                        .min_by(|x, y| x.val().total_cmp(&y.val()));
                    let hi = proj
                        .iter()
                        .copied()
                        .max_by(|x, y| x.val().total_cmp(&y.val()));
                    let (plo, phi) = (lo?, hi?);
                    let (sa, sb) = (dot(a, ax), dot(b, ax));
                    let (smin, smax) = if sa.val() <= sb.val() {
                        (sa, sb)
                    } else {
                        (sb, sa)
                    };
                    // How far the segment must move along the axis to separate.
                    let (x, y) = (phi - smin, smax - plo);
                    Some(if x.val() <= y.val() { x } else { y })
                };
                let ab = sub(b, a);
                let mut depth: Option<T> = None;
                let axes = (0..n)
                    .map(|i| {
                        let e = sub(v[(i + 1) % n], v[i]);
                        cst([e[1], -e[0]])
                    })
                    .chain(std::iter::once([-ab[1], ab[0]]));
                for ax in axes {
                    if let Some(d) = depth_along(ax) {
                        if depth.is_none_or(|m| d.val() < m.val()) {
                            depth = Some(d);
                        }
                    }
                }
                -depth.unwrap_or(T::cst(f64::INFINITY)) - T::cst(r)
            } else {
                // Clear: the nearest of the feature pairs (segment ends to edges,
                // vertices to the segment).
                let mut best: Option<T> = None;
                let mut take = |d: T| {
                    if best.is_none_or(|m| d.val() < m.val()) {
                        best = Some(d);
                    }
                };
                for i in 0..n {
                    let (c, e) = (cst(v[i]), cst(v[(i + 1) % n]));
                    take(point_segment_distance_real(a, c, e));
                    take(point_segment_distance_real(b, c, e));
                    take(point_segment_distance_real(c, a, b));
                    take(point_segment_distance_real(e, a, b));
                }
                best.expect("a polygon has vertices") - T::cst(r)
            }
        }
    }
}

/// Smallest signed clearance between the arm's link capsules and the obstacles (m):
/// `joints` are the joint positions and the tip, `radii` one capsule radius per link.
pub fn arm_clearance(joints: &[[f64; 2]], radii: &[f64], obstacles: &[Obstacle]) -> Option<f64> {
    if obstacles.is_empty() {
        return None;
    }
    let mut m = f64::INFINITY;
    for (k, r) in radii.iter().enumerate() {
        for o in obstacles {
            m = m.min(capsule_clearance(joints[k], joints[k + 1], *r, o));
        }
    }
    Some(m)
}

/// The outline of an obstacle as a closed polyline (m), for drawing.
pub fn outline(o: &Obstacle) -> Vec<[f64; 2]> {
    match o {
        Obstacle::Circle {
            center_m: c,
            radius_m: r,
        } => (0..=64)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 64.0;
                [c[0] + r * a.cos(), c[1] + r * a.sin()]
            })
            .collect(),
        Obstacle::Polygon { vertices_m } => {
            let mut v = vertices_m.clone();
            v.push(vertices_m[0]);
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_clearance_of_circle_and_square() {
        let c = Obstacle::Circle {
            center_m: [0.5, 0.2],
            radius_m: 0.1,
        };
        // Segment along x from 0 to 1: the centre is 0.2 above it.
        assert!((capsule_clearance([0.0, 0.0], [1.0, 0.0], 0.03, &c) - 0.07).abs() < 1e-15);
        let sq = Obstacle::Polygon {
            vertices_m: vec![[0.4, 0.1], [0.6, 0.1], [0.6, 0.3], [0.4, 0.3]],
        };
        assert!((capsule_clearance([0.0, 0.0], [1.0, 0.0], 0.03, &sq) - 0.07).abs() < 1e-15);
        // Through the square at y = 0.15: it pokes 0.05 into the bottom edge.
        let d = capsule_clearance([0.0, 0.15], [1.0, 0.15], 0.03, &sq);
        assert!((d + 0.08).abs() < 1e-12, "{d}");
        // End point clear of a corner: distance to (0.4, 0.1) from (0.3, 0.0).
        let d = capsule_clearance([0.0, 0.0], [0.3, 0.0], 0.0, &sq);
        assert!((d - (0.01f64 + 0.01).sqrt()).abs() < 1e-12, "{d}");
        // A segment collinear with an edge but short of it: the distance (0.1), the same
        // as a hair off the line, not a penetration depth.
        let tri = Obstacle::Polygon {
            vertices_m: vec![[0.4, 0.0], [0.6, 0.0], [0.5, 0.3]],
        };
        for y in [0.0, -1e-12] {
            let d = capsule_clearance([0.0, y], [0.3, y], 0.0, &tri);
            assert!((d - 0.1).abs() < 1e-11, "y {y}: {d}");
        }
        // Collinear and overlapping the edge: touching, clearance 0 less the radius.
        let d = capsule_clearance([0.3, 0.0], [0.5, 0.0], 0.01, &tri);
        assert!((d + 0.01).abs() < 1e-12, "{d}");
    }
}
