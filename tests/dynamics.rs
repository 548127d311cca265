//! The model behind the `Dynamics` trait: a second implementation, a planar chain by the
//! recursive Newton-Euler algorithm written here from the model file's link parameters
//! (nothing of `Chain` but the file), with every method the trait can derive left to its
//! defaults. It checks `Chain`'s closed forms (M, the bias forces, gravity, friction,
//! inverse and forward dynamics, the path coefficients, the Jacobians, the geometry) and
//! runs the phase plane and the reference engine through the trait on both models.

#![allow(clippy::needless_range_loop)]

mod common;
use common::model;
use std::f64::consts::TAU;
use std::path::Path;
use toparm::base::dual::Real;
use toparm::base::dynamics::{solve_spd, Dynamics};
use toparm::base::model::ArmSpec;
use toparm::base::path::{CubicSpline, JointPath, Line};
use toparm::plan::path::{self as phase, PhaseOptions};
use toparm::sim::reference::Reference;
use toparm::sim::{Engine, State};

/// A planar chain by recursive Newton-Euler. Per body (link and tip load): mass, the
/// centre of mass's distance from the joint along the link, inertia about the centre.
struct Rnea<const N: usize> {
    mass: [f64; N],
    com: [f64; N],
    inertia_com: [f64; N],
    length: [f64; N],
    friction: [f64; N],
    gravity: [f64; 2],
    umax: [f64; N],
    limits: [[f64; 2]; N],
    radius: [f64; N],
}

impl<const N: usize> Rnea<N> {
    fn new(spec: &ArmSpec) -> Self {
        assert_eq!(spec.links.len(), N);
        let l = &spec.links;
        // Link and tip load as one body: total mass, centre of mass, inertia about it.
        let body = |i: usize| {
            let (m0, c0, j0) = (l[i].mass_kg, l[i].com_m, l[i].inertia_about_joint_kgm2);
            let (mt, it) = l[i]
                .tip_load
                .as_ref()
                .map_or((0.0, 0.0), |t| (t.mass_kg, t.inertia_kgm2));
            let m = m0 + mt;
            let c = (m0 * c0 + mt * l[i].length_m) / m;
            // Parallel axis: about the joint, then about the combined centre.
            let j = j0 + it + mt * l[i].length_m.powi(2);
            (m, c, j - m * c * c)
        };
        Rnea {
            mass: std::array::from_fn(|i| body(i).0),
            com: std::array::from_fn(|i| body(i).1),
            inertia_com: std::array::from_fn(|i| body(i).2),
            length: std::array::from_fn(|i| l[i].length_m),
            friction: std::array::from_fn(|i| l[i].viscous_friction_nms),
            gravity: spec.gravity_mps2,
            umax: std::array::from_fn(|i| l[i].torque_limit_nm),
            limits: std::array::from_fn(|i| {
                l[i].position_limits_rad
                    .unwrap_or([f64::NEG_INFINITY, f64::INFINITY])
            }),
            radius: std::array::from_fn(|i| l[i].radius_m),
        }
    }

    /// The joint torques for (q, q', q'') (N m), with gravity and friction where
    /// `full`: forward pass of rates and accelerations, backward pass of forces.
    fn rnea<T: Real>(&self, q: &[T; N], qd: &[T; N], qdd: &[T; N], full: bool) -> [T; N] {
        let z = T::cst(0.0);
        let cross = |a: [T; 2], b: [T; 2]| a[0] * b[1] - a[1] * b[0];
        // The base accelerates against gravity: gravity acts on every body then.
        let g = if full { self.gravity } else { [0.0, 0.0] };
        let mut acc = [T::cst(-g[0]), T::cst(-g[1])];
        let (mut th, mut w, mut al) = (z, z, z);
        let mut force = [[z; 2]; N];
        let mut alpha = [z; N];
        let mut dir = [[z; 2]; N];
        for i in 0..N {
            th += q[i];
            w += qd[i];
            al += qdd[i];
            let (s, c) = th.sin_cos();
            let (u, n) = ([c, s], [-s, c]);
            // Acceleration of a point at distance d along the link from its joint.
            let at = |d: f64| -> [T; 2] {
                std::array::from_fn(|k| acc[k] + n[k] * al * d - u[k] * w * w * d)
            };
            let ac = at(self.com[i]);
            force[i] = [ac[0] * self.mass[i], ac[1] * self.mass[i]];
            alpha[i] = al;
            dir[i] = u;
            acc = at(self.length[i]);
        }
        // f: the force the outer bodies exert through joint i + 1; tau_next its torque.
        let mut tau = [z; N];
        let (mut f_next, mut tau_next) = ([z; 2], z);
        for i in (0..N).rev() {
            let u = dir[i];
            let f: [T; 2] = std::array::from_fn(|k| force[i][k] + f_next[k]);
            // Moments about the centre of mass: the joint force acts at -c u, the outer
            // bodies' at (L - c) u.
            let rc = [u[0] * (-self.com[i]), u[1] * (-self.com[i])];
            let rn = [
                u[0] * (self.length[i] - self.com[i]),
                u[1] * (self.length[i] - self.com[i]),
            ];
            let t = alpha[i] * self.inertia_com[i] + tau_next - cross(rc, f) + cross(rn, f_next);
            tau[i] = if full {
                t + qd[i] * self.friction[i]
            } else {
                t
            };
            (f_next, tau_next) = (f, t);
        }
        tau
    }

    /// M(q) in any `Real`, column by column from unit accelerations.
    fn mass<T: Real>(&self, q: &[T; N]) -> [[T; N]; N] {
        let z = [T::cst(0.0); N];
        let mut m = [[T::cst(0.0); N]; N];
        for j in 0..N {
            let e = std::array::from_fn(|i| T::cst(if i == j { 1.0 } else { 0.0 }));
            let col = self.rnea(q, &z, &e, false);
            for i in 0..N {
                m[i][j] = col[i];
            }
        }
        m
    }
}

/// Only what the trait requires; every other method is its default.
impl<const N: usize> Dynamics<N> for Rnea<N> {
    fn torque_limits(&self) -> [f64; N] {
        self.umax
    }
    fn position_limits(&self) -> [[f64; 2]; N] {
        self.limits
    }
    fn mass_matrix(&self, q: &[f64; N]) -> [[f64; N]; N] {
        self.mass(q)
    }
    fn accel<T: Real>(&self, q: &[T; N], qd: &[T; N], u: &[T; N]) -> [T; N] {
        let bias = self.rnea(q, qd, &[T::cst(0.0); N], true);
        solve_spd(self.mass(q), std::array::from_fn(|i| u[i] - bias[i]))
    }
    fn friction(&self, qd: &[f64; N]) -> [f64; N] {
        std::array::from_fn(|i| self.friction[i] * qd[i])
    }
    fn joint_positions_real<T: Real>(&self, q: &[T; N]) -> Vec<[T; 2]> {
        let (mut p, mut th) = ([T::cst(0.0); 2], T::cst(0.0));
        let mut out = vec![p];
        for i in 0..N {
            th += q[i];
            let (s, c) = th.sin_cos();
            p = [p[0] + c * self.length[i], p[1] + s * self.length[i]];
            out.push(p);
        }
        out
    }
    fn link_lengths(&self) -> [f64; N] {
        self.length
    }
    fn link_radii(&self) -> [f64; N] {
        self.radius
    }
}

/// The 6-link chain with gravity in the plane and friction on every joint.
fn planar6_full() -> ArmSpec {
    let mut s = model("planar6.toml");
    s.gravity_mps2 = [1.3, -9.81];
    for (i, l) in s.links.iter_mut().enumerate() {
        l.viscous_friction_nms = 0.2 + 0.1 * i as f64;
    }
    s
}

/// The 6-link chain with friction on every joint (horizontal: the suite's path is too
/// steep for its motors against gravity).
fn planar6_friction() -> ArmSpec {
    let mut s = planar6_full();
    s.gravity_mps2 = [0.0, 0.0];
    s
}

/// Deterministic states spread over the joint space (rad, rad/s, rad/s^2, N m).
fn states<const N: usize>() -> Vec<[[f64; N]; 4]> {
    (0..40)
        .map(|k| {
            let v = |o: f64, s: f64| -> [f64; N] {
                std::array::from_fn(|i| s * ((k * 7 + i * 3) as f64 * 0.731 + o).sin())
            };
            [v(0.1, 3.0), v(1.7, 2.5), v(2.9, 4.0), v(0.5, 20.0)]
        })
        .collect()
}

/// Largest |a - b| / (1 + |a|) over matching entries.
fn rel<'a>(a: impl IntoIterator<Item = &'a f64>, b: impl IntoIterator<Item = &'a f64>) -> f64 {
    a.into_iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / (1.0 + x.abs()))
        .fold(0.0, f64::max)
}

/// The largest relative difference of every method of the trait between `Chain` and
/// the Newton-Euler model over [`states`], per method.
fn worst<const N: usize>(spec: &ArmSpec) -> Vec<(&'static str, f64)> {
    let (c, r) = (spec.chain::<N>().unwrap(), Rnea::<N>::new(spec));
    let mut w: Vec<(&'static str, f64)> = Vec::new();
    let mut put = |name: &'static str, e: f64| match w.iter_mut().find(|x| x.0 == name) {
        Some(x) => x.1 = x.1.max(e),
        None => w.push((name, e)),
    };
    for [q, qd, qdd, u] in states::<N>() {
        let flat = |m: [[f64; N]; N]| m.concat();
        put(
            "mass_matrix",
            rel(&flat(c.mass_matrix(&q)), &flat(r.mass_matrix(&q))),
        );
        put(
            "mass_matrix_inverse",
            rel(
                &flat(c.mass_matrix_inverse(&q)),
                &flat(Dynamics::mass_matrix_inverse(&r, &q)),
            ),
        );
        put("bias", rel(&Dynamics::bias(&c, &q, &qd), &r.bias(&q, &qd)));
        put("gravity", rel(&Dynamics::gravity(&c, &q), &r.gravity(&q)));
        put(
            "friction",
            rel(&Dynamics::friction(&c, &qd), &r.friction(&qd)),
        );
        put(
            "inverse",
            rel(
                &c.inverse(&q, &qd, &qdd),
                &Dynamics::inverse(&r, &q, &qd, &qdd),
            ),
        );
        put(
            "accel",
            rel(&c.accel(&q, &qd, &u), &Dynamics::accel(&r, &q, &qd, &u)),
        );
        let pc = |p: [[f64; N]; 4]| p.concat();
        put(
            "path_coeffs",
            rel(
                &pc(c.path_coeffs(&q, &qd, &qdd)),
                &pc(Dynamics::path_coeffs(&r, &q, &qd, &qdd)),
            ),
        );
        let (a, aq, av, au) = c.accel_jacobians(&q, &qd, &u, true);
        let (b, bq, bv, bu) = Dynamics::accel_jacobians(&r, &q, &qd, &u, true);
        put("accel_jacobians", rel(&a, &b));
        for (x, y) in [(aq, bq), (av, bv), (au, bu)] {
            put("accel_jacobians", rel(&flat(x), &flat(y)));
        }
        let pts = |p: Vec<[f64; 2]>| p.concat();
        put(
            "joint_positions",
            rel(
                &pts(c.joint_positions(&q)),
                &pts(Dynamics::joint_positions(&r, &q)),
            ),
        );
    }
    let fixed = |m: &dyn Fn() -> Vec<[f64; N]>| m().concat();
    put(
        "limits and geometry",
        rel(
            &fixed(&|| vec![c.torque_limits(), c.link_lengths(), c.link_radii()]),
            &fixed(&|| vec![r.torque_limits(), r.link_lengths(), r.link_radii()]),
        ),
    );
    let lim = |m: [[f64; 2]; N]| m.concat();
    put(
        "limits and geometry",
        rel(
            &lim(c.position_limits())
                .iter()
                .map(|x| x.clamp(-1e9, 1e9))
                .collect::<Vec<_>>(),
            &lim(r.position_limits())
                .iter()
                .map(|x| x.clamp(-1e9, 1e9))
                .collect::<Vec<_>>(),
        ),
    );
    w
}

/// Worst relative difference measured over all models, of the methods that solve with M
/// (accel, M^-1, the accel Jacobians): 1.2e-12 (the 6-link chain with gravity and
/// friction, its accel Jacobians); of the rest (M, bias, gravity, friction, inverse
/// dynamics, path coefficients, geometry): 8.2e-15. Link 2's mass 1 % heavier shows in
/// M as 1.5e-3 (the 6-link chain) to 7.0e-3 (the paper arm).
const AGREE_SOLVED: f64 = 1e-11;
const AGREE: f64 = 1e-13;

fn tolerance(method: &str) -> f64 {
    match method {
        "accel" | "mass_matrix_inverse" | "accel_jacobians" => AGREE_SOLVED,
        _ => AGREE,
    }
}

#[test]
fn newton_euler_agrees_with_the_closed_form() {
    let mut all = Vec::new();
    for (name, w) in [
        ("geering_arm", worst::<2>(&model("geering_arm.toml"))),
        (
            "geering_arm_friction",
            worst::<2>(&model("geering_arm_friction.toml")),
        ),
        (
            "geering_arm_tilted",
            worst::<2>(&model("geering_arm_tilted.toml")),
        ),
        ("planar3", worst::<3>(&model("planar3.toml"))),
        ("planar6", worst::<6>(&model("planar6.toml"))),
        (
            "planar6 with gravity and friction",
            worst::<6>(&planar6_full()),
        ),
    ] {
        for (m, e) in w {
            println!("{name:36} {m:22} {e:.2e}");
            all.push((name, m, e));
        }
    }
    let bad: Vec<_> = all
        .iter()
        .filter(|x| x.2.is_nan() || x.2 >= tolerance(x.1))
        .collect();
    assert!(bad.is_empty(), "beyond the tolerance: {bad:?}");
}

/// The phase plane through the trait: the same path on `Chain` and on the Newton-Euler
/// model (which takes the solver's general branch: its friction is not known to be
/// zero) gives the same T.
fn same_t<const N: usize>(spec: &ArmSpec, path: &dyn JointPath<N>) -> (f64, f64) {
    let (c, r) = (spec.chain::<N>().unwrap(), Rnea::<N>::new(spec));
    let opts = PhaseOptions::default();
    let a = phase::solve(&c, path, &opts).unwrap();
    let b = phase::solve(&r, path, &opts).unwrap();
    assert!(a.converged && b.converged);
    (a.t_final, b.t_final)
}

/// Measured |T_chain - T_rnea| / T: 0 to 2.9e-16 over these paths (the friction arm's);
/// link 2's mass 1 % heavier moves the paper arm's T by 4.0e-3.
const SAME_T: f64 = 1e-12;

#[test]
fn the_phase_plane_runs_on_a_second_model() {
    let line = Line::new([0.0, 0.0], [0.76, -TAU]).unwrap();
    let spline = CubicSpline::<3>::from_csv(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paths/arm3_spline.csv"),
    )
    .unwrap();
    let spline6 = CubicSpline::<6>::from_csv(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/paths/arm6_spline.csv"),
    )
    .unwrap();
    for (name, (a, b)) in [
        (
            "geering_arm line",
            same_t(&model("geering_arm.toml"), &line),
        ),
        (
            "geering_arm_friction line",
            same_t(&model("geering_arm_friction.toml"), &line),
        ),
        (
            "geering_arm_tilted line",
            same_t(&model("geering_arm_tilted.toml"), &line),
        ),
        ("planar3 spline", same_t(&model("planar3.toml"), &spline)),
        ("planar6 spline", same_t(&model("planar6.toml"), &spline6)),
        (
            "planar6 with friction spline",
            same_t(&planar6_friction(), &spline6),
        ),
    ] {
        let d = (a - b).abs() / a;
        println!("{name:28} T {a:.15} vs {b:.15}: {d:.1e}");
        assert!(
            d < SAME_T,
            "{name}: T {a} with Chain, {b} with the Newton-Euler model"
        );
    }
}

/// The reference engine through the trait: 2000 RK4 steps of 1e-4 s on each model from
/// the same state under the same torques end within 1e-12 of each other (measured
/// 1.3e-15 on the 6-link chain with gravity and friction; 1.1e-2 with link 2's mass 1 %
/// heavier).
#[test]
fn the_reference_engine_runs_on_a_second_model() {
    let spec = planar6_full();
    let mut a = Reference::new(spec.chain::<6>().unwrap());
    let mut b = Reference::with_model(Rnea::<6>::new(&spec));
    let x0 = State {
        q: vec![0.3, -0.2, 0.5, 0.1, -0.4, 0.2],
        qd: vec![0.5, -0.1, 0.0, 0.3, 0.2, -0.6],
    };
    a.reset(&x0).unwrap();
    b.reset(&x0).unwrap();
    let u = [2.0, -1.5, 1.0, 0.5, -0.3, 0.2];
    for _ in 0..2000 {
        a.step(&u, 1e-4).unwrap();
        b.step(&u, 1e-4).unwrap();
    }
    let d = a.state().max_abs_diff(&b.state());
    println!("reference engine, Chain vs Newton-Euler after 0.2 s: {d:.1e}");
    assert!(d < 1e-12, "{d}");
    assert_eq!(a.torque_limits(), b.torque_limits());
}
