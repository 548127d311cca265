//! The command line as a user runs it: JSON contracts, schedules, errors and exit codes.

mod common;

use common::Scratch;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn toparm(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_toparm"))
        .args(args)
        .output()
        .expect("run toparm");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

/// Runs toparm, which must exit 0; its stdout.
fn succeeds(args: &[&str]) -> String {
    let (rc, out, err) = toparm(args);
    assert_eq!(rc, 0, "toparm {}: {err}\n{out}", args.join(" "));
    out
}

/// Runs toparm (with `--json` among `args`), which must exit 0; its report.
fn succeeds_json(args: &[&str]) -> Value {
    json(&succeeds(args))
}

/// Runs toparm, which must exit nonzero; its stdout and stderr.
fn fails(args: &[&str]) -> (String, String) {
    let (rc, out, err) = toparm(args);
    assert_ne!(rc, 0, "toparm {} must fail: {err}\n{out}", args.join(" "));
    (out, err)
}

fn json(text: &str) -> Value {
    serde_json::from_str(text).unwrap()
}

/// The JSON array `v` as numbers.
fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Field `key` of each object in the JSON array `v`, as strings.
fn strings<'a>(v: &'a Value, key: &str) -> Vec<&'a str> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|e| e[key].as_str().unwrap())
        .collect()
}

/// The path of the shipped file `name` under scenarios/.
fn scenario(name: &str) -> String {
    format!("{}/scenarios/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch folder `name` and the path `out` inside it, which does not exist yet.
fn out_dir(name: &str) -> (Scratch, PathBuf) {
    let scratch = Scratch::new(name);
    let out = scratch.join("out");
    (scratch, out)
}

fn path_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `toparm solve` with `args`, writing its schedule to `path`; it must succeed.
fn solve_schedule(path: &Path, args: &[&str]) {
    succeeds(&[&["solve"], args, &["--schedule-out", path_str(path)]].concat());
}

/// The arguments of `toparm suite` with `args`, writing to `out`.
fn suite<'a>(out: &'a Path, args: &[&'a str]) -> Vec<&'a str> {
    [&["suite"], args, &["--out", path_str(out)]].concat()
}

/// The arguments of `toparm replay` of the schedule at `path` on `engine`, then `more`.
fn replay<'a>(path: &'a Path, engine: &'a str, more: &[&'a str]) -> Vec<&'a str> {
    [&["replay", path_str(path), "--engine", engine], more].concat()
}

#[test]
fn solve_json_has_the_documented_fields() {
    let v = succeeds_json(&["solve", "--phi-b", "0.76", "--psi-b=-2pi", "--json"]);
    assert!((v["T"].as_f64().unwrap() - 0.9755).abs() < 1e-3);
    assert_eq!(v["structure"]["u1"], "+-+-");
    assert_eq!(v["structure"]["u2"], "-+");
    assert_eq!(v["switches_u1"].as_array().unwrap().len(), 3);
    assert!((v["psi_b"].as_f64().unwrap() + std::f64::consts::TAU).abs() < 1e-12);
    assert!(v["terminal_error"].as_f64().unwrap() < 1e-9);
    assert!(v["certificate"]["hamiltonian_max_abs"].as_f64().unwrap() < 1e-8);
    assert_eq!(v["certificate"]["consistent"], true);
}

#[test]
fn solve_all_lists_both_twins_and_flags_a_faster_pose() {
    let v = succeeds_json(&[
        "solve", "--phi-b", "0.979", "--psi-b", "0", "--all", "--json",
    ]);
    let c = v["candidates"].as_array().unwrap();
    let t1: Vec<f64> = c
        .iter()
        .filter(|e| {
            e["structure"]["u1"] == "+-" && e["structure"]["u2"].as_str().unwrap().len() == 3
        })
        .map(|e| e["T"].as_f64().unwrap())
        .collect();
    assert_eq!(t1.len(), 2, "type 1 and its mirror twin");
    assert!((t1[0] - t1[1]).abs() < 1e-9);
    // The same pose with psi_b = -2 pi (type 3) is faster than any psi_b = 0 extremal.
    let f = &v["best"]["same_pose_faster"];
    assert_eq!(f["structure"]["u1"], "+-+-");
    assert!(f["T"].as_f64().unwrap() < v["best"]["T"].as_f64().unwrap());
}

#[test]
fn solve_writes_a_schedule_that_replays_to_the_goal() {
    let dir = Scratch::new("cli-solve");
    let path = dir.join("t4.csv");
    solve_schedule(
        &path,
        &[
            "--phi-b",
            "pi",
            "--psi-b=-2pi",
            "--structure",
            "u1=+-,u2=-+-+",
        ],
    );
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("start_s,end_s,u1_Nm,u2_Nm\n"));
    let v = succeeds_json(&replay(
        &path,
        "reference",
        &["--dt", "1e-4", "--goal", "pi,-2pi", "--json"],
    ));
    let x = numbers(&v["final_state"]);
    let goal = [std::f64::consts::PI, 0.0, -std::f64::consts::TAU, 0.0];
    let err = x
        .iter()
        .zip(goal)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    // Planner (RK6, 5e-3 grid) vs replay (RK4, 1e-4): measured 3.9e-11.
    assert!(err < 1e-9, "final state {x:?}");
    assert_eq!(v["torque_violations"], 0);
    assert!(v["min_clearance"].is_null());
    assert!((v["error_vs_goal"].as_f64().unwrap() - err).abs() < 1e-15);
    assert!(
        v["error_vs_predicted"].as_f64().unwrap() < 1e-15,
        "same integrator, same dt"
    );
    if !toparm::sim::built("mujoco") {
        return;
    }
    // MuJoCo RK4 at its default dt 1e-3 against the prediction: measured 1.1e-9 (type 4).
    let v = succeeds_json(&replay(&path, "mujoco", &["--goal", "pi,-2pi", "--json"]));
    assert!(v["error_vs_predicted"].as_f64().unwrap() < 1e-8, "{v}");
    assert!(v["error_vs_goal"].as_f64().unwrap() < 1e-8, "{v}");
}

#[test]
fn bad_input_gives_a_clear_error_and_nonzero_exit() {
    let dir = Scratch::new("cli-bad");
    let model = dir.join("arm.toml");
    std::fs::write(
        &model,
        include_str!("../models/geering_arm.toml").replacen("length_m = 0.25", "length_m = 0.0", 1),
    )
    .unwrap();
    let (out, err) = fails(&["--model", path_str(&model), "solve", "--phi-b", "0.76"]);
    assert!(
        out.is_empty()
            && err.contains("arm.toml")
            && err.contains("links[1].length_m")
            && err.contains('0'),
        "{err}"
    );
    let (_, err) = fails(&["solve", "--phi-b", "0.76", "--structure", "u1=+x,u2=-+"]);
    assert!(err.contains("structure") && err.contains("+x"), "{err}");
    let (_, err) = fails(&["solve", "--phi-b", "5"]);
    assert!(
        err.contains("phi_b") && err.contains("joint limits"),
        "{err}"
    );
    let (_, err) = fails(&["solve", "--phi-b", "zero"]);
    assert!(err.contains("zero"), "{err}");
    let sched = dir.join("s.csv");
    let out_json = dir.join("never.csv");
    std::fs::write(
        &sched,
        "start_s,end_s,u1_Nm,u2_Nm\n0,0.5,25,9\n0.5,1.0,-30,9\n",
    )
    .unwrap();
    let (_, err) = fails(&replay(&sched, "reference", &[]));
    assert!(
        err.contains("s.csv") && err.contains("line 3") && err.contains("-30"),
        "{err}"
    );
    // A goal the solver cannot certify: an error, nothing written.
    fails(&[
        "solve",
        "--phi-b",
        "0.76",
        "--psi-b",
        "1.0",
        "--structure",
        "u1=+-+-,u2=-+",
        "--schedule-out",
        path_str(&out_json),
    ]);
    assert!(!out_json.exists());
}

#[test]
fn replay_through_an_obstacle_fails_in_both_engines() {
    let dir = Scratch::new("cli-obst");
    let sched = dir.join("t3.csv");
    solve_schedule(&sched, &["--phi-b", "0.76", "--psi-b=-2pi"]);
    for engine in ["mujoco", "rapier"]
        .into_iter()
        .filter(|e| toparm::sim::built(e))
    {
        // A penetrating replay must fail.
        let blocking = scenario("obstacle_blocking.toml");
        let (out, err) = fails(&replay(
            &sched,
            engine,
            &["--scenario", &blocking, "--json"],
        ));
        assert!(err.contains("penetrated"), "{err}");
        let v = json(&out);
        // Link 1 passes through the disc's centre: depth = disc radius + capsule radius =
        // 0.06 m; measured -0.05998 (MuJoCo), -0.059995 (Rapier, sampled every 1e-4 s).
        let c = v["min_clearance"].as_f64().unwrap();
        assert!((c + 0.06).abs() < 1e-3, "{engine}: min clearance {c}");
        let clear = scenario("obstacle_clear.toml");
        let v = succeeds_json(&replay(&sched, engine, &["--scenario", &clear, "--json"]));
        // The disc's edge is 0.8 m from the base; the arm reaches 0.65 m + 0.03 m.
        let c = v["min_clearance"].as_f64().unwrap();
        assert!((c - 0.77).abs() < 1e-6, "{engine}: min clearance {c}");
    }
}

#[test]
fn suite_writes_recordings_csv_and_summary() {
    let (_scratch, out) = out_dir("cli-suite");
    let files = [
        scenario("paper_type3.toml"),
        scenario("obstacle_blocking.toml"),
    ];
    let v = succeeds_json(&suite(&out, &[&files[0], &files[1], "--json"]));
    assert_eq!(v["passed"], true);
    let rows = v["scenarios"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let t3 = &rows[0];
    assert_eq!(t3["scenario"], "paper_type3");
    assert!((t3["T"].as_f64().unwrap() - 0.975644430).abs() < 1e-8);
    let engines = strings(&t3["engines"], "engine");
    let mut want = vec!["reference", "rapier"];
    if toparm::sim::built("mujoco") {
        want.insert(1, "mujoco");
    }
    assert_eq!(engines, want);
    for name in ["paper_type3", "obstacle_blocking"] {
        for ext in ["rrd", "trajectory.csv", "schedule.csv"] {
            assert!(out.join(format!("{name}.{ext}")).is_file(), "{name}.{ext}");
        }
    }
    for f in ["suite.csv", "suite.json"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let hidden: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "temporary files left: {hidden:?}");
    // The trajectory CSV: the documented header; each engine ends on the goal
    // (Rapier to its measured 3.2e-4, the others to 1e-9).
    let csv = std::fs::read_to_string(out.join("paper_type3.trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "source,t_s,u1_Nm,u2_Nm,phi_rad,phi_dot_rad_s,psi_rad,psi_dot_rad_s"
    );
    let mut last: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        last.insert(
            f[0].into(),
            f[1..].iter().map(|x| x.parse().unwrap()).collect(),
        );
    }
    for (src, tol) in [("plan", 1e-9), ("reference", 1e-9), ("rapier", 1e-3)] {
        let r = &last[src];
        assert!(
            (r[0] - 0.975644430).abs() < 1e-8,
            "{src} ends at t = {}",
            r[0]
        );
        let goal = [0.76, 0.0, -std::f64::consts::TAU, 0.0];
        for (k, g) in goal.iter().enumerate() {
            assert!((r[3 + k] - g).abs() < tol, "{src}: {r:?}");
        }
    }
    // The schedule reads back in the replay format.
    let s = toparm::base::schedule::Schedule::read_csv(
        &out.join("paper_type3.schedule.csv"),
        &[25.0, 9.0],
    )
    .unwrap();
    assert!((s.duration() - 0.975644430).abs() < 1e-8);
    // The summary CSV: one row per scenario.
    let summary = std::fs::read_to_string(out.join("suite.csv")).unwrap();
    assert!(summary.starts_with("scenario,plan,T_s,paper_T_s,"));
    assert_eq!(summary.lines().count(), 3);
}

#[test]
fn suite_exits_nonzero_and_names_the_failed_check() {
    let root = env!("CARGO_MANIFEST_DIR");
    let dir = Scratch::new("cli-failing");
    // The paper's type 3 with a wrong expected T: the T check must fail, with its value.
    let text = format!(
        "name = \"wrong_T\"\nmodel = \"{root}/models/geering_arm.toml\"\n\
         goal = {{ q_rad = [0.76, \"-2pi\"] }}\nplanner = {{ kind = \"bang_bang\" }}\n\
         engines = {{ mujoco = {{ enabled = false }}, rapier = {{ enabled = false }} }}\n\
         [expect]\nT_s = 0.9\nT_tol_s = 1e-3\n"
    );
    let f = dir.join("wrong_T.toml");
    std::fs::write(&f, text).unwrap();
    let out = dir.join("out");
    let (text, err) = fails(&suite(&out, &[path_str(&f)]));
    assert!(text.contains("FAILED wrong_T/plan"), "{text}\n{err}");
    assert!(
        text.contains("check `T` failed: |T - expected T| (s) = 7.564e-2"),
        "{text}"
    );
}

#[test]
fn suite_rejects_malformed_files_before_any_work() {
    let (_scratch, out) = out_dir("cli-malformed");
    let malformed = scenario("malformed");
    let (text, err) = fails(&suite(&out, &[&scenario("paper_type3.toml"), &malformed]));
    assert!(text.is_empty(), "{text}");
    // Every malformed file is listed, not just the first.
    let bad: Vec<_> = std::fs::read_dir(&malformed)
        .unwrap()
        .map(|f| f.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    for p in &bad {
        assert!(
            err.contains(&p.display().to_string()),
            "{} missing from:\n{err}",
            p.display()
        );
    }
    assert!(
        err.contains(&format!(
            "{} of {} scenario files rejected, nothing was run",
            bad.len(),
            bad.len() + 1
        )),
        "{err}"
    );
    assert!(!out.exists(), "nothing may be written");
}

#[test]
fn suite_engine_filter_runs_only_those() {
    let (_scratch, out) = out_dir("cli-filter");
    let t4 = scenario("paper_type4.toml");
    let v = succeeds_json(&suite(&out, &[&t4, "--engines", "reference", "--json"]));
    let trials = strings(&v["scenarios"][0]["trials"], "trial");
    assert_eq!(trials, ["plan", "reference"]);
    let (_, err) = fails(&suite(&out, &["--engines", "bullet"]));
    assert!(err.contains("field `--engines` = bullet"), "{err}");
}

#[test]
fn path_json_has_the_documented_fields_and_bad_paths_fail_cleanly() {
    let line = scenario("paths/line_0.76_-2pi.csv");
    let v = succeeds_json(&["path", &line, "--grid", "1000", "--json"]);
    // Converged T on this line: 1.5070144 s (tests/phase.rs); tol 1e-6 by default.
    assert!((v["T"].as_f64().unwrap() - 1.5070144).abs() < 2e-6, "{v}");
    assert_eq!(v["grid"], 2000);
    let kinds = strings(&v["switch_points"], "kind");
    assert!(
        kinds.contains(&"singular") && kinds.contains(&"crossing"),
        "{kinds:?}"
    );
    assert!(v["saturated_fraction"].as_f64().unwrap() > 0.99);
    assert!(v["solve_s"].as_f64().unwrap() > 0.0);
    let b = numbers(&v["bounds"]);
    assert!(b[0] <= b[1] && b[1] <= b[2] && b[2] <= b[3], "{b:?}");
    // Bad input: a repeated waypoint and a wrong header name the file, line and value.
    let dir = Scratch::new("cli-paths");
    // `toparm path` on a file `name` holding `text`, which must fail.
    let bad_path = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        fails(&["path", path_str(&p)])
    };
    let (out, err) = bad_path("rep.csv", "phi_rad,psi_rad\n0,0\n0.5,0.5\n0.5,0.5\n");
    assert!(out.is_empty());
    assert!(
        err.contains("rep.csv") && err.contains("waypoint 2") && err.contains("repeats waypoint 1"),
        "{err}"
    );
    let (_, err) = bad_path("hdr.csv", "phi,psi\n0,0\n1,1\n");
    assert!(
        err.contains("hdr.csv") && err.contains("must be `phi_rad,psi_rad`"),
        "{err}"
    );
    let (_, err) = bad_path("nan.csv", "phi_rad,psi_rad\n0,0\nNaN,1\n");
    assert!(err.contains("nan.csv") && err.contains("NaN"), "{err}");
}

/// `toparm global --json`: the fields that issue 7 names, with both engines' clearance
/// from their own collision detection at or above the scenario's margin (0.01 m).
#[test]
fn global_json_reports_the_plan_and_both_engines_clearance() {
    let (_scratch, out) = out_dir("cli-global");
    let v = succeeds_json(&[
        "global",
        "scenarios/global_gap.toml",
        "--json",
        "--out",
        path_str(&out),
    ]);
    let t = v["T"].as_f64().unwrap();
    assert!(t > 1.0 && t < 1.2, "T = {t}");
    for e in ["mujoco", "rapier"] {
        if e == "mujoco" && !cfg!(feature = "mujoco") {
            continue;
        }
        let c = v["min_clearance"][e].as_f64().unwrap();
        assert!(c >= 0.01, "{e}: {c}");
    }
    assert!(!v["candidates"].as_array().unwrap().is_empty());
    assert!(v["search"]["expanded"].as_u64().unwrap() > 0);
    assert!(v["solve_s"].as_f64().unwrap() > 0.0);
    assert!(out.join("global_gap.rrd").is_file());
    // The refinement (issue 13): the plan is faster than the search's own B-spline
    // motion, and the report carries the fields users' scripts read.
    let ts = v["T_search"].as_f64().unwrap();
    assert!(t < 0.99 * ts, "T {t} against T_search {ts}");
    let r = &v["refinement"];
    assert!(r["N"].as_u64().unwrap() >= 40);
    assert!(r["iterations"].as_u64().unwrap() > 0);
    assert!(r["kkt_residual"].as_f64().unwrap() < 1e-8);
    assert!(r["max_violation"].as_f64().unwrap() < 1e-9);
    assert_eq!(r["structure"], "u1=-+-,u2=+-+");
    assert_eq!(r["exact"], true);
    assert!(r["solve_s"].as_f64().unwrap() > 0.0);
    let c = &r["contacts"][0];
    assert_eq!(
        (c["link"].as_u64(), c["obstacle"].as_u64()),
        (Some(2), Some(0))
    );
    assert_eq!(c["kind"], "touch");
    let tc = c["time"].as_f64().unwrap();
    assert!(tc > 0.0 && tc < t, "{tc}");
}

/// `toparm global` on the 3-link arm: the 3-D grid's fastest path seeds the direct
/// planner; the JSON carries `lattice` beside `refinement`.
#[test]
fn global_of_a_three_link_arm_reports_its_grid_path() {
    let (_scratch, out) = out_dir("cli-global3");
    let v = succeeds_json(&[
        "global",
        "scenarios/arm3_global_discs.toml",
        "--json",
        "--out",
        path_str(&out),
    ]);
    let l = &v["lattice"];
    assert_eq!(l["directions"], 26);
    let pts = l["points"].as_array().unwrap();
    assert_eq!(pts[0], serde_json::json!([0.0, 0.0, 0.0]));
    assert_eq!(pts[pts.len() - 1], serde_json::json!([1.4, -1.0, 0.5]));
    // t2 is a lower bound of the time along the grid path; the plan is a feasible
    // motion between the same states, slower than that bound (measured 0.058 < 0.352).
    let (t2, t) = (l["t2_s"].as_f64().unwrap(), v["T"].as_f64().unwrap());
    assert!(t2 > 0.0 && t2 < t, "t2 {t2}, T {t}");
    let seeds = v["refinement"]["seeds"].as_array().unwrap();
    assert!(seeds
        .iter()
        .any(|s| s["label"].as_str().unwrap().starts_with("grid path")));
    assert_eq!(v["passed"], true);
    assert!(out.join("arm3_global_discs.rrd").is_file());
}

/// `toparm global` on a scenario with another planner: an error naming the field.
#[test]
fn global_needs_a_global_scenario() {
    let (code, _, stderr) = toparm(&["global", "scenarios/paper_type3.toml"]);
    assert_eq!(code, 5, "an invalid value: {stderr}");
    assert!(stderr.contains("planner.kind"), "{stderr}");
}

/// Each error kind exits with its own code (the README's table): a file that is not
/// there (3), a scenario that is not TOML (4), one that fails validation (5), here and
/// in `suite`, which refuses every file before any work; a command line clap refuses (2).
#[test]
fn error_kinds_exit_with_their_own_codes() {
    let dir = Scratch::new("cli-exit-codes");
    let not_toml = dir.join("not_toml.toml");
    std::fs::write(&not_toml, "name = [\n").unwrap();
    let missing = dir.join("missing.toml");
    let invalid = "scenarios/malformed/optimal_goal_missing.toml";
    let cases: [(&[&str], i32, &str); 6] = [
        (&["global", path_str(&missing)], 3, "missing.toml"),
        (&["suite", path_str(&missing)], 3, "missing.toml"),
        (&["global", path_str(&not_toml)], 4, "not_toml.toml"),
        (&["global", invalid], 5, "the optimal planner needs a goal"),
        (&["suite", invalid], 5, "optimal_goal_missing.toml"),
        (&["global", "--no-such-flag"], 2, "--no-such-flag"),
    ];
    let mut wrong = vec![];
    for (args, want, names) in cases {
        let (code, out, err) = toparm(args);
        if code != want || !err.contains(names) || !out.is_empty() {
            wrong.push(format!(
                "toparm {}: exit {code}, expected {want}: {err}{out}",
                args.join(" ")
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

/// `toparm global` where no path exists: exit 12 (no path), the proved reason on
/// stderr, and the recording that shows the wall; with `--json` the same as an object.
#[test]
fn global_without_a_path_says_why_and_records_it() {
    let (_scratch, out) = out_dir("cli-global-nopath");
    let args = [
        "global",
        "scenarios/global_one_winding_psi0.toml",
        "--out",
        path_str(&out),
    ];
    let (code, stdout, stderr) = toparm(&args);
    assert_eq!(code, 12, "{stdout}{stderr}");
    assert!(stderr.contains("no collision-free path exists"), "{stderr}");
    assert!(out.join("global_one_winding_psi0.rrd").is_file());
    let (code, stdout, stderr) = toparm(&[&args[..], &["--json"]].concat());
    assert_eq!(code, 12, "{stderr}");
    assert!(stderr.contains("no collision-free path exists"), "{stderr}");
    let v = json(&stdout);
    assert_eq!(v["passed"], false);
    assert!(v["error"].as_str().unwrap().contains("proved on"));
    assert!(v["recording"].as_str().unwrap().ends_with(".rrd"));
}

/// The MJCF text without its header comment.
fn without_header(xml: &str) -> String {
    let end = xml.find("-->").map_or(0, |i| i + 3);
    xml[end..].trim_start().to_string()
}

#[test]
fn mjcf_generates_the_shipped_models_and_writes_atomically() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The shipped 2-link files are the generated ones, apart from their header comment.
    for m in ["geering_arm", "geering_arm_friction", "geering_arm_tilted"] {
        let toml = root.join(format!("models/{m}.toml"));
        let out = succeeds(&["mjcf", toml.to_str().unwrap()]);
        let shipped = std::fs::read_to_string(root.join(format!("models/{m}.xml"))).unwrap();
        assert_eq!(without_header(&out), without_header(&shipped), "{m}");
    }
    // -o writes the same text, and MuJoCo loads it as a model file.
    let dir = Scratch::new("cli-mjcf");
    let file = dir.join("planar3.xml");
    let toml = root.join("models/planar3.toml");
    let printed = succeeds(&["mjcf", toml.to_str().unwrap()]);
    assert!(printed.contains(r#"<joint name="q3"/>"#), "{printed}");
    assert!(printed.contains(r#"<motor name="u3" joint="q3" ctrlrange="-8 8"/>"#));
    succeeds(&["mjcf", toml.to_str().unwrap(), "-o", file.to_str().unwrap()]);
    assert_eq!(std::fs::read_to_string(&file).unwrap(), printed);
    // A 7-link model: refused with the file, field and value, and nothing written.
    let bad = root.join("scenarios/malformed/models/seven_link_arm.toml");
    let target = dir.join("seven.xml");
    let (_, err) = fails(&[
        "mjcf",
        bad.to_str().unwrap(),
        "-o",
        target.to_str().unwrap(),
    ]);
    assert!(
        err.contains("seven_link_arm.toml") && err.contains("field `links` = 7"),
        "{err}"
    );
    assert!(!target.exists());
}

#[test]
fn solve_certifies_the_friction_and_tilted_arms_through_the_direct_route() {
    // Shooting from the paper's frictionless anchors finds nothing on these arms; the
    // direct transcription + exact structure solve does, with the certificate. Measured
    // T: 1.003627289 s (friction), 0.967217118 s (tilted); the suite's optimal_friction
    // and optimal_tilted reach the same extremals.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (model, t) in [
        ("geering_arm_friction", 1.003627289),
        ("geering_arm_tilted", 0.967217118),
    ] {
        let m = root.join(format!("models/{model}.toml"));
        let v = succeeds_json(&[
            "--model",
            m.to_str().unwrap(),
            "solve",
            "--phi-b",
            "0.76",
            "--psi-b=-2pi",
            "--json",
        ]);
        let got = v["T"].as_f64().unwrap();
        assert!((got - t).abs() < 1e-6, "{model}: T = {got}");
        assert_eq!(v["paper_type"], "3", "{model}");
        assert_eq!(v["certificate"]["optimal"], true, "{model}: {v}");
    }
}

#[test]
fn replay_takes_any_arm_with_its_generated_mujoco_model() {
    // The 3-link bang-bang schedule of the suite, without --mjcf: MuJoCo gets the model
    // generated from --model. Measured against the model's own RK4 (dt 1e-4): MuJoCo
    // 1.02e-6, Rapier 6.5e-4 (as arm3_schedule in the suite).
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("models/planar3.toml");
    let sched = root.join("scenarios/schedules/arm3_bang.csv");
    for (engine, limit) in [("mujoco", 3e-6), ("rapier", 2e-3)] {
        let args = [
            "--model",
            model.to_str().unwrap(),
            "replay",
            sched.to_str().unwrap(),
            "--engine",
            engine,
            "--json",
        ];
        // A build without the `mujoco` feature refuses the engine by name.
        if !toparm::sim::built(engine) {
            let (out, err) = fails(&args);
            assert!(err.contains("not built into this binary"), "{err}");
            assert!(
                out.is_empty(),
                "no report of a replay that did not run: {out}"
            );
            continue;
        }
        let v = succeeds_json(&args);
        let x = numbers(&v["final_state"]);
        assert_eq!(x.len(), 6, "{engine}");
        assert_eq!(numbers(&v["max_abs_torque"]), [40.0, 20.0, 8.0], "{engine}");
        let e = v["error_vs_predicted"].as_f64().unwrap();
        assert!(e < limit, "{engine}: {e}");
        assert!(x.iter().any(|v| v.abs() > 0.1), "the arm moves: {v}");
    }
    // A goal with the 2-link arm's two angles is refused with the count.
    let (_, err) = fails(&[
        "--model",
        model.to_str().unwrap(),
        "replay",
        sched.to_str().unwrap(),
        "--engine",
        "reference",
        "--goal",
        "0.76,-2pi",
    ]);
    assert!(err.contains("expected 3 joint angles"), "{err}");
}

// Silent successes (issue 24, item 4): a command that did not do what was asked exits
// non-zero, and an implausible model is named on stderr.

/// The shipped 2-link arm with `from` replaced by `to`, written to `dir`/`name`.
fn arm_with(dir: &Scratch, name: &str, from: &str, to: &str) -> PathBuf {
    let text = include_str!("../models/geering_arm.toml");
    assert!(text.contains(from), "{from}");
    let p = dir.join(name);
    std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
    p
}

/// The `warning:` lines of `stderr`.
fn warnings(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .collect()
}

#[test]
fn path_that_does_not_converge_fails_and_writes_no_schedule() {
    let dir = Scratch::new("cli-path-conv");
    // 400 mm typed as m: link 1 is 400 m long.
    let model = arm_with(&dir, "arm400.toml", "length_m = 0.4 ", "length_m = 400 ");
    let line = scenario("paths/line_0.76_-2pi.csv");
    let sched = dir.join("never.csv");
    let (rc, out, err) = toparm(&[
        "--model",
        path_str(&model),
        "path",
        &line,
        "--json",
        "--schedule-out",
        path_str(&sched),
    ]);
    assert_eq!(
        rc, 1,
        "ran, did not converge: exit 1 (README): {err}\n{out}"
    );
    let v = json(&out);
    assert_eq!(v["converged"], false, "{v}");
    let change = v["t_change"].as_f64().unwrap();
    // Measured: |T(64000) - T(32000)| = 5.3e-6 s, T = 639.2 s.
    assert!(change > 1e-6, "{v}");
    assert_eq!(
        v["convergence"].as_array().unwrap().len(),
        7,
        "6 doublings ran"
    );
    assert!(
        err.contains("line_0.76_-2pi.csv")
            && err.contains("did not converge")
            && err.contains("--tol 1e-6")
            && err.contains("never.csv not written"),
        "{err}"
    );
    assert!(!sched.exists(), "no schedule from an unconverged T");
    // The model's implausible length is named too, and the warning can be silenced.
    let w = warnings(&err);
    assert!(
        w.len() == 1 && w[0].contains("arm400.toml: field `links[0].length_m` = 400"),
        "{err}"
    );
    let (rc2, _, err) = toparm(&[
        "--model",
        path_str(&model),
        "path",
        &line,
        "--no-plausibility-warnings",
    ]);
    assert_eq!(rc2, rc, "the warning does not change the exit code");
    assert!(warnings(&err).is_empty(), "{err}");
    // The shipped arm on the same line converges: the same command exits 0.
    let v = succeeds_json(&["path", &line, "--json", "--schedule-out", path_str(&sched)]);
    assert_eq!(v["converged"], true, "{v}");
    assert!(v["t_change"].as_f64().unwrap() <= 1e-6, "{v}");
    assert!(sched.is_file());
}

#[test]
fn replay_starts_where_told_and_fails_on_a_missed_goal() {
    let dir = Scratch::new("cli-replay-start");
    // A path from (0, 1) to (0.76, -1): its schedule replayed from the default start
    // q = 0 cannot reach the path's end.
    let wp = dir.join("from01.csv");
    std::fs::write(&wp, "phi_rad,psi_rad\n0,1\n0.76,-1\n").unwrap();
    let sched = dir.join("from01.schedule.csv");
    succeeds(&["path", path_str(&wp), "--schedule-out", path_str(&sched)]);
    let (out, err) = fails(&replay(
        &sched,
        "reference",
        &["--goal", "0.76,-1", "--json"],
    ));
    let v = json(&out);
    assert_eq!(v["goal_reached"], false, "{v}");
    assert_eq!(numbers(&v["start_state"]), [0.0; 4]);
    // Measured: 2.695 (psi' at T), in every engine.
    let miss = v["error_vs_goal"].as_f64().unwrap();
    assert!(miss > 0.5, "{v}");
    assert!(
        err.contains("misses --goal")
            && err.contains(&format!("{miss:.3e}"))
            && err.contains("--goal-tol 2e-2")
            && err.contains("--start"),
        "{err}"
    );
    // From the path's own start it lands on the goal in every engine built: measured
    // 4.6e-6 (reference and MuJoCo: the torques sampled in arcs of 1e-3 s), 5.7e-5 (Rapier).
    for (engine, limit) in [("reference", 1e-5), ("mujoco", 1e-5), ("rapier", 2e-4)]
        .into_iter()
        .filter(|(e, _)| toparm::sim::built(e))
    {
        let v = succeeds_json(&replay(
            &sched,
            engine,
            &["--start", "0,1", "--goal", "0.76,-1", "--json"],
        ));
        assert_eq!(numbers(&v["start_state"]), [0.0, 0.0, 1.0, 0.0], "{engine}");
        assert_eq!(v["goal_reached"], true, "{engine}: {v}");
        let e = v["error_vs_goal"].as_f64().unwrap();
        assert!(e < limit, "{engine}: {e}");
    }
    // A step of 1 s is refused with the rule of scenario files' dt_s.
    let (out, err) = fails(&replay(
        &sched,
        "reference",
        &["--dt", "1", "--start", "0,1"],
    ));
    assert!(
        out.is_empty() && err.contains("field `--dt` = 1") && err.contains("<= 0.1 s"),
        "{err}"
    );
    // RK4 in steps of 0.1 s (cut at the switches) on type 3: measured miss 3.98e-2; at
    // 0.05 s 1.9e-3, at 0.01 s 2.0e-6.
    let t3 = dir.join("t3.csv");
    solve_schedule(&t3, &["--phi-b", "0.76", "--psi-b=-2pi"]);
    let coarse = ["--dt", "0.1", "--goal", "0.76,-2pi", "--json"];
    let (out, err) = fails(&replay(&t3, "reference", &coarse));
    let miss = json(&out)["error_vs_goal"].as_f64().unwrap();
    assert!(miss > 2e-2 && err.contains("misses --goal"), "{err}");
    // The same replay passes a --goal-tol above its miss; a tolerance <= 0 is refused.
    let loose = format!("{}", 2.0 * miss);
    succeeds(&replay(
        &t3,
        "reference",
        &[&coarse[..], &["--goal-tol", &loose]].concat(),
    ));
    let (_, err) = fails(&replay(&t3, "reference", &["--goal-tol", "0"]));
    assert!(err.contains("field `--goal-tol` = 0"), "{err}");
    let (_, err) = fails(&replay(&t3, "reference", &["--start", "0.5"]));
    assert!(
        err.contains("field `--start` = 0.5") && err.contains("PHI,PSI"),
        "{err}"
    );
}

#[test]
fn replay_refuses_options_its_engine_does_not_have() {
    let dir = Scratch::new("cli-replay-opts");
    let t3 = dir.join("t3.csv");
    solve_schedule(&t3, &["--phi-b", "0.76", "--psi-b=-2pi"]);
    let xml = format!("{}/models/geering_arm.xml", env!("CARGO_MANIFEST_DIR"));
    // The wording of src/scenario/parse.rs's engines.<e>.integrator and .substeps.
    for (engine, flag, value, why) in [
        (
            "rapier",
            "--integrator",
            "euler",
            "only MuJoCo has an integrator choice",
        ),
        (
            "reference",
            "--integrator",
            "rk4",
            "only MuJoCo has an integrator choice",
        ),
        (
            "reference",
            "--mjcf",
            xml.as_str(),
            "only MuJoCo loads an MJCF model",
        ),
        (
            "rapier",
            "--mjcf",
            xml.as_str(),
            "only MuJoCo loads an MJCF model",
        ),
        ("mujoco", "--substeps", "5", "only Rapier has substeps"),
        ("reference", "--substeps", "5", "only Rapier has substeps"),
    ] {
        let (out, err) = fails(&replay(&t3, engine, &[flag, value]));
        assert!(
            out.is_empty()
                && err.contains(&format!(
                    "field `{flag}` = {value}: {why} (--engine {engine})"
                )),
            "{engine} {flag}: {err}"
        );
    }
    // Where the engine has the option it is taken: Rapier with 1 substep against its
    // default 10 (a different replay), MuJoCo's Euler against its RK4.
    let err = |engine: &str, more: &[&str]| {
        let v = succeeds_json(&replay(&t3, engine, &[more, &["--json"]].concat()));
        v["error_vs_predicted"].as_f64().unwrap()
    };
    if toparm::sim::built("rapier") {
        assert_ne!(err("rapier", &[]), err("rapier", &["--substeps", "1"]));
    }
    if toparm::sim::built("mujoco") {
        assert_ne!(
            err("mujoco", &[]),
            err("mujoco", &["--integrator", "euler"])
        );
        err("mujoco", &["--mjcf", &xml]);
    }
}

#[test]
fn implausible_models_warn_with_the_field_and_keep_the_exit_code() {
    let dir = Scratch::new("cli-plausible");
    // Degrees typed as radians in a model a scenario names.
    let model = arm_with(&dir, "deg.toml", "[-7.0, 7.0]", "[-180, 180]");
    let sc = dir.join("deg.toml.scenario.toml");
    let planned = format!(
        "{}/scenarios/schedules/planned_type3.csv",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::write(
        &sc,
        format!(
            "name = \"deg\"\ndescription = \"degrees\"\nmodel = \"deg.toml\"\n\
             goal = {{ q_rad = [0.76, \"-2pi\"] }}\n\
             planner = {{ kind = \"schedule\", file = {planned:?} }}\n"
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let args = suite(&out, &[path_str(&sc), "--engines", "reference"]);
    let (rc, _, err) = toparm(&args);
    assert_eq!(rc, 0, "{err}");
    let w = warnings(&err);
    assert!(
        w.len() == 1
            && w[0].contains("deg.toml: field `links[1].position_limits_rad` = [-180, 180]")
            && w[0].contains("degrees"),
        "{err}"
    );
    let (rc, _, err) = toparm(&[&args[..], &["--no-plausibility-warnings"]].concat());
    assert!(rc == 0 && warnings(&err).is_empty(), "{err}");
    // `mjcf` and `--model`: the same warning, the same success.
    let (rc, _, err) = toparm(&["mjcf", path_str(&model)]);
    assert!(rc == 0 && warnings(&err).len() == 1, "{err}");
    let (rc, _, err) = toparm(&["--model", path_str(&model), "solve", "--phi-b", "0.76"]);
    assert!(rc == 0 && warnings(&err).len() == 1, "{err}");
    // The shipped arm: no warning.
    let (rc, _, err) = toparm(&["solve", "--phi-b", "0.76"]);
    assert!(rc == 0 && warnings(&err).is_empty(), "{err}");
}
