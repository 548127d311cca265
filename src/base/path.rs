//! Geometric paths q = f(lambda) in joint space, lambda in [0, 1] (rad), with their
//! first two derivatives: what the phase-plane planner times.

use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use std::path::Path;

/// A joint-space path on lambda in [0, 1].
pub trait JointPath<const N: usize>: Send + Sync {
    /// f, df/dlambda, d2f/dlambda2 at `l` (rad). At a break, the right-hand limits.
    fn eval(&self, l: f64) -> [[f64; N]; 3];
    /// The left-hand limits at `l` (differ from `eval` only at breaks).
    fn eval_left(&self, l: f64) -> [[f64; N]; 3] {
        self.eval(l)
    }
    /// Interior lambdas where d2f/dlambda2 may jump (sorted).
    fn breaks(&self) -> Vec<f64> {
        Vec::new()
    }
    /// Interior lambdas where a higher derivative of f may jump (a spline's knots), the
    /// breaks among them (sorted): the phase plane interpolates its coefficients only
    /// between two of them.
    fn knots(&self) -> Vec<f64> {
        self.breaks()
    }
    /// A short description for reports.
    fn describe(&self) -> String;
}

fn check_points<const N: usize>(ctx: &str, pts: &[[f64; N]]) -> Result<()> {
    for (k, p) in pts.iter().enumerate() {
        if let Some(v) = p.iter().find(|v| !v.is_finite()) {
            return Err(Error::invalid(
                ctx,
                format!("waypoint {k}"),
                v,
                "must be finite",
            ));
        }
    }
    Ok(())
}

fn dist<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The straight joint-space segment from `a` to `b`.
#[derive(Clone, Debug)]
pub struct Line<const N: usize> {
    pub a: [f64; N],
    pub b: [f64; N],
}

impl<const N: usize> Line<N> {
    pub fn new(a: [f64; N], b: [f64; N]) -> Result<Self> {
        check_points("line", &[a, b])?;
        if dist(&a, &b) == 0.0 {
            return Err(Error::invalid(
                "line",
                "end",
                format!("{b:?}"),
                "equals the start: a path of zero length",
            ));
        }
        Ok(Line { a, b })
    }
}

impl<const N: usize> JointPath<N> for Line<N> {
    fn eval(&self, l: f64) -> [[f64; N]; 3] {
        let d: [f64; N] = std::array::from_fn(|i| self.b[i] - self.a[i]);
        [std::array::from_fn(|i| self.a[i] + l * d[i]), d, [0.0; N]]
    }
    fn describe(&self) -> String {
        format!("line {:?} -> {:?}", self.a, self.b)
    }
}

/// A natural cubic spline through waypoints, knots at the normalised chord lengths.
#[derive(Clone, Debug)]
pub struct CubicSpline<const N: usize> {
    knots: Vec<f64>,
    points: Vec<[f64; N]>,
    /// Per span k and joint, the cubic c0 + c1 d + c2 d^2 + c3 d^3 in d = lambda - knot k.
    span: Vec<[[f64; 4]; N]>,
    source: String,
}

impl<const N: usize> CubicSpline<N> {
    /// `ctx` names the input in errors (e.g. the CSV file).
    pub fn new(points: Vec<[f64; N]>, ctx: &str) -> Result<Self> {
        if points.len() < 2 {
            return Err(Error::invalid(
                ctx,
                "waypoints",
                points.len(),
                "a path needs at least 2 waypoints",
            ));
        }
        check_points(ctx, &points)?;
        let mut s = vec![0.0];
        for k in 1..points.len() {
            let d = dist(&points[k - 1], &points[k]);
            if d == 0.0 {
                return Err(Error::invalid(
                    ctx,
                    format!("waypoint {k}"),
                    format!("{:?}", points[k]),
                    format!("repeats waypoint {}", k - 1),
                ));
            }
            s.push(s[k - 1] + d);
        }
        let total = *s.last().expect("knots");
        let knots: Vec<f64> = s.iter().map(|v| v / total).collect();
        // Natural spline: tridiagonal system for the second derivatives, per joint.
        let n = points.len();
        let mut m = vec![[0.0; N]; n];
        if n > 2 {
            for j in 0..N {
                let h: Vec<f64> = (0..n - 1).map(|k| knots[k + 1] - knots[k]).collect();
                let mut diag = vec![0.0; n - 2];
                let mut rhs = vec![0.0; n - 2];
                let mut off = vec![0.0; n - 2];
                for k in 1..n - 1 {
                    diag[k - 1] = 2.0 * (h[k - 1] + h[k]);
                    off[k - 1] = h[k];
                    rhs[k - 1] = 6.0
                        * ((points[k + 1][j] - points[k][j]) / h[k]
                            - (points[k][j] - points[k - 1][j]) / h[k - 1]);
                }
                // Thomas algorithm.
                for k in 1..n - 2 {
                    let w = off[k - 1] / diag[k - 1];
                    diag[k] -= w * off[k - 1];
                    rhs[k] -= w * rhs[k - 1];
                }
                let mut sol = vec![0.0; n - 2];
                for k in (0..n - 2).rev() {
                    let next = if k + 1 < n - 2 {
                        off[k] * sol[k + 1]
                    } else {
                        0.0
                    };
                    sol[k] = (rhs[k] - next) / diag[k];
                }
                for k in 1..n - 1 {
                    m[k][j] = sol[k - 1];
                }
            }
        }
        // Each span's cubic from its end points and second derivatives m0, m1 (width h):
        // f'' runs linearly from m0 to m1, and f'(knot) = (p1 - p0) / h - (2 m0 + m1) h / 6.
        let span = (0..n - 1)
            .map(|k| {
                let h = knots[k + 1] - knots[k];
                std::array::from_fn(|j| {
                    let (p0, p1, m0, m1) = (points[k][j], points[k + 1][j], m[k][j], m[k + 1][j]);
                    [
                        p0,
                        (p1 - p0) / h - (2.0 * m0 + m1) * h / 6.0,
                        0.5 * m0,
                        (m1 - m0) / (6.0 * h),
                    ]
                })
            })
            .collect();
        Ok(CubicSpline {
            knots,
            points,
            span,
            source: ctx.to_string(),
        })
    }

    /// Reads waypoints from CSV with one angle column per joint: the header is
    /// `phi_rad,psi_rad` for 2 joints (or `q1_rad,q2_rad`), `q1_rad,...,qN_rad` otherwise.
    pub fn from_csv(path: &Path) -> Result<CubicSpline<N>> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let ctx = path.display().to_string();
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header: Vec<String> = rdr
            .headers()
            .map_err(|e| Error::Parse {
                path: path.to_path_buf(),
                message: format!("line 1: {e}"),
            })?
            .iter()
            .map(str::to_string)
            .collect();
        if !crate::base::units::is_joint_header(&header, N, "_rad") {
            let want: Vec<String> = (crate::base::units::joint_names(N).iter())
                .map(|j| format!("{j}_rad"))
                .collect();
            return Err(Error::Parse {
                path: path.to_path_buf(),
                message: format!(
                    "line 1: header `{}` ({} columns) must be `{}`: one angle per joint of \
                     the {N}-joint arm",
                    header.join(","),
                    header.len(),
                    want.join(","),
                ),
            });
        }
        let mut pts = Vec::new();
        for (k, rec) in rdr.records().enumerate() {
            let rec = rec.map_err(|e| Error::Parse {
                path: path.to_path_buf(),
                message: format!("line {}: {e}", k + 2),
            })?;
            let mut p = [0.0; N];
            if rec.len() != N {
                return Err(Error::Parse {
                    path: path.to_path_buf(),
                    message: format!("line {}: {} values for {N} joints", k + 2, rec.len()),
                });
            }
            for (j, f) in rec.iter().enumerate() {
                p[j] = crate::base::units::parse_angle(f).map_err(|why| Error::Parse {
                    path: path.to_path_buf(),
                    message: format!("line {}: field `{}` = `{f}`: {why}", k + 2, header[j]),
                })?;
            }
            pts.push(p);
        }
        CubicSpline::new(pts, &ctx)
    }

    pub fn points(&self) -> &[[f64; N]] {
        &self.points
    }
}

impl<const N: usize> JointPath<N> for CubicSpline<N> {
    fn eval(&self, l: f64) -> [[f64; N]; 3] {
        let l = l.clamp(0.0, 1.0);
        let k = match self.knots.partition_point(|&v| v <= l) {
            0 => 0,
            p => (p - 1).min(self.knots.len() - 2),
        };
        let d = l - self.knots[k];
        let c = &self.span[k];
        let f = std::array::from_fn(|j| c[j][0] + d * (c[j][1] + d * (c[j][2] + d * c[j][3])));
        let fd = std::array::from_fn(|j| c[j][1] + d * (2.0 * c[j][2] + 3.0 * d * c[j][3]));
        let dd = std::array::from_fn(|j| 2.0 * c[j][2] + 6.0 * d * c[j][3]);
        [f, fd, dd]
    }
    fn knots(&self) -> Vec<f64> {
        self.knots[1..self.knots.len() - 1].to_vec()
    }
    fn describe(&self) -> String {
        format!(
            "cubic spline through {} waypoints ({})",
            self.points.len(),
            self.source
        )
    }
}

/// A clamped cubic B-spline by control points (uniform interior knots): it starts at the
/// first control point and ends at the last.
#[derive(Clone, Debug)]
pub struct BSpline<const N: usize> {
    pub control: Vec<[f64; N]>,
    knots: Vec<f64>,
    /// Per knot span `s` (index `s - 3`): the cubic's Taylor coefficients at the span's
    /// left knot, f = c0 + c1 t + c2 t^2 + c3 t^3 with t = l - knots[s] (evaluating
    /// them is a few multiplies; the basis functions once per span).
    poly: Vec<[[f64; N]; 4]>,
}

impl<const N: usize> BSpline<N> {
    pub fn new(control: Vec<[f64; N]>) -> Result<Self> {
        if control.len() < 4 {
            return Err(Error::invalid(
                "b-spline",
                "control points",
                control.len(),
                "a cubic B-spline needs at least 4",
            ));
        }
        check_points("b-spline", &control)?;
        if dist(&control[0], control.last().expect("points")) == 0.0
            && control.windows(2).all(|w| dist(&w[0], &w[1]) == 0.0)
        {
            return Err(Error::invalid(
                "b-spline",
                "control points",
                "all equal",
                "a path of zero length",
            ));
        }
        let knots = clamped_knots(control.len());
        let n = control.len();
        let at = |span: usize, u: f64| {
            let b = basis_ders(&knots, span, u);
            let mut out = [[0.0; N]; 3];
            for (d, row) in out.iter_mut().enumerate() {
                for (j, w) in b[d].iter().enumerate() {
                    let c = &control[span + j - 3];
                    for i in 0..N {
                        row[i] += w * c[i];
                    }
                }
            }
            out
        };
        let poly = (3..n)
            .map(|span| {
                let (u0, u1) = (knots[span], knots[span + 1]);
                let [f, d, dd0] = at(span, u0);
                let dd1 = at(span, u1)[2];
                let mut c = [[0.0; N]; 4];
                for i in 0..N {
                    c[0][i] = f[i];
                    c[1][i] = d[i];
                    c[2][i] = 0.5 * dd0[i];
                    c[3][i] = (dd1[i] - dd0[i]) / (6.0 * (u1 - u0));
                }
                c
            })
            .collect();
        Ok(BSpline {
            control,
            knots,
            poly,
        })
    }
}

impl<const N: usize> BSpline<N> {
    /// The knot span of `l`: knots[span] <= l < knots[span + 1] (the last span at 1),
    /// found arithmetically on the uniform interior knots.
    fn span(&self, l: f64) -> usize {
        let n = self.control.len();
        let k = &self.knots;
        let mut s = (3 + (l * (n - 3) as f64) as usize).clamp(3, n - 1);
        while s > 3 && k[s] > l {
            s -= 1;
        }
        while s < n - 1 && k[s + 1] <= l {
            s += 1;
        }
        s
    }
}

/// The 4 nonzero cubic basis functions on knot span `span` at `u` and their first two
/// derivatives (The NURBS Book, algorithm A2.3): one pass gives f, f' and f''.
fn basis_ders(knots: &[f64], span: usize, u: f64) -> [[f64; 4]; 3] {
    const P: usize = 3;
    let mut ndu = [[0.0f64; 4]; 4];
    let (mut left, mut right) = ([0.0f64; 4], [0.0f64; 4]);
    ndu[0][0] = 1.0;
    for j in 1..=P {
        left[j] = u - knots[span + 1 - j];
        right[j] = knots[span + j] - u;
        let mut saved = 0.0;
        for r in 0..j {
            ndu[j][r] = right[r + 1] + left[j - r];
            let temp = ndu[r][j - 1] / ndu[j][r];
            ndu[r][j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j][j] = saved;
    }
    let mut ders = [[0.0f64; 4]; 3];
    for j in 0..=P {
        ders[0][j] = ndu[j][P];
    }
    for r in 0..=P {
        let mut a = [[0.0f64; 4]; 2];
        let (mut s1, mut s2) = (0usize, 1usize);
        a[0][0] = 1.0;
        for k in 1..=2usize {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = P - k;
            if r >= k {
                a[s2][0] = a[s1][0] / ndu[pk + 1][rk as usize];
                d = a[s2][0] * ndu[rk as usize][pk];
            }
            let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2 = if r as isize - 1 <= pk as isize {
                k - 1
            } else {
                P - r
            };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                d += a[s2][j] * ndu[idx][pk];
            }
            if r <= pk {
                a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                d += a[s2][k] * ndu[r][pk];
            }
            ders[k][r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut f = P as f64;
    for (k, row) in ders.iter_mut().enumerate().skip(1) {
        for v in row.iter_mut() {
            *v *= f;
        }
        f *= (P - k) as f64;
    }
    ders
}

/// The knots of a clamped cubic B-spline with `n` control points, uniform inside.
fn clamped_knots(n: usize) -> Vec<f64> {
    let inner = n - 4;
    let mut knots = vec![0.0; 4];
    knots.extend((1..=inner).map(|k| k as f64 / (inner + 1) as f64));
    knots.extend([1.0; 4]);
    knots
}

/// The basis functions N_j(l), j < n, of the clamped cubic B-spline with `n >= 4`
/// control points: the spline is sum_j N_j(l) P_j (for least-squares fits).
pub fn bspline_basis(n: usize, l: f64) -> Vec<f64> {
    let knots = clamped_knots(n);
    let l = l.clamp(0.0, 1.0);
    (0..n)
        .map(|j| {
            let unit: Vec<[f64; 1]> = (0..n).map(|i| [if i == j { 1.0 } else { 0.0 }]).collect();
            de_boor(&unit, &knots, 3, l)[0]
        })
        .collect()
}

/// de Boor's algorithm: the degree-`p` spline with control points `c` on `knots` at `l`.
fn de_boor<const N: usize>(c: &[[f64; N]], knots: &[f64], p: usize, l: f64) -> [f64; N] {
    let n = c.len();
    let k = knots
        .partition_point(|&v| v <= l)
        .saturating_sub(1)
        .clamp(p, n - 1);
    assert!(p <= 3, "cubic at most");
    let mut d = [[0.0; N]; 4];
    for (j, v) in d.iter_mut().enumerate().take(p + 1) {
        *v = c[j + k - p];
    }
    for r in 1..=p {
        for j in (r..=p).rev() {
            let (a, b) = (knots[j + k - p], knots[j + 1 + k - r]);
            let w = if b > a { (l - a) / (b - a) } else { 0.0 };
            for i in 0..N {
                d[j][i] = (1.0 - w) * d[j - 1][i] + w * d[j][i];
            }
        }
    }
    d[p]
}

/// The control points and knots of a B-spline's derivative (degree p - 1).
#[cfg(test)]
fn derivative<const N: usize>(
    c: &[[f64; N]],
    knots: &[f64],
    p: usize,
) -> (Vec<[f64; N]>, Vec<f64>) {
    let q = (0..c.len() - 1)
        .map(|i| {
            let den = knots[i + p + 1] - knots[i + 1];
            std::array::from_fn(|j| {
                if den > 0.0 {
                    p as f64 * (c[i + 1][j] - c[i][j]) / den
                } else {
                    0.0
                }
            })
        })
        .collect();
    (q, knots[1..knots.len() - 1].to_vec())
}

impl<const N: usize> JointPath<N> for BSpline<N> {
    fn eval(&self, l: f64) -> [[f64; N]; 3] {
        let l = l.clamp(0.0, 1.0);
        let span = self.span(l);
        let t = l - self.knots[span];
        let c = &self.poly[span - 3];
        let mut out = [[0.0; N]; 3];
        for i in 0..N {
            out[0][i] = c[0][i] + t * (c[1][i] + t * (c[2][i] + t * c[3][i]));
            out[1][i] = c[1][i] + t * (2.0 * c[2][i] + 3.0 * t * c[3][i]);
            out[2][i] = 2.0 * c[2][i] + 6.0 * t * c[3][i];
        }
        // The clamped spline starts and ends on its end control points; the sums may
        // miss them by a few ulps (a goal on a joint limit would then seem to leave it).
        if l <= 0.0 {
            out[0] = self.control[0];
        } else if l >= 1.0 {
            out[0] = *self.control.last().expect("4 or more control points");
        }
        out
    }
    fn knots(&self) -> Vec<f64> {
        let mut k: Vec<f64> = self
            .knots
            .iter()
            .copied()
            .filter(|&v| v > 0.0 && v < 1.0)
            .collect();
        k.dedup();
        k
    }
    fn describe(&self) -> String {
        format!(
            "clamped cubic B-spline, {} control points",
            self.control.len()
        )
    }
}

/// A path sampled from a motion: knots with f, f', f'' (one-sided f'' at each knot),
/// quintic Hermite between knots, so that f'' may jump at knots (e.g. at bang-bang
/// switches) and is exact there.
#[derive(Clone, Debug)]
pub struct Sampled<const N: usize> {
    knots: Vec<f64>,
    f: Vec<[f64; N]>,
    d: Vec<[f64; N]>,
    /// f'' just after and just before each knot.
    dd_right: Vec<[f64; N]>,
    dd_left: Vec<[f64; N]>,
    breaks: Vec<f64>,
    source: String,
}

/// Steps shorter than this (s) join the knot before them.
const MERGE_STEP_S: f64 = 1e-9;

/// A sampled knot: q, q', q'' just before and just after, arc length.
type Knot = ([f64; 2], [f64; 2], [f64; 2], [f64; 2], f64);

/// The knots of the replay of `schedule` in the model from rest at `q0`: one per step of
/// at most `dt` (s) and per switch, and the indices of the knots where the torque
/// switches.
fn replay_knots(
    chain: &crate::base::model::Chain<2>,
    schedule: &Schedule,
    q0: [f64; 2],
    dt: f64,
) -> (Vec<Knot>, Vec<usize>) {
    // State [phi, phi', psi, psi', s] with s the joint-space arc length.
    let mut x = [q0[0], 0.0, q0[1], 0.0, 0.0];
    let acc = |x: &[f64; 5], u: &[f64]| chain.accel(&[x[0], x[2]], &[x[1], x[3]], &[u[0], u[1]]);
    // Per knot: q, q', q'' just before and after, s.
    let mut raw: Vec<Knot> = Vec::new();
    let a0 = acc(&x, schedule.at(0.0));
    raw.push(([x[0], x[2]], [0.0; 2], a0, a0, 0.0));
    let mut break_at = Vec::new();
    let steps: Vec<(usize, f64, f64)> = schedule.steps(dt).collect();
    for (k, &(arc, h, _)) in steps.iter().enumerate() {
        let u = schedule.arcs()[arc].u.clone();
        x = crate::base::ode::rk4(&x, h, |y| {
            let v = crate::base::model::xdot(chain, &[y[0], y[1], y[2], y[3]], &[u[0], u[1]]);
            [v[0], v[1], v[2], v[3], (y[1] * y[1] + y[3] * y[3]).sqrt()]
        });
        let next_u = steps
            .get(k + 1)
            .map_or(u.clone(), |s| schedule.arcs()[s.0].u.clone());
        // Two switches within round-off of each other (e.g. type 3's u1 and u2 at T/2,
        // 1e-12 s apart) would leave a knot interval of zero length, across which the
        // interpolant's curvature is unbounded: the step joins the knot before it.
        if h < MERGE_STEP_S && raw.len() > 1 {
            let last = raw.len() - 1;
            let a_after = acc(&x, &next_u);
            let knot = &mut raw[last];
            knot.0 = [x[0], x[2]];
            knot.1 = [x[1], x[3]];
            knot.3 = a_after;
            knot.4 = x[4];
            if next_u != u && break_at.last() != Some(&last) {
                break_at.push(last);
            }
            continue;
        }
        if next_u != u {
            break_at.push(raw.len());
        }
        raw.push((
            [x[0], x[2]],
            [x[1], x[3]],
            acc(&x, &u),
            acc(&x, &next_u),
            x[4],
        ));
    }
    (raw, break_at)
}

impl Sampled<2> {
    /// The geometric path traced by replaying `schedule` in the model from rest at `q0`,
    /// parametrised by arc length (lambda = s / S, so df/dlambda never vanishes, not even
    /// at the rest ends); a knot at every step of at most `dt` and at every switch.
    pub fn from_schedule(
        chain: &crate::base::model::Chain<2>,
        schedule: &Schedule,
        q0: [f64; 2],
        dt: f64,
    ) -> Result<Self> {
        let (raw, break_at) = replay_knots(chain, schedule, q0, dt);
        let total = raw.last().expect("knots").4;
        if total.is_nan() || total <= 0.0 {
            return Err(Error::invalid(
                "sampled path",
                "schedule",
                "(no motion)",
                "the motion has zero length",
            ));
        }
        // f' = S v / |v|, f'' = S^2 (a |v|^2 - v (v . a)) / |v|^4; at the rest ends, where
        // v = 0, the direction of the acceleration and the neighbouring knot's f''.
        // At rest the path leaves along the acceleration and arrives against it.
        let tangent = |v: &[f64; 2], a: &[f64; 2], arriving: bool| -> [f64; 2] {
            let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
            let sign = if arriving { -1.0 } else { 1.0 };
            let (d, m) = if n > 1e-12 {
                (*v, n)
            } else {
                (
                    [sign * a[0], sign * a[1]],
                    (a[0] * a[0] + a[1] * a[1]).sqrt(),
                )
            };
            [total * d[0] / m, total * d[1] / m]
        };
        let curv = |v: &[f64; 2], a: &[f64; 2]| -> Option<[f64; 2]> {
            let n2 = v[0] * v[0] + v[1] * v[1];
            if n2 < 1e-20 {
                return None;
            }
            let va = v[0] * a[0] + v[1] * a[1];
            Some(std::array::from_fn(|j| {
                total * total * (a[j] * n2 - v[j] * va) / (n2 * n2)
            }))
        };
        let n = raw.len();
        let mut knots = Vec::with_capacity(n);
        let (mut f, mut d, mut dd_left, mut dd_right) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (k, (q, v, al, ar, sk)) in raw.iter().enumerate() {
            knots.push(sk / total);
            f.push(*q);
            // The ends are at rest (up to the integration's round-off in v, whose
            // direction is noise): there the tangent follows the acceleration and the
            // curvature is the neighbouring knot's.
            let end = k == 0 || k + 1 == n;
            let v = if end { &[0.0; 2] } else { v };
            d.push(if k + 1 == n {
                tangent(v, al, true)
            } else {
                tangent(v, ar, false)
            });
            dd_left.push(if end { None } else { curv(v, al) });
            dd_right.push(if end { None } else { curv(v, ar) });
        }
        let fill = |v: &mut Vec<Option<[f64; 2]>>| -> Vec<[f64; 2]> {
            let first = v.iter().flatten().next().copied().unwrap_or([0.0; 2]);
            let last = v.iter().flatten().last().copied().unwrap_or([0.0; 2]);
            let m = v.len();
            v.iter()
                .enumerate()
                .map(|(k, x)| x.unwrap_or(if k < m / 2 { first } else { last }))
                .collect()
        };
        let dd_left = fill(&mut dd_left);
        let dd_right = fill(&mut dd_right);
        *knots.last_mut().expect("knots") = 1.0;
        // Drop knots that repeat a lambda (no motion over a step).
        let mut keep = vec![true; n];
        for k in 1..n {
            if knots[k] <= knots[k - 1] {
                keep[k] = false;
            }
        }
        let pick = |v: &[[f64; 2]]| -> Vec<[f64; 2]> {
            v.iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(x, _)| *x)
                .collect()
        };
        let breaks = break_at
            .iter()
            .filter(|&&k| keep[k])
            .map(|&k| knots[k])
            .collect();
        Ok(Sampled {
            knots: knots
                .iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(x, _)| *x)
                .collect(),
            f: pick(&f),
            d: pick(&d),
            dd_right: pick(&dd_right),
            dd_left: pick(&dd_left),
            breaks,
            source: format!("a schedule of T = {} s, by arc length", schedule.duration()),
        })
    }
}

impl<const N: usize> Sampled<N> {
    fn interval(&self, l: f64, left: bool) -> usize {
        let n = self.knots.len();
        let p = if left {
            self.knots.partition_point(|&v| v < l)
        } else {
            self.knots.partition_point(|&v| v <= l)
        };
        p.saturating_sub(1).min(n - 2)
    }
    fn hermite(&self, k: usize, l: f64) -> [[f64; N]; 3] {
        let (a, b) = (self.knots[k], self.knots[k + 1]);
        let h = b - a;
        let s = ((l - a) / h).clamp(0.0, 1.0);
        let (s2, s3, s4, s5) = (s * s, s * s * s, s.powi(4), s.powi(5));
        // Quintic Hermite basis and its derivatives in s.
        let h0 = [
            1.0 - 10.0 * s3 + 15.0 * s4 - 6.0 * s5,
            -30.0 * s2 + 60.0 * s3 - 30.0 * s4,
            -60.0 * s + 180.0 * s2 - 120.0 * s3,
        ];
        let h1 = [
            s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5,
            1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s4,
            -36.0 * s + 96.0 * s2 - 60.0 * s3,
        ];
        let h2 = [
            0.5 * (s2 - 3.0 * s3 + 3.0 * s4 - s5),
            0.5 * (2.0 * s - 9.0 * s2 + 12.0 * s3 - 5.0 * s4),
            0.5 * (2.0 - 18.0 * s + 36.0 * s2 - 20.0 * s3),
        ];
        let h3 = [
            0.5 * (s3 - 2.0 * s4 + s5),
            0.5 * (3.0 * s2 - 8.0 * s3 + 5.0 * s4),
            0.5 * (6.0 * s - 24.0 * s2 + 20.0 * s3),
        ];
        let h4 = [
            -15.0 * s4 + 6.0 * s5 + 10.0 * s3,
            -60.0 * s3 + 30.0 * s4 + 30.0 * s2,
            -180.0 * s2 + 120.0 * s3 + 60.0 * s,
        ];
        let h5 = [
            -4.0 * s3 + 7.0 * s4 - 3.0 * s5,
            -12.0 * s2 + 28.0 * s3 - 15.0 * s4,
            -24.0 * s + 84.0 * s2 - 60.0 * s3,
        ];
        let mut out = [[0.0; N]; 3];
        for j in 0..N {
            let (p0, v0, a0) = (self.f[k][j], self.d[k][j] * h, self.dd_right[k][j] * h * h);
            let (p1, v1, a1) = (
                self.f[k + 1][j],
                self.d[k + 1][j] * h,
                self.dd_left[k + 1][j] * h * h,
            );
            for r in 0..3 {
                let v = p0 * h0[r] + v0 * h1[r] + a0 * h2[r] + a1 * h3[r] + p1 * h4[r] + v1 * h5[r];
                out[r][j] = v / h.powi(r as i32);
            }
        }
        out
    }
}

impl<const N: usize> JointPath<N> for Sampled<N> {
    fn eval(&self, l: f64) -> [[f64; N]; 3] {
        self.hermite(self.interval(l, false), l)
    }
    fn eval_left(&self, l: f64) -> [[f64; N]; 3] {
        self.hermite(self.interval(l, true), l)
    }
    fn breaks(&self) -> Vec<f64> {
        self.breaks.clone()
    }
    fn knots(&self) -> Vec<f64> {
        self.knots[1..self.knots.len() - 1].to_vec()
    }
    fn describe(&self) -> String {
        format!(
            "path sampled at {} knots from {}",
            self.knots.len(),
            self.source
        )
    }
}

/// Checks that the path stays inside the joint limits (sampled at 2001 points).
pub fn check_limits<const N: usize>(
    p: &dyn JointPath<N>,
    limits: &[[f64; 2]; N],
    ctx: &str,
) -> Result<()> {
    for k in 0..=2000 {
        let l = k as f64 / 2000.0;
        let [f, ..] = p.eval(l);
        for j in 0..N {
            let [lo, hi] = limits[j];
            if !(lo..=hi).contains(&f[j]) {
                return Err(Error::invalid(
                    ctx,
                    format!("q{} at lambda = {l:.4}", j + 1),
                    f[j],
                    format!("the path leaves the joint limits [{lo}, {hi}] rad"),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-span polynomials (from the one-pass basis derivatives) agree with de
    /// Boor's algorithm on the derivative splines (an independent construction), at
    /// knots and between them.
    #[test]
    fn bspline_derivatives_match_de_boor() {
        for n in [4usize, 5, 7, 11] {
            let c: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    [
                        (i as f64 * 0.7).sin() + i as f64,
                        (i as f64 * 1.3).cos() - 0.5 * i as f64,
                    ]
                })
                .collect();
            let b = BSpline::new(c.clone()).unwrap();
            let d1 = derivative(&c, &b.knots, 3);
            let d2 = derivative(&d1.0, &d1.1, 2);
            for k in 0..=400 {
                let l = k as f64 / 400.0;
                let got = b.eval(l);
                let want = [
                    de_boor(&c, &b.knots, 3, l),
                    de_boor(&d1.0, &d1.1, 2, l),
                    de_boor(&d2.0, &d2.1, 1, l),
                ];
                for d in 0..3 {
                    for i in 0..2 {
                        let e = (got[d][i] - want[d][i]).abs();
                        // Measured <= 1.3e-14 relative (f'' reaches ~1e3).
                        assert!(
                            e <= 1e-10 * (1.0 + want[d][i].abs()),
                            "n {n} l {l} d {d}: {e}"
                        );
                    }
                }
            }
        }
    }
}
