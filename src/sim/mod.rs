//! Engines that replay a torque schedule open loop, behind one trait, and the replay
//! loop they share: steps cut exactly at every switch, torques and clearance checked.

/// MuJoCo's model of an arm, generated from its parameter file (plain text, no FFI).
pub mod mjcf;
/// MuJoCo 2.2.2 through FFI: the engine (safe code only).
#[cfg(feature = "mujoco")]
pub mod mujoco;
/// MuJoCo's raw bindings, the C error shim's declarations and the one safe owner of model + data.
#[cfg(feature = "mujoco")]
pub mod mujoco_ffi;
/// The arm as a Rapier multibody, with obstacles as colliders.
pub mod rapier;
pub mod reference;

/// The joint-space state engines are reset to and report (the model's).
pub use crate::base::model::State;
use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
pub use enum_map::{Enum, EnumMap};
use serde::{Deserialize, Serialize};

/// The three engines of the harness, in its order. Data kept per engine is an
/// [`EngineMap`], so a new variant without its entry does not compile.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Enum,
)]
#[serde(rename_all = "lowercase")]
pub enum EngineKind {
    /// RK4 of the model itself.
    Reference,
    /// MuJoCo 2.2.2 (the cargo feature `mujoco`).
    Mujoco,
    /// Rapier (rapier2d-f64).
    Rapier,
}

/// One value per engine, indexed by [`EngineKind`].
pub type EngineMap<T> = EnumMap<EngineKind, T>;

impl EngineKind {
    /// Every engine, in the harness's order. Its length is the enum's, and the check below
    /// holds its order to the declaration's, so a variant left out does not compile.
    pub const ALL: [EngineKind; <EngineKind as Enum>::LENGTH] = [
        EngineKind::Reference,
        EngineKind::Mujoco,
        EngineKind::Rapier,
    ];

    /// The name users write (`reference`, `mujoco`, `rapier`).
    pub fn name(self) -> &'static str {
        match self {
            EngineKind::Reference => "reference",
            EngineKind::Mujoco => "mujoco",
            EngineKind::Rapier => "rapier",
        }
    }

    /// The engine of a name, if it is one.
    pub fn parse(name: &str) -> Option<EngineKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether this build has the engine (MuJoCo is the cargo feature `mujoco`).
    pub fn built(self) -> bool {
        self != EngineKind::Mujoco || cfg!(feature = "mujoco")
    }

    /// The error for an engine this build lacks.
    pub fn not_built(self) -> Error {
        Error::Engine {
            engine: self.name().into(),
            message: "not built into this binary (build with the cargo feature `mujoco`)".into(),
        }
    }
}

// `ALL` lists every variant once, in declaration order.
const _: () = {
    let mut i = 0;
    while i < EngineKind::ALL.len() {
        assert!(EngineKind::ALL[i] as usize == i);
        i += 1;
    }
};

impl std::fmt::Display for EngineKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether an engine of this name is compiled into this build.
pub fn built(engine: &str) -> bool {
    EngineKind::parse(engine).is_some_and(EngineKind::built)
}

/// MuJoCo's integrators (`opt.integrator`); the MJCF's own setting is overridden.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// 4th-order Runge-Kutta: reproduces the analytic model to round-off with split steps.
    Rk4,
    /// Semi-implicit Euler: first order in dt.
    Euler,
    /// Implicit in velocity (2.2.2's `implicit`): first order in dt.
    Implicit,
}

impl std::str::FromStr for Integrator {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "rk4" => Ok(Integrator::Rk4),
            "euler" => Ok(Integrator::Euler),
            "implicit" => Ok(Integrator::Implicit),
            _ => Err(Error::invalid(
                "mujoco",
                "integrator",
                format!("{s:?}"),
                "expected one of rk4, euler, implicit",
            )),
        }
    }
}

impl std::fmt::Display for Integrator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Integrator::Rk4 => "rk4",
            Integrator::Euler => "euler",
            Integrator::Implicit => "implicit",
        })
    }
}

/// The MuJoCo engine's own options. The type exists without the cargo feature `mujoco`,
/// so that scenario files and `toparm replay` are validated alike in every build.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MujocoOptions {
    /// `opt.integrator`; the MJCF's own setting is overridden.
    pub integrator: Integrator,
}

impl Default for MujocoOptions {
    /// RK4 (2.3e-10 from the reference on type 3 at 1e-3 s).
    fn default() -> Self {
        MujocoOptions {
            integrator: Integrator::Rk4,
        }
    }
}

/// What only one engine reads, on that engine's own options type: MuJoCo's integrator,
/// Rapier's substeps and torque mode. The variant is the engine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EngineOptions {
    /// The reference has no options but its step.
    Reference,
    Mujoco(MujocoOptions),
    Rapier(rapier::RapierOptions),
}

impl EngineOptions {
    /// The engine these options are for.
    pub fn kind(&self) -> EngineKind {
        match self {
            EngineOptions::Reference => EngineKind::Reference,
            EngineOptions::Mujoco(_) => EngineKind::Mujoco,
            EngineOptions::Rapier(_) => EngineKind::Rapier,
        }
    }
}

/// One engine as configured: its step, and its own options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngineConfig {
    /// Largest step (s); steps are cut at every switch.
    pub dt: f64,
    /// The engine and what only it reads.
    pub options: EngineOptions,
}

/// [`EngineConfig`] as it serialises: `kind`, `dt`, MuJoCo's `integrator` and Rapier's
/// `substeps` (null for the other engines).
#[derive(Serialize)]
struct EngineConfigRecord {
    kind: EngineKind,
    dt: f64,
    integrator: Option<Integrator>,
    substeps: Option<usize>,
}

impl Serialize for EngineConfig {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        EngineConfigRecord {
            kind: self.kind(),
            dt: self.dt,
            integrator: self.integrator(),
            substeps: self.substeps(),
        }
        .serialize(s)
    }
}

impl EngineConfig {
    /// Each engine's defaults, the one place they live (the suite and `toparm replay`
    /// alike):
    /// - reference: RK4 at 1e-4 s. RK4 with steps cut at every switch agrees with 1e-5 s
    ///   to 6e-14 on type 3 at a tenth of a microsecond per step; the suite's tolerances
    ///   were measured at this step, so `toparm replay` uses it too (it used 1e-3 s).
    /// - MuJoCo: RK4 at 1e-3 s (2.3e-10 from the reference on type 3).
    /// - Rapier: [`rapier::DEFAULT_DT`] with 10 substeps, the measured best.
    pub fn defaults(kind: EngineKind) -> EngineConfig {
        match kind {
            EngineKind::Reference => EngineConfig {
                dt: 1e-4,
                options: EngineOptions::Reference,
            },
            EngineKind::Mujoco => EngineConfig {
                dt: 1e-3,
                options: EngineOptions::Mujoco(MujocoOptions::default()),
            },
            EngineKind::Rapier => EngineConfig {
                dt: rapier::DEFAULT_DT,
                options: EngineOptions::Rapier(rapier::RapierOptions::default()),
            },
        }
    }

    /// The engine.
    pub fn kind(&self) -> EngineKind {
        self.options.kind()
    }

    /// MuJoCo's integrator; None for the other engines.
    pub fn integrator(&self) -> Option<Integrator> {
        match &self.options {
            EngineOptions::Mujoco(m) => Some(m.integrator),
            _ => None,
        }
    }

    /// Rapier's solver substeps per step; None for the other engines.
    pub fn substeps(&self) -> Option<usize> {
        match &self.options {
            EngineOptions::Rapier(r) => Some(r.substeps),
            _ => None,
        }
    }

    /// MuJoCo's options, where this is MuJoCo.
    pub fn mujoco_mut(&mut self) -> Option<&mut MujocoOptions> {
        match &mut self.options {
            EngineOptions::Mujoco(m) => Some(m),
            _ => None,
        }
    }

    /// Rapier's options, where this is Rapier.
    pub fn rapier_mut(&mut self) -> Option<&mut rapier::RapierOptions> {
        match &mut self.options {
            EngineOptions::Rapier(r) => Some(r),
            _ => None,
        }
    }

    /// The order of the engine's integrator in dt: 4 for RK4 (the reference, MuJoCo's
    /// default), 1 for Euler, implicit Euler and Rapier's semi-implicit Euler (each
    /// measured: tests/mujoco.rs, tests/rapier.rs).
    pub fn order(&self) -> i32 {
        match &self.options {
            EngineOptions::Reference => 4,
            EngineOptions::Mujoco(m) => match m.integrator {
                Integrator::Rk4 => 4,
                _ => 1,
            },
            EngineOptions::Rapier(_) => 1,
        }
    }

    /// The same engine at 2^-`halvings` of the step, for a replay that has not
    /// converged: Rapier's substeps multiplied by 2^`halvings` (its error is first order
    /// in dt / substeps, the recorded states and the clearance's sampling stay as they
    /// are, and a substep costs less than a step: [`rapier::RapierOptions::substeps`]);
    /// the others' dt divided by 2^`halvings`, from at most `typical_s`, the schedule's
    /// typical arc (s), since steps are cut at every arc and a dt longer than the arcs
    /// would change no step.
    pub fn refined(&self, typical_s: f64, halvings: u32) -> EngineConfig {
        let mut c = *self;
        match &mut c.options {
            EngineOptions::Rapier(r) => r.substeps <<= halvings,
            _ => c.dt = self.dt.min(typical_s) / f64::from(1u32 << halvings),
        }
        c
    }

    /// E.g. "dt 1e-3 s, rk4".
    pub fn describe(&self) -> String {
        let mut s = format!("dt {:e} s", self.dt);
        match &self.options {
            EngineOptions::Reference => {}
            EngineOptions::Mujoco(m) => s += &format!(", {}", m.integrator),
            EngineOptions::Rapier(r) => s += &format!(", {} substeps", r.substeps),
        }
        s
    }

    /// Builds the engine for an arm among `obstacles`: the one constructor behind the
    /// suite and `toparm replay`. `mjcf`: MuJoCo's model file of the arm; None: the model
    /// generated from `spec` ([`mjcf::generate`]).
    pub fn build(
        &self,
        spec: &crate::base::model::ArmSpec,
        mjcf: Option<&std::path::Path>,
        obstacles: &[crate::base::geometry::Obstacle],
    ) -> Result<Box<dyn Engine>> {
        Ok(match &self.options {
            EngineOptions::Reference => Box::new(reference::Reference::with_obstacles(
                spec.any_chain()?,
                &spec.radii(),
                obstacles,
            )),
            #[cfg(not(feature = "mujoco"))]
            EngineOptions::Mujoco(_) => {
                let _ = mjcf;
                return Err(self.kind().not_built());
            }
            #[cfg(feature = "mujoco")]
            EngineOptions::Mujoco(o) => Box::new(match mjcf {
                Some(file) => mujoco::MujocoEngine::new(spec, file, obstacles, o.integrator)?,
                None => mujoco::MujocoEngine::generated(spec, obstacles, o.integrator)?,
            }),
            EngineOptions::Rapier(o) => Box::new(rapier::RapierEngine::new(spec, obstacles, *o)?),
        })
    }
}

/// What an engine reports about one step it took.
#[derive(Clone, Debug, Default)]
pub struct StepReport {
    /// Joint torques the engine really applied during the step (N m).
    pub applied: Vec<f64>,
    /// Smallest signed distance between any link and any obstacle (m), where known.
    pub clearance: Option<f64>,
}

/// A physics engine (or integrator) that can replay torques open loop.
pub trait Engine {
    /// Short name used in reports ("reference", "mujoco", "rapier").
    fn name(&self) -> String;
    /// Puts the arm at `x`.
    fn reset(&mut self, x: &State) -> Result<()>;
    /// Advances by `dt` seconds with joint torques `u` (N m) held constant.
    fn step(&mut self, u: &[f64], dt: f64) -> Result<StepReport>;
    /// The current state.
    fn state(&self) -> State;
    /// Signed clearance at the current state (m), where the engine has obstacles.
    fn clearance(&self) -> Option<f64> {
        None
    }
    /// The engine's own torque limits (N m), e.g. MuJoCo's ctrlrange; the replay counts
    /// a violation against the tighter of these and the schedule's limits.
    fn torque_limits(&self) -> Option<Vec<f64>> {
        None
    }
}

/// One replay: the state after every step and what the checks found.
#[derive(Clone, Debug, Serialize)]
pub struct Replay {
    pub engine: String,
    /// Time of each recorded state, from 0 (s).
    pub times: Vec<f64>,
    pub states: Vec<State>,
    /// Torques as applied at each step (N m), one row per step.
    pub applied: Vec<Vec<f64>>,
    pub final_state: State,
    /// Max |u| as applied per joint (N m).
    pub max_abs_torque: Vec<f64>,
    /// Steps where an applied torque exceeded its limit.
    pub torque_violations: usize,
    /// Smallest signed clearance over the replay (m); None without obstacles.
    pub min_clearance: Option<f64>,
    /// Signed clearance after each step (m); empty without obstacles.
    pub clearances: Vec<f64>,
    pub steps: usize,
    pub wall_s: f64,
}

/// Tolerance on applied |u| beyond the limit before a step counts as a violation (N m):
/// engines apply the schedule's f64 torques, so anything beyond round-off is real.
pub const TORQUE_TOL: f64 = 1e-9;

/// Replays `schedule` from `x0` with steps no longer than `dt`, each ending exactly at
/// every switch.
pub fn replay(engine: &mut dyn Engine, schedule: &Schedule, x0: &State, dt: f64) -> Result<Replay> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::invalid("replay", "dt", dt, "must be finite and > 0"));
    }
    let start = std::time::Instant::now();
    engine.reset(x0)?;
    let n = schedule.dof();
    let mut times = vec![0.0];
    let mut states = vec![engine.state()];
    let mut applied = Vec::new();
    let mut max_abs = vec![0.0f64; n];
    let mut violations = 0;
    let mut min_clear = engine.clearance();
    let mut clearances = Vec::new();
    let limits: Vec<f64> = match engine.torque_limits() {
        Some(l) => schedule
            .limits()
            .iter()
            .zip(&l)
            .map(|(a, b)| a.min(*b))
            .collect(),
        None => schedule.limits().to_vec(),
    };
    for (arc, h, t) in schedule.steps(dt) {
        let rep = engine.step(&schedule.arcs()[arc].u, h)?;
        let s = engine.state();
        if let Some(bad) = s.interleaved().iter().position(|v| !v.is_finite()) {
            return Err(Error::Engine {
                engine: engine.name(),
                message: format!(
                    "state component {bad} is not finite at step {} (t = {t} s)",
                    times.len()
                ),
            });
        }
        let mut violated = false;
        for (j, &u) in rep.applied.iter().enumerate() {
            max_abs[j] = max_abs[j].max(u.abs());
            violated |= u.abs() > limits[j] + TORQUE_TOL;
        }
        violations += violated as usize;
        if let Some(c) = rep.clearance {
            min_clear = Some(min_clear.map_or(c, |m: f64| m.min(c)));
            clearances.push(c);
        }
        applied.push(rep.applied);
        times.push(t);
        states.push(s);
    }
    if let Some(c) = engine.clearance() {
        min_clear = Some(min_clear.map_or(c, |m: f64| m.min(c)));
    }
    let final_state = states.last().cloned().expect("at least the initial state");
    Ok(Replay {
        engine: engine.name(),
        steps: times.len() - 1,
        times,
        states,
        applied,
        final_state,
        max_abs_torque: max_abs,
        torque_violations: violations,
        min_clearance: min_clear,
        clearances,
        wall_s: start.elapsed().as_secs_f64(),
    })
}
