//! The arm: parameters read from `models/*.toml` and the dynamics of a planar serial chain.
//!
//! One model serves the planners, the reference integrator and the engines' set-up.
//! Joint angles `q` are relative (joint `i` between link `i-1` and link `i`), as in
//! the paper (phi, psi). The kinetic energy of a planar chain in absolute link angles
//! `theta = S q` (S lower-triangular ones) is `1/2 sum K_ab cos(theta_a - theta_b) w_a w_b`
//! with a constant matrix `K`, so the equations of motion take the closed form
//! `sum_b K_ab cos(theta_ab) w'_b + K_ab sin(theta_ab) w_b^2 = tau_a + gravity_a`,
//! with `tau = S^-T (u - R q')`. Everything below follows from that.
//!
//! [`Chain`] is the first implementation of [`Dynamics`]: the trait's methods are its
//! closed forms. Its inherent methods of the same names are the same functions, so that
//! code holding a `Chain` needs no import; [`Chain::accel_jacobian`] and
//! [`Chain::accel_jacobian_ad`] are beyond the trait (the 2-link minimum principle's).

use crate::base::dual::{Dual, Real};
use crate::base::dynamics::{inverse_spd, solve_spd, AccelJacobians, Dynamics};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub use crate::base::state::State;

/// A load rigidly fixed at a link's tip (the paper's hand + load).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TipLoad {
    /// Mass (kg).
    pub mass_kg: f64,
    /// Moment of inertia about its own centre, which sits at the tip (kg m^2).
    pub inertia_kgm2: f64,
}

/// One link of the chain and the joint that drives it, as written in the model file.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkSpec {
    pub name: String,
    /// Joint axis to the next joint axis (or the tip) (m).
    pub length_m: f64,
    /// Link mass (kg).
    pub mass_kg: f64,
    /// Centre of mass from the link's joint axis, along the link (m).
    pub com_m: f64,
    /// Link's moment of inertia about its own joint axis, tip load excluded (kg m^2).
    pub inertia_about_joint_kgm2: f64,
    /// |u| limit of the joint's motor (N m).
    #[serde(rename = "torque_limit_Nm")]
    pub torque_limit_nm: f64,
    /// Viscous friction coefficient of the joint (N m s / rad).
    #[serde(default)]
    #[serde(rename = "viscous_friction_Nms")]
    pub viscous_friction_nms: f64,
    /// Optional joint position limits [min, max] (rad).
    #[serde(default)]
    pub position_limits_rad: Option<[f64; 2]>,
    /// Radius of the capsule that stands for the link in collision checks (m).
    #[serde(default = "default_radius")]
    pub radius_m: f64,
    /// Optional load at the tip.
    #[serde(default)]
    pub tip_load: Option<TipLoad>,
}

fn default_radius() -> f64 {
    0.02
}

/// A model parameter that is valid but implausible ([`ArmSpec::implausible`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Implausible {
    /// E.g. `links[0].length_m`.
    pub field: String,
    pub value: String,
    pub reason: String,
}

impl std::fmt::Display for Implausible {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "field `{}` = {}: {}",
            self.field, self.value, self.reason
        )
    }
}

/// The bounds of a plausible arm: the largest industrial arms reach about 4 m with links
/// of a few hundred kg and joint torques of tens of kN m; the smallest robot links are
/// millimetres long. Each bound is a decade or so beyond those, so that only a unit slip
/// (a factor 1000 for mm or g, 57 for degrees) crosses it.
pub struct Plausible {
    /// Link length [min, max] (m).
    pub length_m: [f64; 2],
    /// Link mass [min, max] (kg); the max also bounds a tip load.
    pub mass_kg: [f64; 2],
    /// Radius of gyration sqrt(J / m) about the joint (a tip load: about its centre), at
    /// most this many link lengths (reflected motor inertia adds to a link's own).
    pub gyration_lengths: f64,
    /// Joint torque limit [min, max] (N m).
    pub torque_limit_nm: [f64; 2],
    /// Friction may not stop a joint at full torque below this rate (rad/s).
    pub friction_rate_radps: f64,
    /// |position limit| at most (rad): two turns.
    pub position_limit_rad: f64,
    /// Capsule radius at most (m).
    pub radius_m: f64,
    /// |gravity| at most (m/s^2).
    pub gravity_mps2: f64,
}

/// The bounds [`ArmSpec::implausible`] warns outside of.
pub const PLAUSIBLE: Plausible = Plausible {
    length_m: [1e-3, 10.0],
    mass_kg: [1e-3, 1e3],
    gyration_lengths: 10.0,
    torque_limit_nm: [1e-3, 1e5],
    friction_rate_radps: 0.1,
    position_limit_rad: 2.0 * std::f64::consts::TAU,
    radius_m: 1.0,
    gravity_mps2: 10.0,
};

/// An arm model file: a planar serial chain with a fixed base at the origin.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ArmSpec {
    pub name: String,
    /// Gravity in the arm's plane (x, y) (m/s^2); zero for a horizontal arm.
    #[serde(default)]
    pub gravity_mps2: [f64; 2],
    pub links: Vec<LinkSpec>,
}

impl ArmSpec {
    /// Reads and validates a model file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates model text; `path` names it in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let spec: ArmSpec = toml::from_str(text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        spec.validate(&path.display().to_string())?;
        Ok(spec)
    }

    /// The paper's arm, from `models/geering_arm.toml` in the crate.
    pub fn geering() -> Self {
        let path = PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/geering_arm.toml"
        ));
        Self::from_toml(include_str!("../../models/geering_arm.toml"), &path)
            .expect("the shipped model file is valid")
    }

    /// Checks that every parameter is physical; errors name the field and value.
    pub fn validate(&self, ctx: &str) -> Result<()> {
        if !(1..=MAX_LINKS).contains(&self.links.len()) {
            return Err(Error::invalid(
                ctx,
                "links",
                self.links.len(),
                format!("an arm has 1 to {MAX_LINKS} links"),
            ));
        }
        for (i, g) in self.gravity_mps2.iter().enumerate() {
            if !g.is_finite() {
                return Err(Error::invalid(
                    ctx,
                    format!("gravity_mps2[{i}]"),
                    g,
                    "must be finite",
                ));
            }
        }
        for (i, l) in self.links.iter().enumerate() {
            let f = |name: &str| format!("links[{i}].{name}");
            let pos = |name: &str, v: f64| -> Result<()> {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Error::invalid(ctx, f(name), v, "must be finite and > 0"));
                }
                Ok(())
            };
            pos("length_m", l.length_m)?;
            pos("mass_kg", l.mass_kg)?;
            pos("inertia_about_joint_kgm2", l.inertia_about_joint_kgm2)?;
            pos("torque_limit_Nm", l.torque_limit_nm)?;
            pos("radius_m", l.radius_m)?;
            if !l.com_m.is_finite() {
                return Err(Error::invalid(ctx, f("com_m"), l.com_m, "must be finite"));
            }
            if !(l.viscous_friction_nms.is_finite() && l.viscous_friction_nms >= 0.0) {
                return Err(Error::invalid(
                    ctx,
                    f("viscous_friction_Nms"),
                    l.viscous_friction_nms,
                    "must be finite and >= 0",
                ));
            }
            // Inertia about the centre of mass = J_joint - m c^2 must be positive.
            let icom = l.inertia_about_joint_kgm2 - l.mass_kg * l.com_m * l.com_m;
            if icom <= 0.0 {
                return Err(Error::invalid(
                    ctx,
                    f("inertia_about_joint_kgm2"),
                    l.inertia_about_joint_kgm2,
                    format!(
                        "must exceed mass_kg * com_m^2 = {} (inertia about the centre of mass would be {icom})",
                        l.mass_kg * l.com_m * l.com_m
                    ),
                ));
            }
            if let Some([lo, hi]) = l.position_limits_rad {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(Error::invalid(
                        ctx,
                        f("position_limits_rad"),
                        format!("[{lo}, {hi}]"),
                        "must be finite with min < max",
                    ));
                }
            }
            if let Some(t) = &l.tip_load {
                pos("tip_load.mass_kg", t.mass_kg)?;
                if !(t.inertia_kgm2.is_finite() && t.inertia_kgm2 >= 0.0) {
                    return Err(Error::invalid(
                        ctx,
                        f("tip_load.inertia_kgm2"),
                        t.inertia_kgm2,
                        "must be finite and >= 0 (0: a point mass)",
                    ));
                }
            }
        }
        Ok(())
    }

    /// The parameters that are valid but outside the range of real arms, most likely a unit
    /// slip (mm typed as m, degrees as rad): one warning per field, in file order. The
    /// bounds are [`PLAUSIBLE`]'s; docs/arms.md ("Plausibility warnings") gives the reasons.
    pub fn implausible(&self) -> Vec<Implausible> {
        let p = &PLAUSIBLE;
        let mut out = Vec::new();
        let mut warn = |field: String, value: String, reason: String| {
            out.push(Implausible {
                field,
                value,
                reason,
            })
        };
        let g = self.gravity_mps2[0].hypot(self.gravity_mps2[1]);
        if g > p.gravity_mps2 {
            warn(
                "gravity_mps2".into(),
                format!("{:?}", self.gravity_mps2),
                format!(
                    "|g| = {g} m/s^2 exceeds {} m/s^2 (Earth's 9.81 with a margin)",
                    p.gravity_mps2
                ),
            );
        }
        for (i, l) in self.links.iter().enumerate() {
            implausible_link(i, l, p, &mut warn);
        }
        out
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.links.len()
    }

    /// Torque limits per joint (N m).
    pub fn torque_limits(&self) -> Vec<f64> {
        self.links.iter().map(|l| l.torque_limit_nm).collect()
    }

    /// Capsule radius per link for collision checks (m).
    pub fn radii(&self) -> Vec<f64> {
        self.links.iter().map(|l| l.radius_m).collect()
    }

    /// The chain with as many joints as the file has links.
    pub fn any_chain(&self) -> Result<AnyChain> {
        Ok(match self.links.len() {
            1 => AnyChain::C1(Chain::from_spec(self)),
            2 => AnyChain::C2(Chain::from_spec(self)),
            3 => AnyChain::C3(Chain::from_spec(self)),
            4 => AnyChain::C4(Chain::from_spec(self)),
            5 => AnyChain::C5(Chain::from_spec(self)),
            6 => AnyChain::C6(Chain::from_spec(self)),
            n => {
                return Err(Error::invalid(
                    &self.name,
                    "links",
                    n,
                    format!("an arm has 1 to {MAX_LINKS} links"),
                ))
            }
        })
    }

    /// The chain with `N` joints; an error if the file has another number of links.
    pub fn chain<const N: usize>(&self) -> Result<Chain<N>> {
        if self.links.len() != N {
            return Err(Error::invalid(
                &self.name,
                "links",
                self.links.len(),
                format!("this planner needs exactly {N} links"),
            ));
        }
        Ok(Chain::from_spec(self))
    }
}

/// The plausibility warnings of one link (`links[i]`), in file order.
fn implausible_link(
    i: usize,
    l: &LinkSpec,
    p: &Plausible,
    warn: &mut impl FnMut(String, String, String),
) {
    let f = |name: &str| format!("links[{i}].{name}");
    let outside = |warn: &mut dyn FnMut(String, String, String),
                   field: String,
                   v: f64,
                   [lo, hi]: [f64; 2],
                   what: &str| {
        if !(lo..=hi).contains(&v) {
            warn(field, v.to_string(), format!("outside [{lo}, {hi}] {what}"));
        }
    };
    outside(
        warn,
        f("length_m"),
        l.length_m,
        p.length_m,
        "m, the links of real arms (mm typed as m?)",
    );
    outside(
        warn,
        f("mass_kg"),
        l.mass_kg,
        p.mass_kg,
        "kg, the links of real arms (g typed as kg?)",
    );
    if l.com_m.abs() > l.length_m {
        warn(
            f("com_m"),
            l.com_m.to_string(),
            format!(
                "the centre of mass lies beyond the link's length {} m from its joint",
                l.length_m
            ),
        );
    }
    let k = (l.inertia_about_joint_kgm2 / l.mass_kg).sqrt();
    if k > p.gyration_lengths * l.length_m {
        warn(
            f("inertia_about_joint_kgm2"),
            l.inertia_about_joint_kgm2.to_string(),
            format!(
                "radius of gyration sqrt(J / m) = {k:.4} m is more than {} link \
                 lengths ({} m)",
                p.gyration_lengths, l.length_m
            ),
        );
    }
    outside(
        warn,
        f("torque_limit_Nm"),
        l.torque_limit_nm,
        p.torque_limit_nm,
        "N m, the joint motors of real arms",
    );
    let rate = l.torque_limit_nm / l.viscous_friction_nms;
    if rate < p.friction_rate_radps {
        warn(
            f("viscous_friction_Nms"),
            l.viscous_friction_nms.to_string(),
            format!(
                "friction alone stops the joint at {rate:.3e} rad/s at full torque \
                 ({} N m), below {} rad/s",
                l.torque_limit_nm, p.friction_rate_radps
            ),
        );
    }
    if let Some([lo, hi]) = l.position_limits_rad {
        if lo.abs().max(hi.abs()) > p.position_limit_rad {
            warn(
                f("position_limits_rad"),
                format!("[{lo}, {hi}]"),
                format!(
                    "beyond +-{:.4} rad (two turns) either way: degrees typed as \
                     radians? (a joint without limits: leave the field out)",
                    p.position_limit_rad
                ),
            );
        }
    }
    if l.radius_m > p.radius_m {
        warn(
            f("radius_m"),
            l.radius_m.to_string(),
            format!("a capsule radius over {} m (mm typed as m?)", p.radius_m),
        );
    }
    if let Some(t) = &l.tip_load {
        if t.mass_kg > p.mass_kg[1] {
            warn(
                f("tip_load.mass_kg"),
                t.mass_kg.to_string(),
                format!("over {} kg, the payloads of real arms", p.mass_kg[1]),
            );
        }
        let k = (t.inertia_kgm2 / t.mass_kg).sqrt();
        if k > p.gyration_lengths * l.length_m {
            warn(
                f("tip_load.inertia_kgm2"),
                t.inertia_kgm2.to_string(),
                format!(
                    "radius of gyration sqrt(I / m) = {k:.4} m is more than {} \
                     lengths of the link that carries it ({} m)",
                    p.gyration_lengths, l.length_m
                ),
            );
        }
    }
}

/// Mass properties of link `i` with its tip load: (mass kg, first moment about the joint
/// kg m, inertia about the joint kg m^2).
pub fn body_mass_properties(l: &LinkSpec) -> (f64, f64, f64) {
    let (mut m, mut s, mut j) = (l.mass_kg, l.mass_kg * l.com_m, l.inertia_about_joint_kgm2);
    if let Some(t) = &l.tip_load {
        m += t.mass_kg;
        s += t.mass_kg * l.length_m;
        j += t.mass_kg * l.length_m * l.length_m + t.inertia_kgm2;
    }
    (m, s, j)
}

/// A planar serial chain with `N` revolute joints, ready for fast evaluation.
#[derive(Clone, Debug)]
pub struct Chain<const N: usize> {
    /// Inertia constants of the kinetic energy in absolute angles (kg m^2).
    pub k: [[f64; N]; N],
    /// Mass moments for gravity: G_a = sum over bodies of m_i * lever_ia (kg m).
    pub gm: [f64; N],
    /// Gravity in the plane (m/s^2).
    pub gravity: [f64; 2],
    /// Viscous friction per joint (N m s / rad).
    pub friction: [f64; N],
    /// Torque limits per joint (N m).
    pub umax: [f64; N],
    /// Link lengths (m).
    pub length: [f64; N],
    /// Joint position limits [min, max] (rad); infinite where the model has none.
    pub position_limits: [[f64; 2]; N],
    /// Capsule radius per link for collision checks (m).
    pub radius: [f64; N],
}

impl<const N: usize> Chain<N> {
    fn from_spec(spec: &ArmSpec) -> Self {
        let props: Vec<(f64, f64, f64)> = spec.links.iter().map(body_mass_properties).collect();
        let length: [f64; N] = std::array::from_fn(|i| spec.links[i].length_m);
        // Mass of all bodies beyond body a.
        let outer = |a: usize| -> f64 { props[a + 1..].iter().map(|p| p.0).sum() };
        let mut k = [[0.0; N]; N];
        for a in 0..N {
            k[a][a] = props[a].2 + length[a] * length[a] * outer(a);
            for b in a + 1..N {
                k[a][b] = length[a] * (props[b].1 + length[b] * outer(b));
                k[b][a] = k[a][b];
            }
        }
        let gm = std::array::from_fn(|a| props[a].1 + length[a] * outer(a));
        Chain {
            k,
            gm,
            gravity: spec.gravity_mps2,
            friction: std::array::from_fn(|i| spec.links[i].viscous_friction_nms),
            umax: std::array::from_fn(|i| spec.links[i].torque_limit_nm),
            length,
            position_limits: std::array::from_fn(|i| {
                spec.links[i]
                    .position_limits_rad
                    .unwrap_or([f64::NEG_INFINITY, f64::INFINITY])
            }),
            radius: std::array::from_fn(|i| spec.links[i].radius_m),
        }
    }

    /// Sines and cosines of the link angles and the absolute rates. Only differences of
    /// link angles enter the inertia and Coriolis terms, so without gravity the angles are
    /// taken relative to link 1 (one sin/cos fewer); with gravity they are absolute.
    #[inline]
    fn absolute<T: Real>(&self, q: &[T; N], qd: &[T; N]) -> ([T; N], [T; N], [T; N]) {
        let mut s = [T::cst(0.0); N];
        let mut c = [T::cst(0.0); N];
        let mut w = [T::cst(0.0); N];
        let (mut sa, mut ca) = (T::cst(0.0), T::cst(1.0));
        let mut om = T::cst(0.0);
        let gravity = self.gravity != [0.0, 0.0];
        for i in 0..N {
            om += qd[i];
            if i > 0 || gravity {
                let (si, ci) = q[i].sin_cos();
                (sa, ca) = (sa * ci + ca * si, ca * ci - sa * si);
            }
            s[i] = sa;
            c[i] = ca;
            w[i] = om;
        }
        (s, c, w)
    }

    /// Mass matrix in absolute angles and the rest of the equation, Ma w' = rhs.
    #[inline]
    fn absolute_system<T: Real>(
        &self,
        q: &[T; N],
        qd: &[T; N],
        u: &[T; N],
    ) -> ([[T; N]; N], [T; N]) {
        let trig = self.absolute(q, qd);
        self.absolute_system_with(&trig, qd, u)
    }

    /// [`Chain::absolute_system`] from precomputed link-angle sines, cosines and rates.
    #[inline]
    fn absolute_system_with<T: Real>(
        &self,
        trig: &([T; N], [T; N], [T; N]),
        qd: &[T; N],
        u: &[T; N],
    ) -> ([[T; N]; N], [T; N]) {
        let (s, c, w) = *trig;
        let mut ma = [[T::cst(0.0); N]; N];
        let mut rhs = [T::cst(0.0); N];
        // Joint torques net of friction, mapped to absolute coordinates: tau = S^-T (u - R q').
        let wj: [T; N] = std::array::from_fn(|i| u[i] - qd[i] * self.friction[i]);
        for a in 0..N {
            let next = if a + 1 < N { wj[a + 1] } else { T::cst(0.0) };
            let mut r = wj[a] - next;
            r += (s[a] * (-self.gravity[0]) + c[a] * self.gravity[1]) * self.gm[a];
            for b in 0..N {
                let cab = c[a] * c[b] + s[a] * s[b];
                ma[a][b] = cab * self.k[a][b];
                if a != b {
                    let sab = s[a] * c[b] - c[a] * s[b];
                    r -= sab * w[b] * w[b] * self.k[a][b];
                }
            }
            rhs[a] = r;
        }
        (ma, rhs)
    }

    /// Forward dynamics: joint accelerations q'' (rad/s^2) for torques u (N m).
    #[inline]
    pub fn accel<T: Real>(&self, q: &[T; N], qd: &[T; N], u: &[T; N]) -> [T; N] {
        let (ma, rhs) = self.absolute_system(q, qd, u);
        let wd = solve_spd(ma, rhs);
        std::array::from_fn(|i| if i == 0 { wd[0] } else { wd[i] - wd[i - 1] })
    }

    /// The along-path coefficients of u = M mu' + Q mu^2 + R mu + S for the path point
    /// q = f, with q' = f' mu and q'' = f' mu' + f'' mu^2 (the paper's eq. 3.6), in one
    /// pass of the absolute-angle system: [M, Q, R, S] per joint.
    pub fn path_coeffs(&self, f: &[f64; N], fd: &[f64; N], fdd: &[f64; N]) -> [[f64; N]; 4] {
        let (s, c, w) = self.absolute(f, fd);
        let mut w1 = [0.0; N];
        let mut w2 = [0.0; N];
        let (mut a1, mut a2) = (0.0, 0.0);
        for i in 0..N {
            a1 += fd[i];
            a2 += fdd[i];
            w1[i] = a1;
            w2[i] = a2;
        }
        // cos(a - b) is symmetric and sin(a - b) antisymmetric in the pair: each pair once.
        let mut tm: [f64; N] = std::array::from_fn(|a| self.k[a][a] * w1[a]);
        let mut tq: [f64; N] = std::array::from_fn(|a| self.k[a][a] * w2[a]);
        let mut tg = [0.0; N];
        for a in 0..N {
            for b in a + 1..N {
                let k = self.k[a][b];
                let ma = (c[a] * c[b] + s[a] * s[b]) * k;
                let sk = (s[a] * c[b] - c[a] * s[b]) * k;
                tm[a] += ma * w1[b];
                tm[b] += ma * w1[a];
                tq[a] += ma * w2[b] + sk * w[b] * w[b];
                tq[b] += ma * w2[a] - sk * w[a] * w[a];
            }
            tg[a] = -(s[a] * (-self.gravity[0]) + c[a] * self.gravity[1]) * self.gm[a];
        }
        let mut out = [[0.0; N]; 4];
        let (mut m, mut q, mut g) = (0.0, 0.0, 0.0);
        for j in (0..N).rev() {
            m += tm[j];
            q += tq[j];
            g += tg[j];
            out[0][j] = m;
            out[1][j] = q;
            out[2][j] = self.friction[j] * fd[j];
            out[3][j] = g;
        }
        out
    }

    /// Joint-space mass matrix M(q) (kg m^2): M = S^T Ma S.
    pub fn mass_matrix(&self, q: &[f64; N]) -> [[f64; N]; N] {
        let (ma, _) = self.absolute_system(q, &[0.0; N], &[0.0; N]);
        let mut m = [[0.0; N]; N];
        for (j, row) in m.iter_mut().enumerate() {
            for (k, mjk) in row.iter_mut().enumerate() {
                *mjk = (j..N)
                    .flat_map(|a| (k..N).map(move |b| (a, b)))
                    .map(|(a, b)| ma[a][b])
                    .sum();
            }
        }
        m
    }

    /// Inverse dynamics: the torques u (N m) that produce accelerations `qdd`.
    pub fn inverse(&self, q: &[f64; N], qd: &[f64; N], qdd: &[f64; N]) -> [f64; N] {
        // With u = 0 the absolute system gives rhs0 = tau(0) + bias; Ma w' - rhs0 = S^-T u.
        let (ma, rhs0) = self.absolute_system(q, qd, &[0.0; N]);
        let mut wd = [0.0; N];
        let mut acc = 0.0;
        for i in 0..N {
            acc += qdd[i];
            wd[i] = acc;
        }
        let tau: [f64; N] =
            std::array::from_fn(|a| (0..N).map(|b| ma[a][b] * wd[b]).sum::<f64>() - rhs0[a]);
        // u = S^T tau.
        std::array::from_fn(|j| tau[j..].iter().sum())
    }

    /// Kinetic plus potential energy (J).
    pub fn energy(&self, q: &[f64; N], qd: &[f64; N]) -> f64 {
        let (s, c, w) = self.absolute(q, qd);
        let mut e = 0.0;
        for a in 0..N {
            for b in 0..N {
                e += 0.5 * self.k[a][b] * (c[a] * c[b] + s[a] * s[b]) * w[a] * w[b];
            }
            e -= self.gm[a] * (self.gravity[0] * c[a] + self.gravity[1] * s[a]);
        }
        e
    }

    /// Joint positions (and the tip, last) in the plane (m).
    pub fn joint_positions(&self, q: &[f64; N]) -> Vec<[f64; 2]> {
        self.joint_positions_real(q)
    }

    /// [`Chain::joint_positions`] in any [`Real`] (for derivatives of the geometry).
    pub fn joint_positions_real<T: Real>(&self, q: &[T; N]) -> Vec<[T; 2]> {
        let mut pts = vec![[T::cst(0.0), T::cst(0.0)]];
        let (mut x, mut y, mut th) = (T::cst(0.0), T::cst(0.0), T::cst(0.0));
        for i in 0..N {
            th += q[i];
            let (s, c) = th.sin_cos();
            x += c * self.length[i];
            y += s * self.length[i];
            pts.push([x, y]);
        }
        pts
    }

    /// q'' and its Jacobians with respect to q and q', in closed form: differentiating
    /// Ma(q) w' = rhs(q, q') gives Ma dw'/dx = d rhs/dx - (dMa/dx) w', with
    /// dMa_ab/dq_k = -K_ab sin(theta_ab) (d_ak - d_bk), d_ak = [k <= a]. Checked against
    /// the forward-mode AD of [`Chain::accel`] in the tests ([`Chain::accel_jacobian_ad`]).
    pub fn accel_jacobian(
        &self,
        q: &[f64; N],
        qd: &[f64; N],
        u: &[f64; N],
    ) -> ([f64; N], [[f64; N]; N], [[f64; N]; N]) {
        let (a, dq, dqd, _) = self.accel_jacobians(q, qd, u, false);
        (a, dq, dqd)
    }

    /// As [`Chain::accel_jacobian`], by forward-mode AD of [`Chain::accel`] (slower; the
    /// independent check of the closed form). `K` must equal `2 N`.
    pub fn accel_jacobian_ad<const K: usize>(
        &self,
        q: &[f64; N],
        qd: &[f64; N],
        u: &[f64; N],
    ) -> ([f64; N], [[f64; N]; N], [[f64; N]; N]) {
        assert_eq!(K, 2 * N, "accel_jacobian needs K = 2 N");
        let qv: [Dual<K>; N] = std::array::from_fn(|i| Dual::var(q[i], i));
        let qdv: [Dual<K>; N] = std::array::from_fn(|i| Dual::var(qd[i], N + i));
        let uv: [Dual<K>; N] = std::array::from_fn(|i| Dual::cst(u[i]));
        let a = self.accel(&qv, &qdv, &uv);
        let val = std::array::from_fn(|i| a[i].v);
        let dq = std::array::from_fn(|i| std::array::from_fn(|j| a[i].d[j]));
        let dqd = std::array::from_fn(|i| std::array::from_fn(|j| a[i].d[N + j]));
        (val, dq, dqd)
    }

    /// The inverse of the joint-space mass matrix, M^-1(q) (1 / (kg m^2)).
    pub fn mass_matrix_inverse(&self, q: &[f64; N]) -> [[f64; N]; N] {
        inverse_spd(self.mass_matrix(q))
    }
}

/// The planar closed form: every method is [`Chain`]'s own (the trait's defaults are
/// tested against them), `mass_matrix_inverse` the default, which is
/// [`Chain::mass_matrix_inverse`].
impl<const N: usize> Dynamics<N> for Chain<N> {
    #[inline]
    fn torque_limits(&self) -> [f64; N] {
        self.umax
    }
    #[inline]
    fn position_limits(&self) -> [[f64; 2]; N] {
        self.position_limits
    }
    #[inline]
    fn mass_matrix(&self, q: &[f64; N]) -> [[f64; N]; N] {
        Chain::mass_matrix(self, q)
    }
    #[inline]
    fn accel<T: Real>(&self, q: &[T; N], qd: &[T; N], u: &[T; N]) -> [T; N] {
        Chain::accel(self, q, qd, u)
    }
    #[inline]
    fn friction(&self, qd: &[f64; N]) -> [f64; N] {
        std::array::from_fn(|i| self.friction[i] * qd[i])
    }
    #[inline]
    fn frictionless(&self) -> bool {
        self.friction.iter().all(|&f| f == 0.0)
    }
    #[inline]
    fn inverse(&self, q: &[f64; N], qd: &[f64; N], qdd: &[f64; N]) -> [f64; N] {
        Chain::inverse(self, q, qd, qdd)
    }
    #[inline]
    fn bias(&self, q: &[f64; N], qd: &[f64; N]) -> [f64; N] {
        Chain::inverse(self, q, qd, &[0.0; N])
    }
    #[inline]
    fn gravity(&self, q: &[f64; N]) -> [f64; N] {
        Chain::inverse(self, q, &[0.0; N], &[0.0; N])
    }
    #[inline]
    fn path_coeffs(&self, f: &[f64; N], fd: &[f64; N], fdd: &[f64; N]) -> [[f64; N]; 4] {
        Chain::path_coeffs(self, f, fd, fdd)
    }
    /// The closed form of [`Chain::accel_jacobian`], and with `with_u` also dq''/du =
    /// M^-1 (from the same inverse: d rhs_a / du_i = [a = i] - [a + 1 = i]).
    #[inline]
    fn accel_jacobians(
        &self,
        q: &[f64; N],
        qd: &[f64; N],
        u: &[f64; N],
        with_u: bool,
    ) -> AccelJacobians<N> {
        let trig = self.absolute(q, qd);
        let (s, c, w) = trig;
        let (ma, rhs) = self.absolute_system_with(&trig, qd, u);
        // Ma^-1 once, then products (N solves instead of 2 N + 1).
        let inv = inverse_spd(ma);
        let mul = |v: &[f64; N]| -> [f64; N] {
            std::array::from_fn(|i| (0..N).map(|j| inv[i][j] * v[j]).sum())
        };
        let wd = mul(&rhs);
        let mut sab = [[0.0; N]; N];
        let mut cab = [[0.0; N]; N];
        for a in 0..N {
            for b in 0..N {
                sab[a][b] = s[a] * c[b] - c[a] * s[b];
                cab[a][b] = c[a] * c[b] + s[a] * s[b];
            }
        }
        let d = |a: usize, k: usize| if k <= a { 1.0 } else { 0.0 };
        let to_joint = |v: [f64; N]| -> [f64; N] {
            std::array::from_fn(|i| if i == 0 { v[0] } else { v[i] - v[i - 1] })
        };
        let mut dq = [[0.0; N]; N];
        let mut dqd = [[0.0; N]; N];
        for k in 0..N {
            let mut vq = [0.0; N];
            let mut vv = [0.0; N];
            for a in 0..N {
                let mut rq =
                    d(a, k) * self.gm[a] * (-self.gravity[0] * c[a] - self.gravity[1] * s[a]);
                // d tau_a / d qd_k with tau_a = wj_a - wj_(a+1), wj_i = u_i - R_i qd_i.
                let mut rv = if a == k { -self.friction[a] } else { 0.0 };
                if a + 1 == k {
                    rv += self.friction[k];
                }
                for b in 0..N {
                    if b == a {
                        continue;
                    }
                    let kab = self.k[a][b];
                    let dd = d(a, k) - d(b, k);
                    rq += kab * dd * (sab[a][b] * wd[b] - cab[a][b] * w[b] * w[b]);
                    rv -= kab * sab[a][b] * 2.0 * w[b] * d(b, k);
                }
                vq[a] = rq;
                vv[a] = rv;
            }
            let (jq, jv) = (to_joint(mul(&vq)), to_joint(mul(&vv)));
            for i in 0..N {
                dq[i][k] = jq[i];
                dqd[i][k] = jv[i];
            }
        }
        let mut du = [[0.0; N]; N];
        if with_u {
            for k in 0..N {
                let e: [f64; N] = std::array::from_fn(|a| {
                    f64::from(u8::from(a == k)) - f64::from(u8::from(a + 1 == k))
                });
                let col = to_joint(mul(&e));
                for i in 0..N {
                    du[i][k] = col[i];
                }
            }
        }
        (to_joint(wd), dq, dqd, du)
    }
    #[inline]
    fn joint_positions(&self, q: &[f64; N]) -> Vec<[f64; 2]> {
        Chain::joint_positions(self, q)
    }
    #[inline]
    fn joint_positions_real<T: Real>(&self, q: &[T; N]) -> Vec<[T; 2]> {
        Chain::joint_positions_real(self, q)
    }
    #[inline]
    fn link_lengths(&self) -> [f64; N] {
        self.length
    }
    #[inline]
    fn link_radii(&self) -> [f64; N] {
        self.radius
    }
}

/// The most links an arm model may have.
pub const MAX_LINKS: usize = 6;

/// A chain of 1 to [`MAX_LINKS`] joints whose number is known at run time: what the
/// engines and the checks use, through slices. Planners take the typed [`Chain`] inside
/// (see [`with_chain`](crate::with_chain)).
#[derive(Clone, Debug)]
pub enum AnyChain {
    C1(Chain<1>),
    C2(Chain<2>),
    C3(Chain<3>),
    C4(Chain<4>),
    C5(Chain<5>),
    C6(Chain<6>),
}

/// Evaluates `$body` with `$c` bound to the typed `&Chain<N>` inside the
/// [`AnyChain`] `$any`, for each N; `$body` is compiled once per N.
#[macro_export]
macro_rules! with_chain {
    ($any:expr, $c:ident => $body:expr) => {
        match $any {
            $crate::base::model::AnyChain::C1($c) => $body,
            $crate::base::model::AnyChain::C2($c) => $body,
            $crate::base::model::AnyChain::C3($c) => $body,
            $crate::base::model::AnyChain::C4($c) => $body,
            $crate::base::model::AnyChain::C5($c) => $body,
            $crate::base::model::AnyChain::C6($c) => $body,
        }
    };
}

/// Evaluates `$body` with the const `$N` set to the run-time joint count `$n` (1 to
/// [`MAX_LINKS`]); `$body` is compiled once per N, and `$fallback` is its value outside
/// that range.
#[macro_export]
macro_rules! with_dof {
    ($n:expr, $N:ident => $body:expr, else $fallback:expr) => {
        match $n {
            1 => {
                const $N: usize = 1;
                $body
            }
            2 => {
                const $N: usize = 2;
                $body
            }
            3 => {
                const $N: usize = 3;
                $body
            }
            4 => {
                const $N: usize = 4;
                $body
            }
            5 => {
                const $N: usize = 5;
                $body
            }
            6 => {
                const $N: usize = 6;
                $body
            }
            _ => $fallback,
        }
    };
}

macro_rules! any_chain_from {
    ($($n:literal => $v:ident),*) => {
        $(impl From<Chain<$n>> for AnyChain {
            fn from(c: Chain<$n>) -> Self {
                AnyChain::$v(c)
            }
        })*
    };
}
any_chain_from!(1 => C1, 2 => C2, 3 => C3, 4 => C4, 5 => C5, 6 => C6);

/// The first `N` entries of `v` as an array (`v` has at least `N`).
pub fn to_array<const N: usize>(v: &[f64]) -> [f64; N] {
    std::array::from_fn(|i| v[i])
}

impl AnyChain {
    /// Number of joints.
    pub fn dof(&self) -> usize {
        with_chain!(self, c => c.umax.len())
    }
    /// Torque limits per joint (N m).
    pub fn umax(&self) -> Vec<f64> {
        with_chain!(self, c => c.umax.to_vec())
    }
    /// Joint position limits [min, max] per joint (rad).
    pub fn position_limits(&self) -> Vec<[f64; 2]> {
        with_chain!(self, c => c.position_limits.to_vec())
    }
    /// The joint-space mass matrix M(q), row by row (kg m^2).
    pub fn mass_matrix(&self, q: &[f64]) -> Vec<Vec<f64>> {
        with_chain!(self, c => c.mass_matrix(&to_array(q)).iter().map(|r| r.to_vec()).collect())
    }
    /// Joint accelerations at state (q, qd) under torques u (rad/s^2).
    pub fn accel(&self, q: &[f64], qd: &[f64], u: &[f64]) -> Vec<f64> {
        with_chain!(self, c => c.accel(&to_array(q), &to_array(qd), &to_array(u)).to_vec())
    }
    /// The base, each joint and the tip in the plane (m).
    pub fn joint_positions(&self, q: &[f64]) -> Vec<[f64; 2]> {
        with_chain!(self, c => c.joint_positions(&to_array(q)))
    }
    /// One RK4 step of length `h` (s) from (q, qd) under constant torques `u`.
    pub fn rk4_step(&self, q: &[f64], qd: &[f64], u: &[f64], h: f64) -> (Vec<f64>, Vec<f64>) {
        with_chain!(self, c => {
            let u = to_array(u);
            let (q, qd) = crate::base::ode::rk4_second_order(
                &to_array(q),
                &to_array(qd),
                h,
                |q, qd| c.accel(q, qd, &u),
            );
            (q.to_vec(), qd.to_vec())
        })
    }
    /// The chain as its typed `Chain<N>`, where it has `N` joints.
    pub fn typed<const N: usize>(&self) -> Option<&Chain<N>> {
        with_chain!(self, c => (c as &dyn std::any::Any).downcast_ref::<Chain<N>>())
    }
}

/// State derivative of the 2-link arm, x = [phi, phi', psi, psi'].
#[inline]
pub fn xdot(chain: &Chain<2>, x: &[f64; 4], u: &[f64; 2]) -> [f64; 4] {
    let a = chain.accel(&[x[0], x[2]], &[x[1], x[3]], u);
    [x[1], a[0], x[3], a[1]]
}

/// The 3-link arm of `models/planar3.toml`, for unit tests.
#[cfg(test)]
pub(crate) fn planar3() -> Chain<3> {
    ArmSpec::from_file(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/planar3.toml"))
        .unwrap()
        .chain::<3>()
        .unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shipped model is plausible; each unit slip warns on its own field only.
    #[test]
    fn implausible_names_unit_slips_and_spares_the_shipped_models() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut files = vec![];
        for dir in ["models", "scenarios/models"] {
            for e in std::fs::read_dir(root.join(dir)).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "toml") {
                    files.push(p);
                }
            }
        }
        assert!(files.len() >= 7, "{files:?}");
        for p in &files {
            let w = ArmSpec::from_file(p).unwrap().implausible();
            assert!(w.is_empty(), "{}: {w:?}", p.display());
        }
        let text = include_str!("../../models/geering_arm.toml");
        // The fields warned of in the shipped arm with each (from, to) replaced once.
        let slips = |edits: &[(&str, &str)]| {
            let mut t = text.to_string();
            for (from, to) in edits {
                assert!(t.contains(from), "{from}");
                t = t.replacen(from, to, 1);
            }
            let w = ArmSpec::from_toml(&t, Path::new("x.toml"))
                .unwrap()
                .implausible();
            w.into_iter().map(|w| w.field).collect::<Vec<_>>()
        };
        let slip = |from: &str, to: &str| slips(&[(from, to)]);
        // 400 mm typed as m: the length, and with it nothing else (com, gyration shrink).
        assert_eq!(
            slip("length_m = 0.4 ", "length_m = 400 "),
            ["links[0].length_m"]
        );
        assert_eq!(
            slip("[-7.0, 7.0]", "[-180, 180]"),
            ["links[1].position_limits_rad"]
        );
        // Two turns (4 pi = 12.566) is the bound: 12.5 rad passes, 12.6 warns.
        assert!(slip("[-7.0, 7.0]", "[-12.5, 12.5]").is_empty());
        assert_eq!(
            slip("[-7.0, 7.0]", "[-12.6, 12.6]"),
            ["links[1].position_limits_rad"]
        );
        // g typed as kg (the inertia scaled with it, else the file is invalid).
        assert_eq!(
            slips(&[
                ("mass_kg = 15.0", "mass_kg = 15000.0"),
                ("_kgm2 = 0.43", "_kgm2 = 430"),
            ]),
            ["links[1].mass_kg"]
        );
        assert_eq!(
            slip("_kgm2 = 0.43", "_kgm2 = 430"),
            ["links[1].inertia_about_joint_kgm2"]
        );
        assert_eq!(
            slip("torque_limit_Nm = 9.0", "torque_limit_Nm = 9e5"),
            ["links[1].torque_limit_Nm"]
        );
        assert_eq!(
            slip("radius_m = 0.03  ", "radius_m = 30  "),
            ["links[0].radius_m"]
        );
        assert_eq!(
            slip(
                "viscous_friction_Nms = 0.0\nposition_limits_rad = [-7.0",
                "viscous_friction_Nms = 900.0\nposition_limits_rad = [-7.0"
            ),
            ["links[1].viscous_friction_Nms"]
        );
        assert_eq!(
            slip("gravity_mps2 = [0.0, 0.0]", "gravity_mps2 = [0.0, -981.0]"),
            ["gravity_mps2"]
        );
    }
}
