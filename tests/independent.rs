//! toparm's `global` plans against an independent optimum (issue 25, item 8): the same
//! minimum-time problem solved by `scripts/casadi_global.py` (CasADi + IPOPT, multiple
//! shooting, many naive guesses; no toparm code) on 20 seeded layouts of two and three
//! obstacles and on the issue's three named layouts, all written by
//! `scripts/independent_layouts.py` into a scratch folder.
//!
//! Ignored: it takes tens of minutes and needs `python3` with `casadi` and `numpy`
//! (`pip install casadi numpy`). Run it with
//!
//! ```text
//! cargo test --release --test independent -- --ignored --nocapture
//! ```
//!
//! Environment (all optional): `TOPARM_INDEPENDENT_LAYOUTS` a folder of scenario files to
//! use instead of generating them; `TOPARM_CASADI_ARGS` extra arguments for the script
//! (e.g. `--guesses 8`); `TOPARM_CASADI_CACHE` a folder where the script's reports are
//! kept (NAME.json) and read back on the next run; `TOPARM_INDEPENDENT_OUT` a file that
//! gets one JSON line per layout (both results and the gap).

mod common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// How much slower than the independent optimum a plan may be (relative), once the
/// contact buffer's first-order cost is taken off (see `buffer` below). The independent
/// solve samples the clearance at its RK4 substeps only (it may slip below the margin by
/// ~1e-5 m between them); its piecewise-constant torques on 120 uniform intervals put it
/// 3e-6 to 6e-5 above the continuous optimum, which only hides part of a gap. A missed
/// homotopy class or winding costs far more than 5e-5.
const TOLERANCE: f64 = 5e-5;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn json_of(out: &[u8], what: &str) -> Value {
    let text = String::from_utf8_lossy(out);
    let start = text
        .find('{')
        .unwrap_or_else(|| panic!("{what}: no JSON in {text}"));
    serde_json::from_str(&text[start..]).unwrap_or_else(|e| panic!("{what}: {e}: {text}"))
}

/// toparm's plan: its T (None where it found no plan) and its report.
fn toparm(file: &Path, out: &Path) -> (Option<f64>, Value, f64) {
    let t0 = std::time::Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_toparm"))
        .args([
            "global",
            &file.display().to_string(),
            "--json",
            "--engines",
            "reference",
            "--out",
        ])
        .arg(out)
        .output()
        .expect("run toparm");
    let wall = t0.elapsed().as_secs_f64();
    let v = json_of(&o.stdout, &format!("toparm global {}", file.display()));
    (v["T"].as_f64(), v, wall)
}

/// The independent optimum: its T (None where no guess converged) and its report.
fn casadi(file: &Path) -> (Option<f64>, Value) {
    // A cache of the script's reports (`TOPARM_CASADI_CACHE`, NAME.json per layout):
    // the slow side of the comparison need not run again for a new toparm build.
    let cached = std::env::var("TOPARM_CASADI_CACHE")
        .ok()
        .map(|d| PathBuf::from(d).join(file.with_extension("json").file_name().unwrap()));
    if let Some(Ok(text)) = cached.as_ref().map(std::fs::read) {
        let v = json_of(&text, "cached casadi_global.py report");
        return (v["T"].as_f64(), v);
    }
    let mut c = Command::new("python3");
    c.arg(root().join("scripts/casadi_global.py")).arg(file);
    if let Ok(extra) = std::env::var("TOPARM_CASADI_ARGS") {
        c.args(extra.split_whitespace());
    }
    let o = c.output().expect("run python3 scripts/casadi_global.py");
    assert!(
        o.status.success(),
        "casadi_global.py {}: {}",
        file.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let v = json_of(&o.stdout, &format!("casadi_global.py {}", file.display()));
    if let Some(p) = cached {
        std::fs::write(p, &o.stdout).expect("TOPARM_CASADI_CACHE");
    }
    (v["T"].as_f64(), v)
}

/// Which seed the plan came from and the best T each seed family reached.
fn seeds_of(plan: &Value) -> String {
    let Some(seeds) = plan["refinement"]["seeds"].as_array() else {
        return "-".into();
    };
    seeds
        .iter()
        .map(|s| {
            let label = s["label"].as_str().unwrap_or("?");
            let short = label.split(", T =").next().unwrap_or(label);
            let t = s["refined_t"].as_f64().or(s["coarse_t"].as_f64());
            format!("{short}: {}", t.map_or("-".into(), |t| format!("{t:.6}")))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

#[test]
#[ignore = "measurement (tens of minutes, needs python3 with casadi): toparm global against an independent CasADi multi-start on 23 layouts"]
fn plans_are_not_slower_than_an_independent_multi_start() {
    let scratch = common::Scratch::new("independent");
    let dir = match std::env::var("TOPARM_INDEPENDENT_LAYOUTS") {
        Ok(d) => PathBuf::from(d),
        Err(_) => {
            let dir = scratch.join("layouts");
            let o = Command::new("python3")
                .arg(root().join("scripts/independent_layouts.py"))
                .arg(&dir)
                .output()
                .expect("run python3 scripts/independent_layouts.py");
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            dir
        }
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("layouts")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no layouts in {}", dir.display());
    let out = scratch.join("out");
    let mut log = std::env::var("TOPARM_INDEPENDENT_OUT")
        .ok()
        .map(|p| std::fs::File::create(p).expect("TOPARM_INDEPENDENT_OUT"));
    let mut worst: Option<(f64, String, f64)> = None;
    let mut failures = vec![];
    println!(
        "{:<20} {:>12} {:>12} {:>10} {:>10} {:>10}  {:<10} {:<10}  toparm's seeds (refined T)",
        "layout", "toparm T", "CasADi T", "gap", "buffer", "net gap", "psi_b (t)", "psi_b (c)"
    );
    for f in &files {
        let name = f.file_stem().unwrap().to_string_lossy().to_string();
        let (tt, plan, wall) = toparm(f, &out);
        let (tc, ind) = casadi(f);
        let gap = match (tt, tc) {
            (Some(a), Some(b)) => Some(a / b - 1.0),
            (None, Some(_)) => Some(f64::INFINITY),
            _ => None,
        };
        // The plan keeps margin + contact buffer at its touches, the independent solve the
        // margin: to first order that costs sum(multiplier) * buffer (s), which is not a
        // missed optimum (measured: 2.4e-4 - 2.6e-4 s where the touch multiplier is 2.5 -
        // 2.7; an independent solve at margin + buffer lands 6e-5 above the plan).
        let buffer = plan["refinement"]["planned_margin_m"]
            .as_f64()
            .unwrap_or(0.0)
            - ind["margin_m"].as_f64().unwrap_or(0.0);
        let lambda: f64 = plan["refinement"]["contacts"].as_array().map_or(0.0, |c| {
            c.iter().filter_map(|c| c["multiplier"].as_f64()).sum()
        });
        // (+ 0.0: an empty sum is -0.0)
        let buffer_rel = tc.map_or(0.0, |t| lambda * buffer.max(0.0) / t) + 0.0;
        let net = gap.map(|g| g - buffer_rel);
        let goal_t = plan["refinement"]["goal"]
            .as_array()
            .or(plan["goal"].as_array())
            .map(|g| format!("{:.3}", g[1].as_f64().unwrap_or(f64::NAN)))
            .unwrap_or("-".into());
        let goal_c = ind["goal"]
            .as_array()
            .map(|g| format!("{:.3}", g[1].as_f64().unwrap_or(f64::NAN)))
            .unwrap_or("-".into());
        let fmt = |t: Option<f64>| t.map_or("none".to_string(), |t| format!("{t:.7}"));
        println!(
            "{name:<20} {:>12} {:>12} {:>10} {:>10} {:>10}  {goal_t:<10} {goal_c:<10}  {}",
            fmt(tt),
            fmt(tc),
            gap.map_or("-".into(), |g| format!("{g:+.2e}")),
            format!("{buffer_rel:.2e}"),
            net.map_or("-".into(), |g| format!("{g:+.2e}")),
            seeds_of(&plan)
        );
        if let Some(l) = log.as_mut() {
            use std::io::Write;
            let line = serde_json::json!({
                "layout": name, "toparm_T": tt, "casadi_T": tc, "gap": gap,
                "buffer_rel": buffer_rel, "net_gap": net,
                "toparm_wall_s": wall, "toparm_goal": plan["refinement"]["goal"],
                "toparm_structure": plan["refinement"]["structure"],
                "toparm_contacts": plan["refinement"]["contacts"],
                "toparm_seeds": plan["refinement"]["seeds"],
                "toparm_candidates": plan["candidates"].as_array().map(|c| c.iter().map(|c| serde_json::json!({
                    "goal": c["goal"], "verdict": c["verdict"], "bounds": c["bounds"],
                    "T_local": c["optimised"]["T"]})).collect::<Vec<_>>()),
                "toparm_error": plan["error"],
                "casadi": ind,
            });
            writeln!(l, "{line}").expect("write");
        }
        if let (Some(g), Some(n)) = (gap, net) {
            if worst.as_ref().is_none_or(|(w, ..)| g > *w) {
                worst = Some((g, name.clone(), n));
            }
            if n > TOLERANCE {
                failures.push(format!("{name}: {g:+.3e} ({n:+.3e} net of the buffer)"));
            }
        }
    }
    if let Some((w, name, n)) = &worst {
        println!(
            "worst gap (toparm T / CasADi T - 1): {w:+.3e} on {name} ({n:+.3e} net of the buffer)"
        );
    }
    assert!(
        failures.is_empty(),
        "toparm slower than the independent optimum by more than {TOLERANCE:e} on: {}",
        failures.join(", ")
    );
}
