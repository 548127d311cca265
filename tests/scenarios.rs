//! The scenario suite as tests: every scenario on every engine is its own trial, named
//! `scenario/trial` (`plan`, `reference`, `mujoco`, `rapier`, `recording`), so
//! `cargo test --release -- mujoco` filters. Malformed files are trials `malformed/NAME`.

mod common;

use common::Scratch;
use libtest_mimic::{Arguments, Failed, Trial};
use std::path::{Path, PathBuf};
use toparm::pipeline::Run;
use toparm::scenario::{collect, load_all, Scenario};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A failed trial names the scenario, the trial, and each check with its value and limit.
fn judged(run: &'static Run<'static>, trial: &str) -> Result<(), Failed> {
    let t = run.trial(trial);
    if t.passed {
        Ok(())
    } else {
        Err(format!("{}/{}:\n  {}", t.scenario, t.trial, t.problems.join("\n  ")).into())
    }
}

/// The recording is complete, decodes with Rerun's own decoder, and holds the documented
/// entities with one row per sample.
fn recording(run: &'static Run<'static>) -> Result<(), Failed> {
    let s = run.scenario;
    let global = s.is_global();
    // No plan, no recording (except the global search's, which shows why): only where
    // the scenario expects the plan to fail.
    if let Err(e) = run.plan() {
        if !toparm::pipeline::expected_failures(s, "plan").contains("plan") {
            return Err(format!("no plan to record: {e}").into());
        }
        if !global {
            return Ok(());
        }
    }
    let scratch = Scratch::new(&format!("rec-{}", s.name()));
    let dir = scratch.join("");
    let path = scratch.join(&format!("{}.rrd", s.name()));
    let trials: Vec<_> = toparm::pipeline::trials(s)
        .iter()
        .map(|t| run.trial(t))
        .collect();
    toparm::output::record::write_scenario(&path, run, &trials)?;
    let leftovers: Vec<_> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok())
        .filter(|e| e.path() != path)
        .collect();
    if !leftovers.is_empty() {
        return Err(format!("temporary files left beside the recording: {leftovers:?}").into());
    }
    let rows = toparm::output::record::read_back(&path)?;
    let obstacles = !s.obstacles().is_empty();
    // The joint space, with or without a plan: each branch carries the y-up mirror as
    // one more row.
    let mut space: Vec<(String, usize)> = Vec::new();
    if global {
        space.extend([
            ("/cspace/start".into(), 2),
            ("/cspace/goal".into(), 2),
            ("/cspace/obstacles".into(), 1 + obstacles as usize),
        ]);
        if obstacles {
            space.push(("/world/shadows".into(), 1));
            space.push(("/world/shadows/elbow_left".into(), 1));
            space.push(("/world/shadows/elbow_right".into(), 1));
        }
    }
    let Ok(p) = run.plan() else {
        return planless_recording(s.name(), &rows, space, obstacles);
    };
    let mut want: Vec<(String, usize)> = vec![
        ("/summary".into(), 1),
        // Static shapes carry a second row: the y-up mirror transform.
        ("/world/base".into(), 2),
        ("/world/reach".into(), 2),
    ];
    let mut sources = vec![("plan".to_string(), p.samples.len())];
    for e in s.engines().iter().map(|e| e.kind()) {
        let r = match run.replay(e).expect("enabled") {
            Ok(r) => r,
            // An engine that must fail to replay records nothing of a motion.
            Err(_) if toparm::pipeline::expected_failures(s, e.name()).contains("replay") => {
                continue
            }
            Err(err) => return Err(err.into()),
        };
        sources.push((e.to_string(), r.steps + 1));
        want.push((format!("/error/{e}"), 1));
        if s.obstacles().is_empty() {
            if rows.contains_key(&format!("/clearance/{e}")) {
                return Err(format!("/clearance/{e} recorded without obstacles").into());
            }
        } else {
            want.push((format!("/clearance/{e}"), r.steps));
        }
    }
    if !s.obstacles().is_empty() {
        want.push(("/world/obstacles".into(), 2));
    }
    // Path plans' own phase plane, or a refined global plan's search's.
    if p.phase().is_some() || p.global().is_some() {
        // Static phase-plane shapes carry the mirror transform as a second row.
        for e in [
            "/phase/limit_curve",
            "/phase/profile",
            "/phase/switch_points",
        ] {
            want.push((e.into(), 2));
        }
    }
    want.extend(space);
    if let Some(g) = p.global().map(|o| &o.search) {
        search_entities(p, g, obstacles, &mut want);
    }
    if p.extremal().is_some() {
        want.push(("/switching/h1".into(), p.samples.len()));
        want.push(("/switching/h2".into(), p.samples.len()));
    }
    // Every joint's torque, angle and rate: u1..un, and phi, psi for 2 joints, q1..qn
    // otherwise.
    let joints = toparm::base::units::joint_names(s.spec().dof());
    for (src, n) in &sources {
        for (j, name) in joints.iter().enumerate() {
            want.push((format!("/torque/{src}/u{}", j + 1), *n));
            want.push((format!("/joint/{src}/{name}"), *n));
            want.push((format!("/rate/{src}/{name}_dot"), *n));
        }
        want.push((format!("/world/tip_path/{src}"), 1));
    }
    let mut problems = row_problems(&want, &rows);
    let mut times: Vec<(String, Vec<f64>)> =
        vec![("plan".into(), p.samples.iter().map(|x| x.t).collect())];
    for e in s.engines().iter().map(|e| e.kind()) {
        if let Some(Ok(r)) = run.replay(e) {
            times.push((e.to_string(), r.times.clone()));
        }
    }
    for (src, t) in &times {
        let e = format!("/world/arm/{src}");
        let got = rows.get(&e).copied().unwrap_or(0);
        let want = frames(t);
        // At most one frame per FRAME_S of motion, plus the final pose.
        if got != want || got as f64 > p.t_final / toparm::output::record::FRAME_S + 2.0 {
            problems.push(format!(
                "{e}: {got} frames, expected {want} for T = {} s",
                p.t_final
            ));
        }
    }
    read_back_verdict(s.name(), &problems)
}

/// A global search without a path records the joint space, the workspace and the
/// checks, and nothing of a motion.
fn planless_recording(
    name: &str,
    rows: &std::collections::BTreeMap<String, usize>,
    space: Vec<(String, usize)>,
    obstacles: bool,
) -> Result<(), Failed> {
    let mut want = space;
    want.extend([
        ("/summary".to_string(), 1),
        ("/world/base".into(), 2),
        ("/world/reach".into(), 2),
        // The mirror only: no arm, no tip path.
        ("/world/arm".into(), 1),
        ("/world/tip_path".into(), 1),
    ]);
    if obstacles {
        want.push(("/world/obstacles".into(), 2));
    }
    let mut problems: Vec<String> = want
        .iter()
        .filter(|(e, n)| rows.get(e).copied().unwrap_or(0) != *n)
        .map(|(e, n)| {
            format!(
                "{e}: {} rows, expected {n}",
                rows.get(e).copied().unwrap_or(0)
            )
        })
        .collect();
    problems.extend(
        rows.keys()
            .filter(|e| !want.iter().any(|(w, _)| w == *e) && !e.starts_with("/__"))
            .map(|e| format!("{e}: recorded without a plan")),
    );
    read_back_verdict(name, &problems)
}

/// Arm frames: the first sample at or after each multiple of FRAME_S, and the last.
fn frames(times: &[f64]) -> usize {
    let mut next = 0.0;
    let mut n = 0;
    for (k, &t) in times.iter().enumerate() {
        if t + 1e-9 < next && k + 1 != times.len() {
            continue;
        }
        while next <= t + 1e-9 {
            next += toparm::output::record::FRAME_S;
        }
        n += 1;
    }
    n
}

/// The global search's entities of a plan that has one: the joint-space view (each
/// branch carries the y-up mirror as one more row) and, for a refined plan, the search's
/// motion, faint, and the contacts marked.
fn search_entities(
    p: &toparm::plan::outcome::Plan,
    g: &toparm::plan::global::GlobalPlan,
    obstacles: bool,
    want: &mut Vec<(String, usize)>,
) {
    let plan_frames = frames(&p.samples.iter().map(|x| x.t).collect::<Vec<_>>());
    want.extend([
        ("/cspace/grid".into(), 1),
        ("/cspace/grid/free".into(), 1),
        ("/cspace/grid/blocked".into(), 1),
        ("/cspace/candidates".into(), 1),
        ("/cspace/optimised".into(), 2),
        ("/cspace/control_points".into(), 2),
        (
            "/cspace/free_optimum".into(),
            1 + p.free().is_some() as usize,
        ),
        ("/cspace/now".into(), 1 + plan_frames),
        ("/cspace/obstacles".into(), 1 + obstacles as usize),
    ]);
    for k in 0..g.candidates.len() {
        want.push((format!("/cspace/candidates/{k}"), 1));
    }
    let refined = p.refinement();
    let contacts = refined.is_some_and(|r| !r.contacts.is_empty()) as usize;
    want.extend([
        ("/cspace/search".into(), 1 + refined.is_some() as usize),
        ("/world/tip_path/search".into(), refined.is_some() as usize),
        ("/cspace/contacts".into(), 1 + contacts),
        ("/world/contacts".into(), contacts),
        ("/world/contacts/arm".into(), contacts),
        ("/world/contacts/points".into(), contacts),
    ]);
}

/// The entities whose row count differs from the one wanted. Series entities carry one
/// extra static row (their SeriesLines style).
fn row_problems(
    want: &[(String, usize)],
    rows: &std::collections::BTreeMap<String, usize>,
) -> Vec<String> {
    let mut problems = Vec::new();
    for (e, n) in want {
        let got = rows.get(e).copied().unwrap_or(0);
        let styled = e.starts_with("/torque")
            || e.starts_with("/joint")
            || e.starts_with("/rate")
            || e.starts_with("/switching")
            || e.starts_with("/clearance")
            || e.starts_with("/error");
        let expect = n + styled as usize;
        if got != expect {
            problems.push(format!("{e}: {got} rows, expected {expect}"));
        }
    }
    problems
}

/// A recording trial's outcome: every problem found when reading it back, or none.
fn read_back_verdict(name: &str, problems: &[String]) -> Result<(), Failed> {
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!("{name}: recording read back:\n  {}", problems.join("\n  ")).into())
    }
}

/// A malformed file is rejected, and the error names the file and every expected
/// `# expect-error:` fragment (field, value).
fn malformed(path: &Path) -> Result<(), Failed> {
    let text = std::fs::read_to_string(path)?;
    let fragments: Vec<&str> = text
        .lines()
        .filter_map(|l| l.strip_prefix("# expect-error:"))
        .map(str::trim)
        .collect();
    if fragments.is_empty() {
        return Err(format!("{}: no `# expect-error:` lines", path.display()).into());
    }
    let err = match Scenario::from_file(path) {
        Ok(_) => return Err(format!("{}: accepted, but it is malformed", path.display()).into()),
        Err(e) => e.to_string(),
    };
    let mut missing: Vec<&str> = fragments
        .iter()
        .copied()
        .filter(|f| !err.contains(f))
        .collect();
    if !err.contains(&path.display().to_string()) {
        missing.push("(the file's path)");
    }
    if missing.is_empty() {
        Ok(())
    } else {
        Err(format!("error does not name {missing:?}:\n{err}").into())
    }
}

fn main() {
    let args = Arguments::from_args();
    let paths = collect(&[root().join("scenarios")]).expect("scenarios/");
    let loaded: Vec<Scenario> = load_all(&paths)
        .expect("the suite loads")
        .iter()
        .map(Scenario::built_engines_only)
        .collect();
    let scenarios: &'static [Scenario] = Box::leak(loaded.into_boxed_slice());
    let runs: &'static [Run<'static>] = Box::leak(
        scenarios
            .iter()
            .map(Run::new)
            .collect::<Vec<_>>()
            .into_boxed_slice(),
    );
    let mut trials = Vec::new();
    for run in runs {
        let name = run.scenario.name();
        for t in ["plan", "reference", "mujoco", "rapier"] {
            // An engine this build lacks is ignored, never passed.
            let enabled = t == "plan"
                || toparm::sim::EngineKind::parse(t)
                    .is_some_and(|k| run.scenario.engine(k).is_some());
            let tn = t.to_string();
            trials.push(
                Trial::test(format!("{name}/{t}"), move || judged(run, &tn))
                    .with_ignored_flag(!enabled),
            );
        }
        trials.push(Trial::test(format!("{name}/recording"), move || {
            recording(run)
        }));
    }
    // CI sets TOPARM_REQUIRE_ENGINES (e.g. "reference,mujoco,rapier"): an engine it
    // names that this build lacks is a failure, not a row of ignored trials.
    if let Ok(list) = std::env::var("TOPARM_REQUIRE_ENGINES") {
        for e in list.split(',').map(str::trim).filter(|e| !e.is_empty()) {
            let e = e.to_string();
            trials.push(Trial::test(format!("engines/{e}_built"), move || {
                if toparm::sim::built(&e) {
                    Ok(())
                } else {
                    Err(format!(
                        "TOPARM_REQUIRE_ENGINES names `{e}`, which this build lacks \
                         (MuJoCo: the cargo feature `mujoco`)"
                    )
                    .into())
                }
            }));
        }
    }
    for p in collect(&[root().join("scenarios/malformed")]).expect("malformed/") {
        let name = format!("malformed/{}", p.file_stem().unwrap().to_string_lossy());
        trials.push(Trial::test(name, move || malformed(&p)));
    }
    libtest_mimic::run(&args, trials).exit();
}
