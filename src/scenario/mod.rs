//! Scenarios: what to plan, which engines replay it, and how to judge it.
//!
//! A file (`file`, serde) is parsed once into a [`Scenario`] (`parse`): every setting
//! checked, every path resolved and built, the planner one resolved [`Planner`], the
//! engines their [`EngineConfig`]s. A `Scenario` cannot be changed; choosing engines from
//! the command line makes a new one ([`Scenario::with_engines`]). Paths inside a scenario
//! (model, MJCF, schedule, waypoints) are relative to the scenario file. Parsing collects
//! every problem of a file before it fails, so a user fixes them all at once; [`load_all`]
//! does the same across files.

pub mod file;
mod parse;

pub use file::*;
pub use parse::{dt_refused, engine_option_refused, EngineOption};

use crate::base::geometry::Obstacle;
use crate::base::model::{AnyChain, ArmSpec, Chain, State};
use crate::base::path::{BSpline, CubicSpline, JointPath};
use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use crate::plan::common::structure::Structure;
use crate::plan::direct::optimal::OptimalOptions;
use crate::plan::global::GlobalOptions;
use crate::plan::path::PhaseOptions;
use crate::sim::{EngineConfig, EngineKind};
use std::any::Any;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A path given in a scenario, built once for the arm's number of joints: a cubic spline
/// through waypoints, or a clamped cubic B-spline by control points.
#[derive(Clone)]
pub struct GivenPath {
    /// Whether it is the B-spline of control points (else the waypoints' spline).
    bspline: bool,
    /// The waypoints or control points (rad), one per row.
    points: Vec<Vec<f64>>,
    /// The built path: a `Built<N>` for the arm's N.
    built: Arc<dyn Any + Send + Sync>,
}

/// A built path of `N` joints.
enum Built<const N: usize> {
    Spline(CubicSpline<N>),
    BSpline(BSpline<N>),
}

impl GivenPath {
    /// The spline through waypoints.
    pub fn spline<const N: usize>(s: CubicSpline<N>) -> Self {
        GivenPath {
            bspline: false,
            points: s.points().iter().map(|p| p.to_vec()).collect(),
            built: Arc::new(Built::Spline(s)),
        }
    }
    /// The B-spline of control points.
    pub fn bspline<const N: usize>(b: BSpline<N>) -> Self {
        GivenPath {
            bspline: true,
            points: b.control.iter().map(|p| p.to_vec()).collect(),
            built: Arc::new(Built::BSpline(b)),
        }
    }
    /// The path as an `N`-joint path, where it has `N` joints.
    pub fn get<const N: usize>(&self) -> Option<&dyn JointPath<N>> {
        match self.built.downcast_ref::<Built<N>>()? {
            Built::Spline(p) => Some(p),
            Built::BSpline(p) => Some(p),
        }
    }
    /// Its number of joints.
    pub fn dof(&self) -> usize {
        self.points.first().map_or(0, Vec::len)
    }
    /// The waypoints or control points (rad).
    pub fn points(&self) -> &[Vec<f64>] {
        &self.points
    }
    /// What it is, for labels: the waypoints' spline or the control points' B-spline.
    pub fn describe(&self) -> &'static str {
        if self.bspline {
            "the control points' B-spline"
        } else {
            "the waypoints' spline"
        }
    }
}

impl std::fmt::Debug for GivenPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GivenPath")
            .field("bspline", &self.bspline)
            .field("points", &self.points)
            .finish()
    }
}

/// The planner of a scenario, resolved: its settings checked once, its paths built.
#[derive(Clone, Debug)]
pub enum Planner {
    /// Certified bang-bang extremals by shooting, rest to rest from the origin.
    BangBang {
        structure: Option<Structure>,
        same_pose: bool,
    },
    /// A schedule CSV replayed as given, read once when the scenario is parsed.
    Schedule { file: PathBuf, schedule: Schedule },
    /// The phase plane along a given path; torques sampled into arcs of `resolution_s`.
    Path {
        path: GivenPath,
        options: PhaseOptions,
        resolution_s: f64,
    },
    /// The global search (and its refinement); unrefined plans' torques are sampled into
    /// arcs of `resolution_s`.
    Global {
        options: GlobalOptions,
        resolution_s: f64,
    },
    /// The direct transcription, from the straight line (and `seed` when given, and the
    /// fastest path on a joint-space grid when `grid` is given: the global search of a
    /// 3-link arm).
    Optimal {
        seed: Option<GivenPath>,
        same_pose: bool,
        options: OptimalOptions,
        grid: Option<GridSpec>,
    },
}

/// The joint-space grid of a global search for an arm of any number of joints
/// ([`crate::plan::search::lattice`]).
#[derive(Clone, Debug)]
pub struct GridSpec {
    /// Largest spacing per joint (rad).
    pub spacing: Vec<f64>,
    /// Box per joint (rad); None: the joint limits.
    pub bounds: Option<Vec<[f64; 2]>>,
    /// Largest turn between consecutive edges (degrees).
    pub turn_limit_deg: f64,
}

impl GridSpec {
    /// The box searched (rad): `bounds`, else the joint `limits`.
    pub fn search_box(&self, limits: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
        self.bounds.clone().unwrap_or(limits)
    }
}

impl Planner {
    /// The kind's name as scenario files write it.
    pub fn kind(&self) -> &'static str {
        match self {
            Planner::BangBang { .. } => "bang_bang",
            Planner::Schedule { .. } => "schedule",
            Planner::Path { .. } => "path",
            Planner::Global { .. } | Planner::Optimal { grid: Some(_), .. } => "global",
            Planner::Optimal { .. } => "optimal",
        }
    }
}

/// A check that must fail, parsed: where, and optionally why.
#[derive(Clone, Debug)]
pub struct MustFailCheck {
    pub check: String,
    /// The trials it must fail in (`plan` or engine names); None: its default.
    pub trials: Option<Vec<String>>,
    pub reason: Option<String>,
}

/// A parsed scenario: immutable, every setting checked.
#[derive(Clone, Debug)]
pub struct Scenario {
    path: PathBuf,
    name: String,
    description: String,
    /// The arm model file: the scenario's `model`, joined to the scenario's folder.
    model: PathBuf,
    spec: ArmSpec,
    chain: AnyChain,
    /// MuJoCo's model file; None: generated from the arm model.
    mjcf: Option<PathBuf>,
    start: State,
    goal: Option<State>,
    planner: Planner,
    obstacles: Vec<Obstacle>,
    margin: f64,
    engines: Vec<EngineConfig>,
    tolerances: Tolerances,
    expect: Expect,
    tie_structure: Option<Structure>,
    must_fail: Vec<MustFailCheck>,
}

impl Scenario {
    /// The scenario file.
    pub fn path(&self) -> &Path {
        &self.path
    }
    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn description(&self) -> &str {
        &self.description
    }
    /// The arm model file.
    pub fn model_path(&self) -> &Path {
        &self.model
    }
    /// The arm model as read.
    pub fn spec(&self) -> &ArmSpec {
        &self.spec
    }
    /// The arm's dynamics.
    pub fn chain(&self) -> &AnyChain {
        &self.chain
    }
    /// The arm's dynamics as the typed `Chain<N>` of its `N` joints.
    pub fn typed_chain<const N: usize>(&self) -> Result<&Chain<N>> {
        self.chain.typed::<N>().ok_or_else(|| {
            Error::invalid(
                self.path.display().to_string(),
                "model",
                format!("{} links", self.chain.dof()),
                format!("{N} expected here"),
            )
        })
    }
    /// The 2-link arm's dynamics, for the planners that serve only the paper's kind of
    /// arm (parsing refuses them for others, so the error is a backstop).
    pub fn chain2(&self) -> Result<&Chain<2>> {
        self.chain.typed::<2>().ok_or_else(|| {
            Error::invalid(
                self.path.display().to_string(),
                "model",
                format!("{} links", self.chain.dof()),
                format!("the {} planner serves 2-link arms", self.planner.kind()),
            )
        })
    }
    /// MuJoCo's model of the arm.
    pub fn mjcf(&self) -> Option<&Path> {
        self.mjcf.as_deref()
    }
    pub fn start(&self) -> &State {
        &self.start
    }
    pub fn goal(&self) -> Option<&State> {
        self.goal.as_ref()
    }
    pub fn planner(&self) -> &Planner {
        &self.planner
    }
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }
    /// The smallest signed link-obstacle distance a motion may reach (m).
    pub fn margin(&self) -> f64 {
        self.margin
    }
    /// The engines that replay the plan, in the harness's order.
    pub fn engines(&self) -> &[EngineConfig] {
        &self.engines
    }
    pub fn engine(&self, kind: EngineKind) -> Option<&EngineConfig> {
        self.engines.iter().find(|e| e.kind() == kind)
    }
    pub fn tolerances(&self, kind: EngineKind) -> &EngineTolerances {
        self.tolerances.get(kind)
    }
    /// The ceiling of an engine's default final-state limits (rad, rad/s).
    pub fn ceiling(&self, kind: EngineKind) -> crate::check::Ceiling {
        self.tolerances.ceiling(kind)
    }
    pub fn expect(&self) -> &Expect {
        &self.expect
    }
    /// The tie's other structure, where the scenario expects one.
    pub fn tie_structure(&self) -> Option<&Structure> {
        self.tie_structure.as_ref()
    }
    pub fn must_fail(&self) -> &[MustFailCheck] {
        &self.must_fail
    }
    /// Whether the planner is the 2-link arm's global search (its joint-space views).
    pub fn is_global(&self) -> bool {
        matches!(self.planner, Planner::Global { .. })
    }
    /// Whether the planner is a global search of any arm (`planner.kind = "global"`).
    pub fn searches_grid(&self) -> bool {
        self.planner.kind() == "global"
    }
    /// The joint-space box the global search covers (rad): `box_rad`, else the joint
    /// limits.
    pub fn search_box(&self) -> [[f64; 2]; 2] {
        match &self.planner {
            Planner::Global { options, .. } => options.bounds.unwrap_or(self.first_two_limits()),
            _ => self.first_two_limits(),
        }
    }

    /// The position limits of joints 1 and 2 (joint 1's twice for a 1-link arm).
    fn first_two_limits(&self) -> [[f64; 2]; 2] {
        let l = self.chain.position_limits();
        [l[0], *l.get(1).unwrap_or(&l[0])]
    }

    /// The same scenario replayed only by the engines in `keep` (of those it has).
    pub fn with_engines(&self, keep: &[EngineKind]) -> Scenario {
        let mut s = self.clone();
        s.engines.retain(|e| keep.contains(&e.kind()));
        s
    }

    /// The same scenario without the engines this build lacks (their trials then do not
    /// run).
    pub fn built_engines_only(&self) -> Scenario {
        let kinds: Vec<EngineKind> = self
            .engines
            .iter()
            .map(|e| e.kind())
            .filter(|k| k.built())
            .collect();
        self.with_engines(&kinds)
    }

    /// The same global search on a grid of `cells` cells per joint over its box.
    pub fn with_grid_cells(&self, cells: usize) -> Result<Scenario> {
        if cells < 2 {
            return Err(Error::invalid("global", "--cells", cells, "must be >= 2"));
        }
        let b = self.search_box();
        let mut s = self.clone();
        match &mut s.planner {
            Planner::Global { options, .. } => {
                options.spacing = std::array::from_fn(|i| (b[i][1] - b[i][0]) / cells as f64);
                Ok(s)
            }
            Planner::Optimal { grid: Some(g), .. } => {
                let b = g.search_box(self.chain.position_limits());
                g.spacing = b.iter().map(|r| (r[1] - r[0]) / cells as f64).collect();
                Ok(s)
            }
            p => Err(Error::invalid(
                self.path.display().to_string(),
                "planner.kind",
                format!("{:?}", p.kind()),
                "`toparm global` needs planner.kind = \"global\"",
            )),
        }
    }
}

/// The scenario files named by `inputs`: files as given, folders' `*.toml` (not
/// recursive), sorted by path.
pub fn collect(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|source| Error::Io {
                path: p.clone(),
                source,
            })?;
            let mut v: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && f.extension().is_some_and(|x| x == "toml"))
                .collect();
            v.sort();
            out.extend(v);
        } else if p.is_file() {
            out.push(p.clone());
        } else {
            return Err(Error::Io {
                path: p.clone(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
            });
        }
    }
    Ok(out)
}

/// Loads every scenario; on any problem, one error listing every file's problems.
/// Scenario names must be unique (they name the output files).
pub fn load_all(paths: &[PathBuf]) -> Result<Vec<Scenario>> {
    let mut ok = Vec::new();
    let mut problems = Vec::new();
    let mut names: BTreeMap<String, PathBuf> = BTreeMap::new();
    for p in paths {
        match Scenario::from_file(p) {
            Ok(s) => {
                if let Some(prev) = names.insert(s.name().to_string(), p.clone()) {
                    problems.push(Error::invalid(
                        p.display().to_string(),
                        "name",
                        format!("{:?}", s.name()),
                        format!("already used by {}", prev.display()),
                    ));
                }
                ok.push(s);
            }
            Err(e) => problems.push(e),
        }
    }
    if problems.is_empty() {
        Ok(ok)
    } else {
        Err(Error::Scenarios {
            files: paths.len(),
            problems,
        })
    }
}
