//! Recordings: every Rerun call lives here (its API moves between versions), and the
//! per-scenario CSV files.
//!
//! Entity paths (stable; the README's table documents them), `SOURCE` being `plan`,
//! `reference`, `mujoco` or `rapier`, on the timeline `time` (s):
//! - `world/arm/SOURCE`: the arm as a polyline base-elbow-tip (m), one colour per source;
//! - `world/tip_path/SOURCE` (static): the tip's whole path;
//! - `world/obstacles` (static): obstacle outlines; `world/base`, `world/reach` (static):
//!   the base and the circle the arm can reach;
//! - `torque/SOURCE/u1`, `torque/SOURCE/u2`: torques as applied (N m);
//! - `joint/SOURCE/phi`, `joint/SOURCE/psi` (rad); `rate/SOURCE/phi_dot`, `.../psi_dot` (rad/s);
//! - `switching/h1`, `switching/h2`: the plan's switching functions (bang-bang plans);
//! - `phase/limit_curve`, `phase/profile`, `phase/switch_points` (static) and `phase/now`:
//!   the phase plane (lambda, mu) of path plans;
//! - `clearance/SOURCE`: the smallest signed link-obstacle distance (m);
//! - global plans (static unless noted), in joint space (phi, psi in rad):
//!   `cspace/obstacles` (CO(b), filled), `cspace/start`, `cspace/goal` (these three and
//!   the shadows also when the search found no path), `cspace/grid/free`, `cspace/grid/blocked`,
//!   `cspace/candidates/K` (grid paths), `cspace/optimised`, `cspace/control_points`,
//!   `cspace/free_optimum`, and `cspace/now` on the timeline; in the workspace
//!   `world/shadows/elbow_left`, `world/shadows/elbow_right` (eq. 2.5); refined global
//!   plans also `cspace/search` and `world/tip_path/search` (the search's B-spline
//!   motion, faint) and, where the motion touches an obstacle, `world/contacts/arm`,
//!   `world/contacts/points` and `cspace/contacts` (labelled with time, link and kind);
//! - `error/SOURCE`: max |x(T) - x_plan(T)| at the final time;
//! - `summary` (static): the plan, its non-bang arcs (what each rides) and the trials and
//!   their checks, as markdown.

use super::{thinned, tracks, Track};
use crate::base::atomic::{commit_temp, temp_path};
use crate::base::model::State;
use crate::error::{Error, Result};
use crate::pipeline::{Run, Trial};
use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial2DView, TextDocumentView,
    TimeSeriesView, Vertical,
};
use rerun::{
    Color, LineStrips2D, Points2D, RecordingStream, Scalars, SeriesLines, TextDocument, TimeColumn,
    Transform3D,
};
use std::path::Path;

/// The timeline of every recording (s).
pub const TIMELINE: &str = "time";
/// Arm poses are drawn every this many seconds (the scalars keep every step).
pub const FRAME_S: f64 = 1.0 / 200.0;

/// One colour per source, so a divergence shows at a glance.
pub fn colour(source: &str) -> Color {
    match source {
        "plan" => Color::from_rgb(230, 230, 230),
        "reference" => Color::from_rgb(80, 200, 120),
        "mujoco" => Color::from_rgb(255, 150, 40),
        "rapier" => Color::from_rgb(70, 140, 255),
        // The obstacle-free optimum that a global plan had to avoid.
        "free" => Color::from_rgb(255, 70, 70),
        _ => Color::from_rgb(200, 80, 200),
    }
}

/// One colour per joint for per-joint plots (the first two as the 2-link recordings have
/// always drawn h1, h2).
fn joint_colour(j: usize) -> Color {
    ["mujoco", "rapier", "reference", "free", "other", "plan"]
        .get(j)
        .map_or(Color::WHITE, |s| colour(s))
}

/// The plan carries switching functions (a certified bang-bang plan).
fn has_switching(p: &crate::plan::outcome::Plan) -> bool {
    p.samples.first().is_some_and(|s| s.h.is_some())
}

fn rr_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        what: "recording",
        message: e.to_string(),
    }
}

fn send_scalars(
    rec: &RecordingStream,
    path: &Path,
    entity: &str,
    t: &[f64],
    v: Vec<f64>,
) -> Result<()> {
    rec.send_columns(
        entity,
        [TimeColumn::new_duration_secs(TIMELINE, t.iter().copied())],
        Scalars::new(v)
            .columns_of_unit_batches()
            .map_err(|e| rr_err(path, e))?,
    )
    .map_err(|e| rr_err(path, e))
}

/// A static y-up mirror on each of `branches`: the data stay in the plane's (or joint
/// space's) coordinates, y up, and Rerun's y-down 2D views draw them the right way up.
fn mirror_y(rec: &RecordingStream, path: &Path, branches: &[&str]) -> Result<()> {
    for branch in branches {
        rec.log_static(*branch, &Transform3D::from_scale((1.0, -1.0, 1.0)))
            .map_err(|e| rr_err(path, e))?;
    }
    Ok(())
}

/// Logs `strips` once at `entity`, coloured `c`, with line radius `radius` (view units).
fn static_strips(
    rec: &RecordingStream,
    path: &Path,
    entity: impl Into<rerun::EntityPath>,
    strips: impl IntoIterator<Item = Vec<[f32; 2]>>,
    c: Color,
    radius: f32,
) -> Result<()> {
    let strips = LineStrips2D::new(strips)
        .with_colors([c])
        .with_radii([radius]);
    rec.log_static(entity, &strips).map_err(|e| rr_err(path, e))
}

/// Logs `points` once at `entity`, coloured `c`, with radius `radius` (view units).
fn static_points(
    rec: &RecordingStream,
    path: &Path,
    entity: impl Into<rerun::EntityPath>,
    points: impl IntoIterator<Item = [f32; 2]>,
    c: Color,
    radius: f32,
) -> Result<()> {
    let points = Points2D::new(points).with_colors([c]).with_radii([radius]);
    rec.log_static(entity, &points).map_err(|e| rr_err(path, e))
}

/// A point of the plane or of joint space, as the viewer takes it.
fn f32xy(p: &[f64]) -> [f32; 2] {
    [p[0] as f32, p[1] as f32]
}

/// One time series at `entity`: its style (legend `name`, colour `c`), then values `v` at
/// times `t` (s).
#[allow(clippy::too_many_arguments)]
fn plot(
    rec: &RecordingStream,
    path: &Path,
    entity: &str,
    name: &str,
    c: Color,
    t: &[f64],
    v: Vec<f64>,
) -> Result<()> {
    series(rec, path, entity, name, c)?;
    send_scalars(rec, path, entity, t, v)
}

fn series(rec: &RecordingStream, path: &Path, entity: &str, name: &str, c: Color) -> Result<()> {
    rec.log_static(
        entity,
        &SeriesLines::new()
            .with_names([name])
            .with_colors([c])
            .with_widths([1.5f32]),
    )
    .map_err(|e| rr_err(path, e))
}

/// The default layout: the arm on the left, the time series on the right.
fn blueprint(run: &Run) -> Blueprint {
    let mut plots: Vec<ContainerLike> = vec![
        TimeSeriesView::new("Torque (N m)")
            .with_origin("torque")
            .into(),
        TimeSeriesView::new("Joint angles (rad)")
            .with_origin("joint")
            .into(),
        TimeSeriesView::new("Joint rates (rad/s)")
            .with_origin("rate")
            .into(),
    ];
    if run.plan().is_ok_and(has_switching) {
        plots.push(
            TimeSeriesView::new("Switching functions")
                .with_origin("switching")
                .into(),
        );
    }
    if !run.scenario.obstacles().is_empty() {
        plots.push(
            TimeSeriesView::new("Clearance (m)")
                .with_origin("clearance")
                .into(),
        );
    }
    let mut left: Vec<ContainerLike> = vec![ContainerLike::from(
        Spatial2DView::new("Arm (m)").with_origin("world"),
    )];

    if run.plan().is_ok_and(|p| p.phase().is_some()) {
        left.push(
            Spatial2DView::new("Phase plane (lambda, mu in 1/s)")
                .with_origin("phase")
                .into(),
        );
    }
    left.push(
        TextDocumentView::new("Checks")
            .with_origin("summary")
            .into(),
    );
    if run.scenario.is_global() {
        // Global plans: the arm and the joint-space search side by side, large; the
        // phase plane, torques and clearance beside them (only the checks where the
        // planner found no path).
        let mut right: Vec<ContainerLike> = Vec::new();
        if let Ok(p) = run.plan() {
            right.push(
                Spatial2DView::new(if p.refinement().is_some() {
                    "Phase plane of the search's B-spline (lambda, mu in 1/s)"
                } else {
                    "Phase plane (lambda, mu in 1/s)"
                })
                .with_origin("phase")
                .into(),
            );
            right.push(
                TimeSeriesView::new("Torque (N m)")
                    .with_origin("torque")
                    .into(),
            );
            right.push(
                TimeSeriesView::new("Clearance (m)")
                    .with_origin("clearance")
                    .into(),
            );
        }
        right.push(
            TextDocumentView::new("Checks")
                .with_origin("summary")
                .into(),
        );
        return Blueprint::new(Horizontal::new([
            Spatial2DView::new(
                "Arm (m): obstacles, shadows, free optimum (red), contacts (yellow)",
            )
            .with_origin("world")
            .into(),
            Spatial2DView::new(
                "Joint space (phi, psi in rad): grid, candidates, plan (green), search (faint), \
                 contacts (yellow)",
            )
            .with_origin("cspace")
            .into(),
            Vertical::new(right).into(),
        ]))
        .with_auto_views(false);
    }
    Blueprint::new(Horizontal::new([
        Vertical::new(left).into(),
        Vertical::new(plots).into(),
    ]))
    .with_auto_views(false)
}

fn summary_markdown(run: &Run, trials: &[Trial]) -> String {
    let s = run.scenario;
    let mut m = format!("# {}\n\n{}\n\n", s.name(), s.description());
    if let Ok(p) = run.plan() {
        m += &format!(
            "**Plan:** {}, T = {:.10} s (solved in {:.3} s)\n\n",
            p.label, p.t_final, p.solve_s
        );
        m += &arcs_markdown(p);
    }
    m += "| trial | check | result | measured |\n|---|---|---|---|\n";
    for t in trials {
        let expected = crate::pipeline::expected_failures(s, &t.trial);
        for c in &t.checks {
            m += &format!(
                "| {} | {} | {} | {} |\n",
                t.trial,
                c.name,
                match (c.passed, expected.contains(c.name)) {
                    (true, false) => "pass",
                    (false, true) => "fail (expected)",
                    (false, false) => "**FAIL**",
                    (true, true) => "**passed, expected to fail**",
                },
                c.detail.replace('|', "\\|")
            );
        }
        m += &format!(
            "| **{}** | | **{}** | |\n",
            t.trial,
            if t.passed { "PASS" } else { "FAIL" }
        );
    }
    m
}

/// The refined plan's non-bang arcs as a table: joint, kind, times, the constraint each
/// rides and whether the plan solves it (empty where there are none).
fn arcs_markdown(p: &crate::plan::outcome::Plan) -> String {
    let Some(r) = p.refinement().filter(|r| !r.arcs.is_empty()) else {
        return String::new();
    };
    let mut m = String::from("**Non-bang arcs:**\n\n");
    m += "| torque | kind | from (s) | to (s) | constraint | solved |\n";
    m += "|---|---|---|---|---|---|\n";
    for a in &r.arcs {
        m += &format!(
            "| u{} | {} | {:.6} | {:.6} | {} | {} |\n",
            a.joint,
            a.kind.name(),
            a.start,
            a.end,
            a.constraint.replace('|', "\\|"),
            match a.solved_by {
                "exact" => "yes",
                "regularised" => "smoothed: the direct solve with a torque-rate penalty",
                _ => "no: the direct torques",
            }
        );
    }
    m + "\n"
}

/// Writes the scenario's recording to `path` (a temporary name, renamed when complete).
pub fn write_scenario(path: &Path, run: &Run, trials: &[Trial]) -> Result<()> {
    let tmp = temp_path(path);
    let res = write_rrd(&tmp, run, trials);
    match res {
        Ok(()) => commit_temp(&tmp, path),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn write_rrd(tmp: &Path, run: &Run, trials: &[Trial]) -> Result<()> {
    let s = run.scenario;
    let rec = open_sink(tmp, run, trials)?;
    write_world(&rec, tmp, s)?;
    // The plan is drawn as the links' capsules, translucent; each engine as a thin line
    // on top, so that any divergence shows.
    let capsule = s.spec().links.first().map_or(0.03, |l| l.radius_m) as f32;
    let plan_final = run.plan().ok().map(|p| p.predicted_final());
    for tr in tracks(run) {
        write_track(&rec, tmp, s.chain(), capsule, plan_final, &tr)?;
    }
    write_views(&rec, tmp, run)?;
    // Every strong handle must go before the file is complete (the footer is written
    // when the file sink drops).
    rec.flush_blocking().map_err(|e| rr_err(tmp, e))?;
    drop(rec);
    Ok(())
}

/// The sink: the file's stream with its layout, the y-up mirrors of the workspace
/// branches and the checks' summary.
fn open_sink(tmp: &Path, run: &Run, trials: &[Trial]) -> Result<RecordingStream> {
    let s = run.scenario;
    let rec = rerun::RecordingStreamBuilder::new("toparm")
        .recording_name(s.name())
        .save(tmp)
        .map_err(|e| rr_err(tmp, e))?;
    rec.set_log_time_enabled(false);
    blueprint(run)
        .send(
            &rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )
        .map_err(|e| rr_err(tmp, e))?;
    let err = |e| rr_err(tmp, e);
    // Rerun's 2D views point y down; the arm's plane has y up. The data stay in the
    // plane's coordinates, and a mirror on each branch draws them the right way up.
    mirror_y(
        &rec,
        tmp,
        &[
            "world/arm",
            "world/tip_path",
            "world/obstacles",
            "world/base",
            "world/reach",
            "world/shadows",
        ],
    )?;
    rec.log_static(
        "summary",
        &TextDocument::from_markdown(summary_markdown(run, trials)),
    )
    .map_err(err)?;
    Ok(rec)
}

/// The workspace's static shapes: the arm's reach, the base, the obstacles.
fn write_world(rec: &RecordingStream, tmp: &Path, s: &crate::scenario::Scenario) -> Result<()> {
    let err = |e| rr_err(tmp, e);
    // The arm's reach (links plus capsule radius), for scale.
    let reach: f64 = s.spec().links.iter().map(|l| l.length_m).sum::<f64>()
        + s.spec().links.last().map_or(0.0, |l| l.radius_m);
    let circle = crate::base::geometry::outline(&crate::base::geometry::Obstacle::Circle {
        center_m: [0.0, 0.0],
        radius_m: reach,
    });
    let circle = circle.iter().map(|p| f32xy(p)).collect();
    static_strips(
        rec,
        tmp,
        "world/reach",
        [circle],
        Color::from_rgb(90, 90, 90),
        0.002,
    )?;
    rec.log_static(
        "world/base",
        &Points2D::new([(0.0f32, 0.0f32)]).with_radii([0.02f32]),
    )
    .map_err(err)?;
    if !s.obstacles().is_empty() {
        let strips: Vec<Vec<[f32; 2]>> = s
            .obstacles()
            .iter()
            .map(|o| {
                crate::base::geometry::outline(o)
                    .iter()
                    .map(|p| f32xy(p))
                    .collect()
            })
            .collect();
        let red = Color::from_rgb(220, 60, 60);
        static_strips(rec, tmp, "world/obstacles", strips, red, 0.004)?;
    }
    Ok(())
}

/// One source's motion: its tip path and arm frames, its torques, joint angles and
/// rates, its clearance, and its final error against the plan's prediction.
fn write_track(
    rec: &RecordingStream,
    tmp: &Path,
    chain: &crate::base::model::AnyChain,
    capsule: f32,
    plan_final: Option<&State>,
    tr: &Track,
) -> Result<()> {
    let err = |e| rr_err(tmp, e);
    let c = colour(tr.source);
    let pts = |st: &State| -> Vec<[f32; 2]> {
        chain
            .joint_positions(&st.q)
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32])
            .collect()
    };
    let tip: Vec<[f32; 2]> = tr
        .states
        .iter()
        .map(|st| *pts(st).last().expect("tip"))
        .collect();
    static_strips(
        rec,
        tmp,
        format!("world/tip_path/{}", tr.source),
        [tip],
        c,
        0.002,
    )?;
    for k in thinned(&tr.times, FRAME_S) {
        let (t, st) = (tr.times[k], tr.states[k]);
        rec.set_duration_secs(TIMELINE, t);
        rec.log(
            format!("world/arm/{}", tr.source),
            &if tr.source == "plan" {
                LineStrips2D::new([pts(st)])
                    .with_colors([Color::from_unmultiplied_rgba(230, 230, 230, 90)])
                    .with_radii([capsule])
            } else {
                LineStrips2D::new([pts(st)])
                    .with_colors([c])
                    .with_radii([0.006f32])
            },
        )
        .map_err(err)?;
    }
    rec.reset_time();
    let src = &tr.source;
    let line = |e: String, label: String, v: Vec<f64>| plot(rec, tmp, &e, &label, c, &tr.times, v);
    let n = chain.dof();
    for j in 0..n {
        let name = format!("u{}", j + 1);
        let u = tr.torques.iter().map(|u| u[j]).collect();
        line(format!("torque/{src}/{name}"), format!("{src} {name}"), u)?;
    }
    for (j, name) in crate::base::units::joint_names(n).iter().enumerate() {
        let q = tr.states.iter().map(|x| x.q[j]).collect();
        line(format!("joint/{src}/{name}"), format!("{src} {name}"), q)?;
        let qd = tr.states.iter().map(|x| x.qd[j]).collect();
        line(
            format!("rate/{src}/{name}_dot"),
            format!("{src} {name}'"),
            qd,
        )?;
    }
    if !tr.clearance.is_empty() {
        let e = format!("clearance/{}", tr.source);
        // clearance[k] is after step k, at times[k + 1].
        let t = &tr.times[1..=tr.clearance.len()];
        let label = format!("{} clearance", tr.source);
        plot(rec, tmp, &e, &label, c, t, tr.clearance.clone())?;
    }
    if let (Some(pf), true) = (plan_final, tr.source != "plan") {
        let e = format!("error/{}", tr.source);
        let t_end = *tr.times.last().expect("times");
        let last = tr.states.last().expect("states");
        let label = format!("{} max |x(T) - x_plan(T)|", tr.source);
        plot(
            rec,
            tmp,
            &e,
            &label,
            c,
            &[t_end],
            vec![last.max_abs_diff(pf)],
        )?;
    }
    Ok(())
}

/// The planner's own views: the phase plane, the joint-space search, the switching
/// functions.
fn write_views(rec: &RecordingStream, tmp: &Path, run: &Run) -> Result<()> {
    let s = run.scenario;
    let chain = s.chain();
    // A refined global plan has no phase plane of its own: the search's is shown.
    if let Some(ph) = run
        .plan()
        .ok()
        .and_then(|p| p.phase().or(p.global().map(|g| &g.search.solution)))
    {
        write_phase(rec, tmp, ph)?;
    }
    if s.is_global() {
        write_joint_space(rec, tmp, run)?;
    }
    if let (Ok(p), Some(chain)) = (run.plan(), chain.typed::<2>()) {
        if let Some(g) = p.global() {
            let scene = GlobalScene {
                chain,
                radii: &s.spec().radii(),
                obstacles: s.obstacles(),
                plan: p,
                global: &g.search,
            };
            write_global(rec, tmp, scene)?;
        }
    }
    if let Ok(p) = run.plan() {
        if has_switching(p) {
            let t: Vec<f64> = p.samples.iter().map(|x| x.t).collect();
            for j in 0..p.schedule.dof() {
                let name = format!("h{}", j + 1);
                let e = format!("switching/{name}");
                let c = joint_colour(j);
                let h = p
                    .samples
                    .iter()
                    .map(|x| x.h.as_ref().map_or(f64::NAN, |h| h[j]));
                plot(rec, tmp, &e, &name, c, &t, h.collect())?;
            }
        }
    }
    Ok(())
}

/// What the global planner's views are drawn from.
#[derive(Clone, Copy)]
struct GlobalScene<'a> {
    chain: &'a crate::base::model::Chain<2>,
    /// Capsule radius of each link (m).
    radii: &'a [f64],
    obstacles: &'a [crate::base::geometry::Obstacle],
    plan: &'a crate::plan::outcome::Plan,
    global: &'a crate::plan::global::GlobalPlan,
}

/// The global search's plan in joint space: the grid (free and blocked nodes), the
/// candidate grid paths, the optimised path and its control points, the free optimum,
/// and the plan's state on the timeline.
fn write_global(rec: &RecordingStream, tmp: &Path, scene: GlobalScene) -> Result<()> {
    let (p, g) = (scene.plan, scene.global);
    let err = |e| rr_err(tmp, e);
    // The y-up mirror on each branch, as in `write_joint_space`.
    mirror_y(
        rec,
        tmp,
        &[
            "cspace/grid",
            "cspace/candidates",
            "cspace/optimised",
            "cspace/control_points",
            "cspace/free_optimum",
            "cspace/now",
            "cspace/search",
            "cspace/contacts",
        ],
    )?;
    for (free, name, c) in [
        (true, "cspace/grid/free", Color::from_rgb(110, 110, 110)),
        (false, "cspace/grid/blocked", Color::from_rgb(220, 60, 60)),
    ] {
        let pts: Vec<[f32; 2]> = g
            .nodes
            .iter()
            .filter(|n| n.1 == free)
            .map(|n| f32xy(&n.0))
            .collect();
        static_points(rec, tmp, name, pts, c, 0.03)?;
    }
    for (k, c) in g.candidates.iter().enumerate() {
        let colour = if k == g.best {
            Color::from_rgb(255, 220, 60)
        } else {
            Color::from_rgb(170, 140, 255)
        };
        let strip = c.grid_path.points.iter().map(|q| f32xy(q)).collect();
        static_strips(
            rec,
            tmp,
            format!("cspace/candidates/{k}"),
            [strip],
            colour,
            0.025,
        )?;
    }
    let strip = |samples: &[crate::plan::outcome::PlanSample]| -> Vec<[f32; 2]> {
        samples.iter().map(|x| f32xy(&x.state.q)).collect()
    };
    let green = Color::from_rgb(80, 200, 120);
    static_strips(
        rec,
        tmp,
        "cspace/optimised",
        [strip(&p.samples)],
        green,
        0.04,
    )?;
    let control = g.path.control.iter().map(|q| f32xy(q));
    static_points(rec, tmp, "cspace/control_points", control, green, 0.07)?;
    if let Some(f) = &p.free() {
        let free = [strip(&f.samples)];
        static_strips(rec, tmp, "cspace/free_optimum", free, colour("free"), 0.03)?;
    }
    if let Some(r) = &p.refinement() {
        write_refinement(rec, tmp, scene, r)?;
    }
    let times: Vec<f64> = p.samples.iter().map(|x| x.t).collect();
    for k in thinned(&times, FRAME_S) {
        rec.set_duration_secs(TIMELINE, times[k]);
        rec.log(
            "cspace/now",
            &Points2D::new([f32xy(&p.samples[k].state.q)])
                .with_colors([Color::WHITE])
                .with_radii([0.09f32]),
        )
        .map_err(err)?;
    }
    rec.reset_time();
    Ok(())
}

/// A refined global plan: the search's B-spline motion drawn faintly (its tip path in
/// the workspace, its path in joint space), and each contact marked in both views: the
/// arm's pose at the contact, the point of the link nearest the obstacle, and the state
/// in joint space, labelled with the time, link and kind.
fn write_refinement(
    rec: &RecordingStream,
    tmp: &Path,
    scene: GlobalScene,
    r: &crate::plan::direct::optimal::Refinement,
) -> Result<()> {
    let GlobalScene {
        chain,
        radii,
        obstacles,
        plan: p,
        global: g,
    } = scene;
    use crate::base::path::JointPath;
    let err = |e| rr_err(tmp, e);
    let faint = Color::from_unmultiplied_rgba(200, 200, 120, 110);
    let search: Vec<[f64; 2]> = (0..=400)
        .map(|k| g.path.eval(k as f64 / 400.0)[0])
        .collect();
    let strip = search.iter().map(|q| f32xy(q)).collect();
    static_strips(rec, tmp, "cspace/search", [strip], faint, 0.02)?;
    let tip: Vec<[f32; 2]> = search
        .iter()
        .map(|q| f32xy(chain.joint_positions(q).last().expect("tip")))
        .collect();
    static_strips(rec, tmp, "world/tip_path/search", [tip], faint, 0.002)?;
    if r.contacts.is_empty() {
        return Ok(());
    }
    mirror_y(rec, tmp, &["world/contacts"])?;
    let mark = Color::from_rgb(255, 220, 60);
    let mut poses = vec![];
    let mut points = vec![];
    let mut states = vec![];
    let mut labels = vec![];
    for c in &r.contacts {
        let k = p
            .samples
            .partition_point(|x| x.t < c.time)
            .min(p.samples.len() - 1);
        let q = [p.samples[k].state.q[0], p.samples[k].state.q[1]];
        let joints = chain.joint_positions(&q);
        poses.push(
            joints
                .iter()
                .map(|j| [j[0] as f32, j[1] as f32])
                .collect::<Vec<_>>(),
        );
        // The point of the link nearest the obstacle, by 200 samples along the link.
        let (a, b) = (joints[c.link - 1], joints[c.link]);
        let at = |u: f64| [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])];
        let near = (0..=200)
            .map(|i| i as f64 / 200.0)
            .min_by(|&u, &v| {
                let d = |u: f64| {
                    crate::base::geometry::capsule_clearance(
                        at(u),
                        at(u),
                        radii[c.link - 1],
                        &obstacles[c.obstacle],
                    )
                };
                d(u).total_cmp(&d(v))
            })
            .map(at)
            .expect("samples");
        points.push([near[0] as f32, near[1] as f32]);
        states.push([q[0] as f32, q[1] as f32]);
        labels.push(format!(
            "{} t = {:.3} s, link {}, obstacle {}",
            match c.kind {
                crate::plan::common::arcs::ContactKind::Touch => "touch",
                crate::plan::common::arcs::ContactKind::BoundaryArc => "boundary arc",
            },
            c.time,
            c.link,
            c.obstacle
        ));
    }
    let yellow = Color::from_unmultiplied_rgba(255, 220, 60, 140);
    static_strips(rec, tmp, "world/contacts/arm", poses, yellow, 0.004)?;
    rec.log_static(
        "world/contacts/points",
        &Points2D::new(points)
            .with_colors([mark])
            .with_radii([0.012f32])
            .with_labels(labels.clone()),
    )
    .map_err(err)?;
    rec.log_static(
        "cspace/contacts",
        &Points2D::new(states)
            .with_colors([mark])
            .with_radii([0.08f32])
            .with_labels(labels),
    )
    .map_err(err)?;
    Ok(())
}

/// What a global-planner scenario shows with or without a plan: the joint-space branches'
/// y-up mirrors, CO(b) filled over the search box, the start and the goal (each winding
/// the planner may take), and the obstacle shadows of eq. 2.5 in the workspace, per
/// elbow branch. So a recording of "no collision-free path" shows why.
fn write_joint_space(rec: &RecordingStream, tmp: &Path, run: &Run) -> Result<()> {
    let err = |e| rr_err(tmp, e);
    let s = run.scenario;
    let chain = s.chain2()?;
    let radii = s.spec().radii();
    // The view's origin is `cspace`, and a view ignores its origin's own transform: the
    // y-up mirror goes on each branch below it.
    mirror_y(
        rec,
        tmp,
        &["cspace/obstacles", "cspace/start", "cspace/goal"],
    )?;
    let bounds = s.search_box();
    let finite = bounds.iter().flatten().all(|v| v.is_finite());
    if !s.obstacles().is_empty() && finite {
        let pts = cspace_obstacles(chain, &radii, s, bounds);
        rec.log_static(
            "cspace/obstacles",
            &Points2D::new(pts.iter().map(|q| f32xy(q)))
                .with_colors([Color::from_unmultiplied_rgba(200, 60, 60, 90)])
                .with_radii([(0.55 * CSPACE_STEP_RAD) as f32])
                .with_draw_order(1.0),
        )
        .map_err(err)?;
    }
    // The windings the planner may take: inside the joint limits (as it filters them)
    // and the search box; the goal as given always.
    let limits = chain.position_limits;
    let within: [[f64; 2]; 2] = std::array::from_fn(|i| {
        [
            bounds[i][0].max(limits[i][0]),
            bounds[i][1].min(limits[i][1]),
        ]
    });
    let same_pose = matches!(
        s.planner(),
        crate::scenario::Planner::Global { options, .. } if options.same_pose
    );
    let goals: Vec<[f64; 2]> = s.goal().map_or(vec![], |g| {
        crate::plan::common::structure::windings([g.q[0], g.q[1]], same_pose, within)
    });

    rec.log_static(
        "cspace/start",
        &Points2D::new([f32xy(&s.start().q)])
            .with_colors([Color::WHITE])
            .with_radii([0.08f32])
            .with_labels(["start"]),
    )
    .map_err(err)?;
    rec.log_static(
        "cspace/goal",
        &Points2D::new(goals.iter().map(|q| f32xy(q)))
            .with_colors([Color::from_rgb(255, 220, 60)])
            .with_radii([0.08f32])
            .with_labels(goals.iter().map(|_| "goal")),
    )
    .map_err(err)?;
    if !s.obstacles().is_empty() {
        for (elbow, name, c) in [
            (
                1.0,
                "world/shadows/elbow_left",
                Color::from_unmultiplied_rgba(255, 120, 40, 110),
            ),
            (
                -1.0,
                "world/shadows/elbow_right",
                Color::from_unmultiplied_rgba(60, 160, 255, 110),
            ),
        ] {
            let pts = crate::plan::search::grid::obstacle_shadow(
                chain,
                &radii,
                s.obstacles(),
                elbow,
                SHADOW_STEP_M,
            );
            let pts = pts.iter().map(|q| f32xy(q));
            static_points(rec, tmp, name, pts, c, (SHADOW_STEP_M * 0.5) as f32)?;
        }
    }
    Ok(())
}

/// Switching points closer than this fraction of the path's lambda range share one
/// label, so that clusters (common on optimised paths) stay readable.
const LABEL_GAP: f64 = 0.15;

/// One label per cluster of switching points, on its first point: the kinds, with a
/// count where one repeats ("tangent x3, singular"); the others' labels are empty.
fn switch_labels(ph: &crate::plan::path::PhaseSolution) -> Vec<String> {
    let span = ph.samples().last().map_or(1.0, |p| p.0) - ph.samples().first().map_or(0.0, |p| p.0);
    let pts = &ph.switch_points;
    let mut labels = vec![String::new(); pts.len()];
    let mut i = 0;
    while i < pts.len() {
        let mut j = i + 1;
        while j < pts.len() && pts[j].lambda - pts[j - 1].lambda < LABEL_GAP * span {
            j += 1;
        }
        let mut kinds: Vec<(String, usize)> = Vec::new();
        for p in &pts[i..j] {
            let k = format!("{:?}", p.kind).to_lowercase();
            match kinds.iter_mut().find(|(name, _)| *name == k) {
                Some((_, n)) => *n += 1,
                None => kinds.push((k, 1)),
            }
        }
        labels[i] = kinds
            .iter()
            .map(|(k, n)| {
                if *n > 1 {
                    format!("{k} x{n}")
                } else {
                    k.clone()
                }
            })
            .collect::<Vec<_>>()
            .join(", ");
        i = j;
    }
    labels
}

/// Lattice step of the drawn configuration-space obstacles (rad).
const CSPACE_STEP_RAD: f64 = 0.05;

/// CO(b) drawn filled: the configurations on a lattice of [`CSPACE_STEP_RAD`] over the
/// search box `bounds` (rad) that come closer to an obstacle than the margin (m).
fn cspace_obstacles(
    chain: &crate::base::model::Chain<2>,
    radii: &[f64],
    s: &crate::scenario::Scenario,
    bounds: [[f64; 2]; 2],
) -> Vec<[f64; 2]> {
    let (lo, hi) = ([bounds[0][0], bounds[1][0]], [bounds[0][1], bounds[1][1]]);
    let n = |i: usize| ((hi[i] - lo[i]) / CSPACE_STEP_RAD).floor().max(0.0) as usize;
    let mut pts = Vec::new();
    for a in 0..=n(0) {
        for b in 0..=n(1) {
            let q = [
                lo[0] + a as f64 * CSPACE_STEP_RAD,
                lo[1] + b as f64 * CSPACE_STEP_RAD,
            ];
            let c = crate::base::geometry::arm_clearance(
                &chain.joint_positions(&q),
                radii,
                s.obstacles(),
            );
            if c.is_some_and(|c| c < s.margin()) {
                pts.push(q);
            }
        }
    }
    pts
}

/// Sampling step of the obstacle shadows in the workspace (m).
const SHADOW_STEP_M: f64 = 0.01;

/// The phase plane: limit curve, profile and switching points (static, y up), and the
/// moving state `phase/now` on the timeline.
fn write_phase(
    rec: &RecordingStream,
    tmp: &Path,
    ph: &crate::plan::path::PhaseSolution,
) -> Result<()> {
    let err = |e| rr_err(tmp, e);
    // Data in (lambda, mu); drawn y up with lambda stretched to the plotted mu range, so
    // that the 2D view (one scale for both axes) shows a square plot.
    let stretch = (2.0
        * ph.samples()
            .iter()
            .map(|p| p.1)
            .fold(0.0, f64::max)
            .max(1e-6)) as f32;
    for branch in [
        "phase/limit_curve",
        "phase/profile",
        "phase/switch_points",
        "phase/now",
    ] {
        rec.log_static(branch, &Transform3D::from_scale((stretch, -1.0, 1.0)))
            .map_err(err)?;
    }
    let peak = ph.samples().iter().map(|p| p.1).fold(0.0, f64::max);
    let runs: Vec<Vec<[f32; 2]>> =
        crate::output::report::limit_curve_runs(ph, 2.0 * peak.max(1e-6))
            .into_iter()
            .map(|r| r.into_iter().map(|(l, m)| [l as f32, m as f32]).collect())
            .collect();
    let red = Color::from_rgb(214, 39, 40);
    static_strips(rec, tmp, "phase/limit_curve", runs, red, 0.004)?;
    let prof: Vec<[f32; 2]> = ph
        .samples()
        .iter()
        .map(|p| [p.0 as f32, p.1 as f32])
        .collect();
    let blue = Color::from_rgb(31, 119, 180);
    static_strips(rec, tmp, "phase/profile", [prof], blue, 0.005)?;
    rec.log_static(
        "phase/switch_points",
        &Points2D::new(
            ph.switch_points
                .iter()
                .map(|p| (p.lambda as f32, p.mu as f32)),
        )
        .with_radii([0.015f32])
        .with_labels(switch_labels(ph)),
    )
    .map_err(err)?;
    let times: Vec<f64> = ph.samples().iter().map(|p| p.2).collect();
    for k in thinned(&times, FRAME_S) {
        let (l, mu, t) = ph.samples()[k];
        rec.set_duration_secs(TIMELINE, t);
        rec.log(
            "phase/now",
            &Points2D::new([(l as f32, mu as f32)]).with_radii([0.02f32]),
        )
        .map_err(err)?;
    }
    rec.reset_time();
    Ok(())
}

/// Entity paths and row counts of a recording's data, read back with Rerun's own
/// decoder (blueprint messages excluded).
pub fn read_back(path: &Path) -> Result<std::collections::BTreeMap<String, usize>> {
    let f = std::fs::File::open(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut m = std::collections::BTreeMap::new();
    for msg in re_log_encoding::DecoderApp::decode_lazy(std::io::BufReader::new(f)) {
        let msg = msg.map_err(|e| rr_err(path, e))?;
        if let rerun::log::LogMsg::ArrowMsg(store, arrow) = &msg {
            if store.kind() == rerun::StoreKind::Blueprint {
                continue;
            }
            let chunk = rerun::log::Chunk::from_arrow_msg(arrow).map_err(|e| rr_err(path, e))?;
            *m.entry(chunk.entity_path().to_string()).or_insert(0) += chunk.num_rows();
        }
    }
    Ok(m)
}
