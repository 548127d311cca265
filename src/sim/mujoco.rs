//! The MuJoCo engine: the arm's MJCF (`models/*.xml`), checked against its parameter
//! file, replayed open loop by MuJoCo 2.2.2, with obstacles as static geoms whose signed
//! distances come from MuJoCo's own contact list. Safe code only: every FFI call goes
//! through [`Sim`] in `sim::mujoco_ffi`.
//!
//! # Obstacles
//! The model text is read, obstacle geoms and explicit `<pair>`s (one per link capsule
//! and obstacle geom) are appended in extra `<size>`, `<asset>`, `<worldbody>` and
//! `<contact>` sections before `</mujoco>`, and MuJoCo parses that text from a virtual
//! file of the same name (errors name the original file). Every generated geom has
//! `contype = conaffinity = 0`; the pairs have `gap = margin + 1000 m`, so a contact
//! would be included in the solver only below -1000 m: pairs are reported, never solved,
//! and the dynamics do not change (tested bit for bit).
//! - A circle is a capsule along z through the arm's plane (half-length 1 m): in the plane
//!   z = 0 its section is exactly the disc, and MuJoCo 2.2.2 collides capsule-capsule in
//!   closed form, so the distance is exact (measured 0 error). A `cylinder` would go
//!   through libccd's MPR, whose distances within a large margin are off by up to 6 cm
//!   (measured: 0.057 m reported for a true 0.12 m at margin 5).
//! - A convex polygon is (a) one thin box per edge (half-width 1e-9 m inside the edge,
//!   outer face on the edge's line, tall enough for MuJoCo to report it at any distance,
//!   see [`edge_half_height`]): capsule-box is closed form in 2.2.2, so outside the
//!   polygon the distance to the nearest edge box is the exact distance (measured error
//!   <= 2e-9 m); and (b) a convex mesh prism of the vertices with margin 0, which MuJoCo
//!   reports only while the link overlaps the polygon, so that a link wholly inside still
//!   gives a negative value. Mesh distances themselves come from MPR and are only
//!   conservative (measured: up to 8 cm below the truth at margin 5, never above), so the
//!   mesh is used for overlap only; penetration depths are MPR's estimate.
//! - All other pairs have a margin larger than any link-obstacle distance (reach + the
//!   farthest obstacle point + 1 m), so every pair is always in the list. The clearance of
//!   a state is the minimum `contact.dist` over all link-obstacle contacts.
//! - The contact list `mj_step` leaves belongs to the state before the step, so the
//!   clearance is computed on a query copy of the data (`qpos` -> `mj_kinematics` +
//!   `mj_collision`). `step` runs `mj_step` with `mjDSBL_CONTACT`, so contacts are not
//!   even computed while stepping (no cost per RK stage, no way to push the arm).
//!
//! # Torques
//! `step` sets `ctrl = u`; the motors (gear 1, ctrlrange = the toml's limits) apply
//! `actuator_force`, which `StepReport::applied` reports, read after the step. A request
//! beyond a limit (by more than `TORQUE_TOL`) would be clamped silently by ctrlrange;
//! instead the requested value is reported as applied, so that a check against the
//! model's limits counts the step as a violation, and [`MujocoEngine::clamped_steps`]
//! counts such steps.

use super::mujoco_ffi::{sys, Obj, Sim};
use super::{Engine, State, StepReport, TORQUE_TOL};
use crate::base::geometry::Obstacle;
use crate::base::model::{AnyChain, ArmSpec, LinkSpec};
use crate::error::{Error, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub use super::Integrator;

/// MuJoCo's code of an integrator.
fn integrator_code(i: Integrator) -> sys::mjtIntegrator {
    match i {
        Integrator::Rk4 => sys::mjINT_RK4,
        Integrator::Euler => sys::mjINT_EULER,
        Integrator::Implicit => sys::mjINT_IMPLICIT,
    }
}

/// Signed distance between one link and one obstacle (m).
#[derive(Clone, Debug, PartialEq)]
pub struct PairClearance {
    /// Index into the arm's links.
    pub link: usize,
    /// Index into the obstacles given to [`MujocoEngine::new`].
    pub obstacle: usize,
    /// Negative: overlap.
    pub distance: f64,
}

/// Half-length along z of the capsules, boxes and prisms that stand for obstacles (m).
const OBSTACLE_HALF_HEIGHT: f64 = 1.0;
/// Half-height along z of a polygon's edge boxes at pair margin `margin` (m). MuJoCo
/// 2.2.2's capsule-box collision reports nothing for a capsule farther from the box than
/// a bound that grows with the box's size, whatever the pair's margin: with 1 m boxes an
/// edge 2 m from the shoulder was never reported. The measured cut-offs (boxes of
/// half-height h = 8, 46 and 58 m lost edges at 4.8, above 7.0 and at 11.3 m) fit a
/// squared distance compared with a linear bound, distance < sqrt(2 (sizes)). Boxes
/// (margin + 1)^2 tall keep every link-obstacle distance (< margin) inside it; their
/// section in the arm's plane, and so every distance, is unchanged (tests/mujoco.rs
/// sweeps polygons out to 140 m).
fn edge_half_height(margin: f64) -> f64 {
    OBSTACLE_HALF_HEIGHT.max((margin + 1.0).powi(2))
}
/// Half-width of the thin box along each polygon edge (m); distances are exact to ~2x this.
const EDGE_HALF_WIDTH: f64 = 1e-9;
/// `gap - margin` of every generated pair (m): contacts enter the solver only below -this.
const GAP_OVER_MARGIN: f64 = 1000.0;
/// Tolerance of the model-file consistency checks (relative for the mass matrix).
const MATCH_TOL: f64 = 1e-9;

/// The arm in MuJoCo 2.2.2.
pub struct MujocoEngine {
    sim: Sim,
    xml_path: PathBuf,
    integrator: Integrator,
    /// The motors' |u| limits (N m).
    limits: Vec<f64>,
    /// Geom id of each link's capsule.
    link_geoms: Vec<usize>,
    /// For each geom id: the obstacle it stands for, if any.
    geom_obstacle: Vec<Option<usize>>,
    n_obstacles: usize,
    clamped_steps: usize,
}

impl MujocoEngine {
    /// Loads `xml_path`, checks it against `spec` (one hinge joint about z per link, motors with
    /// gear 1 and ctrlrange = the torque limits, damping = viscous friction, no armature
    /// or friction loss, gravity, link capsules, and the mass matrix at 8 configurations),
    /// adds `obstacles` and selects `integrator`.
    pub fn new(
        spec: &ArmSpec,
        xml_path: &Path,
        obstacles: &[Obstacle],
        integrator: Integrator,
    ) -> Result<Self> {
        let text = std::fs::read_to_string(xml_path).map_err(|source| Error::Io {
            path: xml_path.to_path_buf(),
            source,
        })?;
        Self::from_text(spec, xml_path, &text, obstacles, integrator)
    }

    /// As [`MujocoEngine::new`], for the model generated from `spec` itself
    /// ([`super::mjcf::generate`]); messages name it `generated_<model name>.xml`.
    pub fn generated(
        spec: &ArmSpec,
        obstacles: &[Obstacle],
        integrator: Integrator,
    ) -> Result<Self> {
        let text = super::mjcf::generate(spec, &format!("the arm model {:?}", spec.name));
        let path = PathBuf::from(format!("generated_{}.xml", spec.name));
        Self::from_text(spec, &path, &text, obstacles, integrator)
    }

    /// As [`MujocoEngine::new`], for the model `text` of the file `xml_path` (which
    /// need not exist: messages name it).
    pub fn from_text(
        spec: &ArmSpec,
        xml_path: &Path,
        text: &str,
        obstacles: &[Obstacle],
        integrator: Integrator,
    ) -> Result<Self> {
        spec.validate(&spec.name)?;
        for (i, o) in obstacles.iter().enumerate() {
            o.validate(&format!("obstacles[{i}]"))?;
        }
        let chain = spec.any_chain()?;
        let link_names: Vec<&str> = spec.links.iter().map(|l| l.name.as_str()).collect();
        let reach: f64 = spec.links.iter().map(|l| l.length_m).sum::<f64>()
            + spec.links.iter().map(|l| l.radius_m).fold(0.0, f64::max);
        let (model_text, obstacle_names) =
            with_obstacles(text, xml_path, &link_names, obstacles, reach)?;
        let mut sim = Sim::load_xml(xml_path, Some(&model_text))?;
        let link_geoms = check_against_spec(&sim, spec, &chain, xml_path)?;
        let mut geom_obstacle = vec![None; sim.ngeom()];
        for (i, names) in obstacle_names.iter().enumerate() {
            for n in names {
                let g = sim.name2id(Obj::Geom, n).ok_or_else(|| Error::Engine {
                    engine: "mujoco".into(),
                    message: format!(
                        "{}: generated geom {n} is missing after loading",
                        xml_path.display()
                    ),
                })?;
                geom_obstacle[g] = Some(i);
            }
        }
        sim.set_integrator(integrator_code(integrator));
        sim.reset()?;
        Ok(MujocoEngine {
            sim,
            xml_path: xml_path.to_path_buf(),
            integrator,
            limits: spec.torque_limits(),
            link_geoms,
            geom_obstacle,
            n_obstacles: obstacles.len(),
            clamped_steps: 0,
        })
    }

    /// The MJCF file this engine was loaded from.
    pub fn xml_path(&self) -> &Path {
        &self.xml_path
    }

    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The motors' |u| limits, equal to the model file's (N m).
    pub fn torque_limits(&self) -> Vec<f64> {
        self.limits.clone()
    }

    /// Steps since construction whose request exceeded a limit (reported, not clamped).
    pub fn clamped_steps(&self) -> usize {
        self.clamped_steps
    }

    /// Read access to the loaded MuJoCo model and data.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// MuJoCo's joint-space mass matrix (`mj_fullM` after `mj_forward`) at `q` (kg m^2).
    pub fn mass_matrix(&self, q: &[f64]) -> Result<Vec<Vec<f64>>> {
        let n = self.limits.len();
        let f = self.sim.query_forward(q, &vec![0.0; n], &vec![0.0; n])?;
        Ok(f.mass_matrix.chunks(n).map(<[f64]>::to_vec).collect())
    }

    /// MuJoCo's joint accelerations (`qacc` after `mj_forward`) at state `x` with ctrl `u`
    /// (rad/s^2). MuJoCo clamps `u` to ctrlrange here.
    pub fn forward_accel(&self, x: &State, u: &[f64]) -> Result<Vec<f64>> {
        let f = self.sim.query_forward(&x.q, &x.qd, u)?;
        Ok(f.qacc)
    }

    /// Signed distance of every (link, obstacle) pair at joint angles `q` (m), from
    /// MuJoCo's contact list: the minimum `dist` over the pair's contacts.
    pub fn pair_clearances(&self, q: &[f64]) -> Result<Vec<PairClearance>> {
        let contacts = self.sim.query_contacts(q)?;
        let mut best = vec![vec![f64::INFINITY; self.link_geoms.len()]; self.n_obstacles];
        for c in &contacts {
            let link = |g: usize| self.link_geoms.iter().position(|&l| l == g);
            let obs = |g: usize| self.geom_obstacle.get(g).copied().flatten();
            let (l, o) = match (link(c.geom1), obs(c.geom2), link(c.geom2), obs(c.geom1)) {
                (Some(l), Some(o), _, _) | (_, _, Some(l), Some(o)) => (l, o),
                _ => continue,
            };
            if c.exclude == 0 {
                return Err(self.fail(format!(
                    "the contact of link {} with obstacle {o} (dist {}) entered the solver: obstacle pairs must be reported only",
                    l + 1,
                    c.dist
                )));
            }
            best[o][l] = best[o][l].min(c.dist);
        }
        let mut out = Vec::with_capacity(self.link_geoms.len() * self.n_obstacles);
        for (o, per_link) in best.iter().enumerate() {
            for (l, &d) in per_link.iter().enumerate() {
                if !d.is_finite() {
                    return Err(self.fail(format!(
                        "MuJoCo reported no contact for link {} and obstacle {o} at q = {q:?}",
                        l + 1
                    )));
                }
                out.push(PairClearance {
                    link: l,
                    obstacle: o,
                    distance: d,
                });
            }
        }
        Ok(out)
    }

    /// The smallest signed link-obstacle distance at `q` (m); None without obstacles.
    pub fn clearance_at(&self, q: &[f64]) -> Result<Option<f64>> {
        if self.n_obstacles == 0 {
            return Ok(None);
        }
        Ok(self
            .pair_clearances(q)?
            .iter()
            .map(|p| p.distance)
            .reduce(f64::min))
    }

    fn fail(&self, message: String) -> Error {
        Error::Engine {
            engine: "mujoco".into(),
            message: format!("{}: {message}", self.xml_path.display()),
        }
    }
}

impl Engine for MujocoEngine {
    fn name(&self) -> String {
        "mujoco".into()
    }
    fn torque_limits(&self) -> Option<Vec<f64>> {
        Some(MujocoEngine::torque_limits(self))
    }

    fn reset(&mut self, x: &State) -> Result<()> {
        let n = self.limits.len();
        if x.q.len() != n || x.qd.len() != n {
            return Err(Error::invalid(
                "mujoco reset",
                "state",
                format!("{x:?}"),
                format!("needs {n} joint angles and {n} rates"),
            ));
        }
        if let Some(v) = x.interleaved().iter().find(|v| !v.is_finite()) {
            return Err(Error::invalid("mujoco reset", "state", v, "must be finite"));
        }
        self.sim.reset()?;
        self.sim.set_state(&x.q, &x.qd)
    }

    fn step(&mut self, u: &[f64], dt: f64) -> Result<StepReport> {
        if u.len() != self.limits.len() {
            return Err(Error::invalid(
                "mujoco step",
                "u",
                format!("{u:?}"),
                format!("needs {} torques", self.limits.len()),
            ));
        }
        if let Some(v) = u.iter().find(|v| !v.is_finite()) {
            return Err(Error::invalid("mujoco step", "u", v, "must be finite"));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::invalid(
                "mujoco step",
                "dt",
                dt,
                "must be finite and > 0",
            ));
        }
        // Checked before ctrl is set: MuJoCo's ctrlrange would clamp silently.
        let over: Vec<bool> = u
            .iter()
            .zip(&self.limits)
            .map(|(v, m)| v.abs() > m + TORQUE_TOL)
            .collect();
        self.sim.set_ctrl(u)?;
        self.sim.set_timestep(dt);
        // Obstacle pairs never act on the arm; they are evaluated on the query copy only.
        self.sim.step_without_contacts()?;
        let force = self.sim.actuator_force();
        let applied: Vec<f64> = (0..u.len())
            .map(|j| if over[j] { u[j] } else { force[j] })
            .collect();
        if over.iter().any(|&o| o) {
            self.clamped_steps += 1;
        }
        let clearance = self.clearance_at(&self.sim.qpos())?;
        Ok(StepReport { applied, clearance })
    }

    fn state(&self) -> State {
        State {
            q: self.sim.qpos(),
            qd: self.sim.qvel(),
        }
    }

    /// At the current state. A failed MuJoCo query (which `step` reports as an error)
    /// reads here as -infinity: unknown counts as a collision.
    fn clearance(&self) -> Option<f64> {
        if self.n_obstacles == 0 {
            return None;
        }
        Some(
            self.clearance_at(&self.sim.qpos())
                .ok()
                .flatten()
                .unwrap_or(f64::NEG_INFINITY),
        )
    }
}

/// Appends the obstacles' geoms and pairs to the model text. Returns the text and, per
/// obstacle, the names of its geoms.
fn with_obstacles(
    text: &str,
    path: &Path,
    links: &[&str],
    obstacles: &[Obstacle],
    reach: f64,
) -> Result<(String, Vec<Vec<String>>)> {
    if obstacles.is_empty() {
        return Ok((text.to_string(), Vec::new()));
    }
    let end = text.rfind("</mujoco>").ok_or_else(|| Error::Parse {
        path: path.to_path_buf(),
        message: "no closing </mujoco> tag".into(),
    })?;
    let far = obstacles
        .iter()
        .map(|o| match o {
            Obstacle::Circle { center_m, radius_m } => center_m[0].hypot(center_m[1]) + radius_m,
            Obstacle::Polygon { vertices_m } => vertices_m
                .iter()
                .map(|v| v[0].hypot(v[1]))
                .fold(0.0, f64::max),
        })
        .fold(0.0, f64::max);
    let margin = far + reach + 1.0;
    let gap = margin + GAP_OVER_MARGIN;
    let h = OBSTACLE_HALF_HEIGHT;
    let (mut assets, mut geoms, mut pairs) = (String::new(), String::new(), String::new());
    let mut names = Vec::new();
    let mut ncon = 0usize;
    // `writeln!` into a String cannot fail.
    for (i, o) in obstacles.iter().enumerate() {
        let base = format!("toparm_obstacle{i}");
        let mut mine = Vec::new();
        let pair = |pairs: &mut String, geom: &str, margin: f64, gap: f64| {
            for l in links {
                let _ = writeln!(
                    pairs,
                    r#"    <pair geom1="{l}" geom2="{geom}" margin="{margin}" gap="{gap}"/>"#
                );
            }
        };
        match o {
            Obstacle::Circle { center_m, radius_m } => {
                let _ = writeln!(
                    geoms,
                    r#"    <geom name="{base}" type="capsule" pos="{} {} 0" size="{radius_m} {h}" contype="0" conaffinity="0"/>"#,
                    center_m[0], center_m[1]
                );
                pair(&mut pairs, &base, margin, gap);
                mine.push(base);
                ncon += 2 * links.len();
            }
            Obstacle::Polygon { vertices_m } => {
                let n = vertices_m.len();
                for k in 0..n {
                    let (a, b) = (vertices_m[k], vertices_m[(k + 1) % n]);
                    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                    let len = dx.hypot(dy);
                    // Inward normal of a counter-clockwise polygon: the edge turned left.
                    let (nx, ny) = (-dy / len, dx / len);
                    let w = EDGE_HALF_WIDTH;
                    let (cx, cy) = (0.5 * (a[0] + b[0]) + nx * w, 0.5 * (a[1] + b[1]) + ny * w);
                    let half = 0.5 * dy.atan2(dx);
                    let name = format!("{base}_edge{k}");
                    let _ = writeln!(
                        geoms,
                        r#"    <geom name="{name}" type="box" pos="{cx} {cy} 0" quat="{} 0 0 {}" size="{} {w} {}" contype="0" conaffinity="0"/>"#,
                        half.cos(),
                        half.sin(),
                        0.5 * len,
                        edge_half_height(margin)
                    );
                    pair(&mut pairs, &name, margin, gap);
                    mine.push(name);
                    ncon += 2 * links.len();
                }
                let mesh = format!("{base}_prism");
                let mut verts = String::new();
                for z in [-h, h] {
                    for v in vertices_m {
                        let _ = write!(verts, "{} {} {z} ", v[0], v[1]);
                    }
                }
                let _ = writeln!(
                    assets,
                    r#"    <mesh name="{mesh}" vertex="{}"/>"#,
                    verts.trim_end()
                );
                let name = format!("{base}_hull");
                let _ = writeln!(
                    geoms,
                    r#"    <geom name="{name}" type="mesh" mesh="{mesh}" contype="0" conaffinity="0"/>"#
                );
                // Margin 0: reported only while overlapping.
                pair(&mut pairs, &name, 0.0, GAP_OVER_MARGIN);
                mine.push(name);
                ncon += links.len();
            }
        }
        names.push(mine);
    }
    let mut out = String::with_capacity(text.len() + geoms.len() + pairs.len() + 512);
    out.push_str(&text[..end]);
    let _ = writeln!(
        out,
        "  <!-- added by toparm: {} obstacles (reported pairs, never solved) -->",
        obstacles.len()
    );
    let _ = writeln!(out, r#"  <size nconmax="{}"/>"#, ncon + 100);
    if !assets.is_empty() {
        let _ = writeln!(out, "  <asset>\n{assets}  </asset>");
    }
    let _ = writeln!(out, "  <worldbody>\n{geoms}  </worldbody>");
    let _ = writeln!(out, "  <contact>\n{pairs}  </contact>");
    out.push_str(&text[end..]);
    Ok((out, names))
}

/// Checks the loaded MJCF against the arm's parameter file; returns the link geom ids.
/// The stages run in this order, and the first mismatch is the error: the counts, then
/// per link its joint, its actuator and its capsule, then the capsules' placement, the
/// gravity and the mass matrix.
fn check_against_spec(
    sim: &Sim,
    spec: &ArmSpec,
    chain: &AnyChain,
    path: &Path,
) -> Result<Vec<usize>> {
    let c = SpecCheck {
        sim,
        spec,
        chain,
        ctx: format!("{} (vs arm model {})", path.display(), spec.name),
    };
    c.counts()?;
    let mut link_geoms = vec![0usize; spec.dof()];
    for (j, link) in spec.links.iter().enumerate() {
        let jname = sim
            .id2name(Obj::Joint, j)
            .unwrap_or_else(|| format!("#{j}"));
        c.joint(j, link, &jname)?;
        c.actuator(j, link)?;
        link_geoms[j] = c.link_geom(j, link, &jname)?;
    }
    c.placement(&link_geoms)?;
    c.gravity()?;
    c.mass_matrix()?;
    Ok(link_geoms)
}

/// Whether a value of the loaded model matches the arm model's `b`, to [`MATCH_TOL`]
/// relative.
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= MATCH_TOL * (1.0 + b.abs())
}

/// The loaded MJCF and the arm model it must match ([`check_against_spec`]).
struct SpecCheck<'a> {
    sim: &'a Sim,
    spec: &'a ArmSpec,
    chain: &'a AnyChain,
    /// The file and the arm model, for the errors.
    ctx: String,
}

impl SpecCheck<'_> {
    /// The error of a mismatch.
    fn bad(&self, field: String, value: String, reason: String) -> Error {
        Error::invalid(&self.ctx, field, value, reason)
    }

    /// One hinge joint per link, each with one motor.
    fn counts(&self) -> Result<()> {
        let (sim, dof) = (self.sim, self.spec.dof());
        for (field, n) in [
            ("nq", sim.nq()),
            ("nv", sim.nv()),
            ("njnt", sim.njnt()),
            ("nu", sim.nu()),
        ] {
            if n != dof {
                return Err(self.bad(
                    field.into(),
                    n.to_string(),
                    format!(
                        "must be {dof}: one hinge joint per link, each with one motor, as in \
                         the arm model's {dof} links"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Joint `j` (named `jname`): a hinge about z, in the links' order, its range the
    /// link's limits (or none), its damping the link's friction, no armature or friction
    /// loss.
    fn joint(&self, j: usize, link: &LinkSpec, jname: &str) -> Result<()> {
        let sim = self.sim;
        if sim.jnt_type()[j] != sys::mjJNT_HINGE as i32 {
            return Err(self.bad(
                format!("joint {jname}: type"),
                sim.jnt_type()[j].to_string(),
                "must be a hinge".into(),
            ));
        }
        let axis = &sim.jnt_axis()[3 * j..3 * j + 3];
        if !(close(axis[0], 0.0) && close(axis[1], 0.0) && close(axis[2], 1.0)) {
            return Err(self.bad(
                format!("joint {jname}: axis"),
                format!("{axis:?}"),
                "must be 0 0 1 (the arm moves in the x-y plane)".into(),
            ));
        }
        if sim.jnt_qposadr()[j] as usize != j || sim.jnt_dofadr()[j] as usize != j {
            return Err(self.bad(
                format!("joint {jname}: order"),
                j.to_string(),
                "joints must be in the links' order, one dof each".into(),
            ));
        }
        if sim.jnt_limited()[j] != 0 {
            let r = &sim.jnt_range()[2 * j..2 * j + 2];
            let matches = link
                .position_limits_rad
                .is_some_and(|[lo, hi]| close(r[0], lo) && close(r[1], hi));
            if !matches {
                return Err(self.bad(
                    format!("joint {jname}: range"),
                    format!("{r:?}"),
                    format!(
                        "must equal links[{j}].position_limits_rad = {:?} or be unlimited",
                        link.position_limits_rad
                    ),
                ));
            }
        }
        for (field, v, want) in [
            ("damping", sim.dof_damping()[j], link.viscous_friction_nms),
            ("armature", sim.dof_armature()[j], 0.0),
            ("frictionloss", sim.dof_frictionloss()[j], 0.0),
        ] {
            if !close(v, want) {
                return Err(self.bad(
                    format!("joint {jname}: {field}"),
                    v.to_string(),
                    format!("must be {want} to match the arm model"),
                ));
            }
        }
        Ok(())
    }

    /// Actuator `j` drives joint `j` as a plain motor with gear 1 and ctrlrange = +-limit.
    fn actuator(&self, j: usize, link: &LinkSpec) -> Result<()> {
        let sim = self.sim;
        let aname = sim
            .id2name(Obj::Actuator, j)
            .unwrap_or_else(|| format!("#{j}"));
        let lim = link.torque_limit_nm;
        let range = &sim.actuator_ctrlrange()[2 * j..2 * j + 2];
        if sim.actuator_ctrllimited()[j] == 0 || !(close(range[0], -lim) && close(range[1], lim)) {
            let shown = if sim.actuator_ctrllimited()[j] == 0 {
                "unlimited".to_string()
            } else {
                format!("{} {}", range[0], range[1])
            };
            return Err(self.bad(
                format!("actuator {aname}: ctrlrange"),
                shown,
                format!("must be ctrllimited with ctrlrange -{lim} {lim} (links[{j}].torque_limit_Nm = {lim})"),
            ));
        }
        if sim.actuator_trntype()[j] != sys::mjTRN_JOINT as i32
            || sim.actuator_trnid()[2 * j] as usize != j
        {
            return Err(self.bad(
                format!("actuator {aname}: joint"),
                sim.actuator_trnid()[2 * j].to_string(),
                format!("actuator {j} must drive joint {j}"),
            ));
        }
        let gear = &sim.actuator_gear()[6 * j..6 * j + 6];
        if !(close(gear[0], 1.0) && gear[1..].iter().all(|&g| g == 0.0)) {
            return Err(self.bad(
                format!("actuator {aname}: gear"),
                format!("{gear:?}"),
                "must be 1".into(),
            ));
        }
        let ng = sys::mjNGAIN as usize;
        let gain = &sim.actuator_gainprm()[ng * j..ng * j + ng];
        let nb = sys::mjNBIAS as usize;
        let bias = &sim.actuator_biasprm()[nb * j..nb * j + nb];
        let plain = sim.actuator_dyntype()[j] == sys::mjDYN_NONE as i32
            && sim.actuator_gaintype()[j] == sys::mjGAIN_FIXED as i32
            && sim.actuator_biastype()[j] == sys::mjBIAS_NONE as i32
            && close(gain[0], 1.0)
            && bias.iter().all(|&b| b == 0.0)
            && sim.actuator_forcelimited()[j] == 0;
        if !plain {
            return Err(self.bad(
                format!("actuator {aname}: type"),
                "not a motor".into(),
                "must be a <motor> (force = ctrl) without forcerange".into(),
            ));
        }
        Ok(())
    }

    /// The link's capsule, named as the link, on the joint's body, joint to joint: its
    /// geom id.
    fn link_geom(&self, j: usize, link: &LinkSpec, jname: &str) -> Result<usize> {
        let sim = self.sim;
        let g = sim.name2id(Obj::Geom, &link.name).ok_or_else(|| {
            self.bad(
                format!("geom {}", link.name),
                "missing".into(),
                format!("links[{j}] needs a capsule geom named {:?}", link.name),
            )
        })?;
        let size = &sim.geom_size()[3 * g..3 * g + 3];
        if sim.geom_type()[g] != sys::mjGEOM_CAPSULE as i32
            || sim.geom_bodyid()[g] != sim.jnt_bodyid()[j]
        {
            return Err(self.bad(
                format!("geom {}", link.name),
                format!("type {}", sim.geom_type()[g]),
                format!("must be a capsule on the body of joint {jname}"),
            ));
        }
        if !close(size[0], link.radius_m) {
            return Err(self.bad(
                format!("geom {}: radius", link.name),
                size[0].to_string(),
                format!("must equal links[{j}].radius_m = {}", link.radius_m),
            ));
        }
        if !close(2.0 * size[1], link.length_m) {
            return Err(self.bad(
                format!("geom {}: length", link.name),
                (2.0 * size[1]).to_string(),
                format!("must equal links[{j}].length_m = {}", link.length_m),
            ));
        }
        Ok(g)
    }

    /// Link capsules lie joint to joint: centre and axis at two configurations.
    fn placement(&self, link_geoms: &[usize]) -> Result<()> {
        let (sim, spec, dof) = (self.sim, self.spec, self.spec.dof());
        let poses = [
            vec![0.0; dof],
            (0..dof).map(|j| 0.7 - 2.6 * j as f64).collect(),
        ];
        for q in poses {
            let joints = self.chain.joint_positions(&q);
            for (j, &g) in link_geoms.iter().enumerate() {
                let (pos, mat) = sim.query_geom_pose(&q, g)?;
                let (a, b) = (joints[j], joints[j + 1]);
                let centre = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
                let dir = [
                    (b[0] - a[0]) / spec.links[j].length_m,
                    (b[1] - a[1]) / spec.links[j].length_m,
                ];
                // The capsule's axis is the geom frame's z axis: column 2 of the row-major
                // xmat.
                let axis = [mat[2], mat[5], mat[8]];
                let on_axis = (close(axis[0], dir[0]) && close(axis[1], dir[1]))
                    || (close(axis[0], -dir[0]) && close(axis[1], -dir[1]));
                if !(close(pos[0], centre[0])
                    && close(pos[1], centre[1])
                    && close(pos[2], 0.0)
                    && on_axis)
                {
                    return Err(self.bad(
                        format!("geom {}: placement", spec.links[j].name),
                        format!("centre {pos:?}, axis {axis:?} at q = {q:?}"),
                        format!(
                            "must run from joint {} to the next joint (centre {centre:?})",
                            j + 1
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The model's gravity in the plane, 0 along z.
    fn gravity(&self) -> Result<()> {
        let g = self.sim.gravity();
        let want = [self.spec.gravity_mps2[0], self.spec.gravity_mps2[1], 0.0];
        if !(0..3).all(|i| close(g[i], want[i])) {
            return Err(self.bad(
                "option: gravity".into(),
                format!("{g:?}"),
                format!("must be {want:?} (gravity_mps2 in the plane, 0 along z)"),
            ));
        }
        Ok(())
    }

    /// Masses, centres, inertias and lengths all show in M(q), which depends on the
    /// relative angles only: 8 configurations, each relative angle swept.
    fn mass_matrix(&self) -> Result<()> {
        let dof = self.spec.dof();
        for k in 0..8 {
            let q: Vec<f64> = (0..dof)
                .map(|j| {
                    if j == 0 {
                        0.3
                    } else {
                        -2.0 + 0.5 * ((k + 3 * j) % 8) as f64
                    }
                })
                .collect();
            let f = self
                .sim
                .query_forward(&q, &vec![0.0; dof], &vec![0.0; dof])?;
            let m = self.chain.mass_matrix(&q);
            let scale = m.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
            for (e, (&got, &want)) in f.mass_matrix.iter().zip(m.iter().flatten()).enumerate() {
                if (got - want).abs() > MATCH_TOL * scale {
                    return Err(self.bad(
                        format!("mass matrix M[{}][{}] at q = {q:?}", e / dof, e % dof),
                        got.to_string(),
                        format!(
                            "the arm model gives {want} (check the bodies' <inertial> and \
                             positions)"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
