//! Mutation fuzzing through the command line: seeded mutants of the 3- and 6-link model
//! files, of `optimal` and `global` scenarios and of polygon obstacles, each run by the
//! `toparm` binary. Every mutant must end without a panic, within a time bound, without a
//! partial output file, and, where it is refused, with a message that names the file and
//! a field or a line.
//!
//! - Model mutants: `toparm mjcf MUTANT -o OUT/arm.xml` (it reads and validates the model
//!   and plans nothing).
//! - Scenario mutants: `toparm suite MUTANT --engines none --out OUT`. The suite loads and
//!   validates every file before it looks at `--engines`, and refuses the unknown engine
//!   before it plans or writes anything: a file that parses ends with that refusal, one
//!   that does not with its own error.
//! - A bounded share of the accepted scenario mutants is also planned and replayed
//!   (`--engines reference --json`) under a time bound.
//!
//! `TOPARM_FUZZ_MUTANTS` (default 1200) sets the number of mutants, `TOPARM_FUZZ_PLANNED`
//! (default 4) how many accepted ones are planned, `TOPARM_FUZZ_SEED` the seed (default 24).
//! The counts of docs/testing.md ("Fuzzing") come from this test.

mod common;

use common::Scratch;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A file the mutants are made from.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Kind {
    /// An arm model (`models/*.toml`), run by `toparm mjcf`.
    Model,
    /// A scenario, run by `toparm suite`; `plannable`: fast enough to plan under the bound.
    Scenario { plannable: bool },
}

/// The seeds: the 3- and 6-link models, `optimal` and `global` scenarios of 2, 3 and 6
/// links, and two scenarios with polygons (tests/fuzz_seeds/).
const SEEDS: &[(&str, Kind)] = &[
    ("models/planar3.toml", Kind::Model),
    ("models/planar6.toml", Kind::Model),
    (
        "scenarios/arm3_optimal_free.toml",
        Kind::Scenario { plannable: true },
    ),
    (
        "scenarios/arm3_optimal_discs.toml",
        Kind::Scenario { plannable: false },
    ),
    (
        "scenarios/arm6_optimal_line.toml",
        Kind::Scenario { plannable: true },
    ),
    (
        "scenarios/optimal_around.toml",
        Kind::Scenario { plannable: true },
    ),
    (
        "scenarios/arm3_global_discs.toml",
        Kind::Scenario { plannable: false },
    ),
    (
        "scenarios/global_around.toml",
        Kind::Scenario { plannable: true },
    ),
    (
        "tests/fuzz_seeds/polygons_global.toml",
        Kind::Scenario { plannable: true },
    ),
    (
        "tests/fuzz_seeds/polygons_optimal3.toml",
        Kind::Scenario { plannable: true },
    ),
];

/// Parsing and validating a file takes milliseconds: 20 s means it hangs, even on a
/// loaded 2-core machine.
const PARSE_BOUND: Duration = Duration::from_secs(20);
/// Planning and replaying one scenario with the reference engine: the slowest seed
/// marked plannable (arm6_optimal_line) takes about 10 s alone on the 2-core VM.
const PLAN_BOUND: Duration = Duration::from_secs(180);

/// Replacements for a number.
const NUMBERS: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1",
    "2",
    "4",
    "7",
    "0.5",
    "-0.5",
    "1e-300",
    "1e308",
    "-1e308",
    "1e999",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551616",
    "1000000",
    "3.0e6",
    "\"x\"",
    "\"1.0\"",
    "true",
    "[]",
    "{}",
    "[1.0, 2.0]",
    "[[0.0, 0.0]]",
    "1979-05-27",
    "0x10",
];

/// Replacements for a string.
const STRINGS: &[&str] = &[
    "\"\"",
    "\" \"",
    "\"../nonexistent.toml\"",
    "\"/\"",
    "\".\"",
    "1",
    "0.5",
    "true",
    "[]",
    "\"optimal\"",
    "\"global\"",
    "\"path\"",
    "\"bang_bang\"",
    "\"schedule\"",
    "\"polygon\"",
    "\"circle\"",
    "\"pi\"",
    "\"-2pi\"",
    "\"pi/0\"",
    "\"1e400pi\"",
    "\"nanpi\"",
    "\"two pi\"",
    "\"rk4\"",
    "\"euler\"",
    "\"u1=+-,u2=-+\"",
    "\"\\u0000\"",
    "\"é\"",
];

/// Keys a key may be renamed to: fields of the planners, states, obstacles and models.
const KEYS: &[&str] = &[
    "refine",
    "same_pose",
    "exact",
    "control_points",
    "waypoints",
    "box_rad",
    "spacing_rad",
    "max_iterations",
    "contact_buffer_m",
    "tube_rad",
    "grid_halvings",
    "opt_grid",
    "max_candidates",
    "epsilon_s",
    "resolution_s",
    "turn_limit_deg",
    "structure",
    "file",
    "q_rad",
    "qd_rad_s",
    "radius_m",
    "center_m",
    "vertices_m",
    "shape",
    "kind",
    "mass_kg",
    "length_m",
    "com_m",
    "torque_limit_Nm",
    "position_limits_rad",
    "inertia_about_joint_kgm2",
    "viscous_friction_Nms",
    "gravity_mps2",
    "T_s",
    "T_tol_s",
    "T_max_s",
    "mjcf",
    "model",
    "name",
];

/// Whole lines to insert.
const LINES: &[&str] = &[
    "refine = false",
    "same_pose = true",
    "exact = false",
    "[[obstacles]]",
    "shape = \"polygon\"",
    "vertices_m = [[0.1, 0.1], [0.2, 0.1], [0.2, 0.2]]",
    "vertices_m = []",
    "[[obstacles]]\nshape = \"polygon\"\nvertices_m = [[0.3, 0.3], [0.3, 0.3], [0.4, 0.4]]",
    "[[obstacles]]\nshape = \"circle\"\ncenter_m = [0.0, 0.0]\nradius_m = 0.05",
    "[[links]]",
    "[links.tip_load]\nmass_kg = -1.0\ninertia_kgm2 = 0.0",
    "[expect]",
    "T_max_s = 0.1",
    "[expect]\nT_s = 0.3\nT_tol_s = 1e-9",
    "[[expect.must_fail]]\ncheck = \"final_vs_plan\"\nreason = \"x\"",
    "control_points = [[0.0, 0.0, 0.0], [1.4, -1.0, 0.5]]",
    "waypoints = \"paths/spline4.csv\"",
    "qd_rad_s = [1.0, 0.0, 0.0]",
    "start = { q_rad = [0.1, 0.2, 0.3] }",
    "goal = { q_rad = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7] }",
    "box_rad = [[-1.0, 1.0]]",
    "[engines.mujoco]\nenabled = false",
    "[engines.rapier]\nsubsteps = 0",
    "[tolerances.reference]\nfinal_vs_plan = -1.0",
    "planner = { kind = \"optimal\" }",
    "planner = { kind = \"global\", refine = false }",
    "mjcf = \"../models/geering_arm.xml\"",
    "clearance_margin_m = 1e300",
    "gravity_mps2 = [0.0, -9.81, 0.0]",
    "description = \"\"\"",
    "key = ",
    "= 1",
    "[",
];

/// Polygons put in place of a `vertices_m` array: clockwise, degenerate, self-crossing
/// (a pentagram: every turn is to the left, yet it is no convex polygon), huge, NaN,
/// around the base, two vertices.
const POLYGONS: &[&str] = &[
    "[[0.48, 0.28], [0.48, 0.20], [0.40, 0.20], [0.40, 0.28]]",
    "[[0.4, 0.2], [0.4, 0.2], [0.4, 0.2]]",
    "[[0.4, 0.2], [0.5, 0.2], [0.6, 0.2]]",
    "[[0.5, 0.0], [0.1545, 0.4755], [-0.4045, 0.2939], [-0.4045, -0.2939], [0.1545, -0.4755]]",
    "[[0.7, 0.75], [0.6412, 0.5691], [0.7951, 0.6809], [0.6049, 0.6809], [0.7588, 0.5691]]",
    "[[1e300, 1e300], [2e300, 1e300], [2e300, 2e300]]",
    "[[nan, 0.0], [1.0, 0.0], [1.0, 1.0]]",
    "[[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]]",
    "[[0.5, 0.5], [0.6, 0.5]]",
    "[[0.5, 0.5, 0.0], [0.6, 0.5, 0.0], [0.6, 0.6, 0.0]]",
    "[[0.5], [0.6], [0.7]]",
];

/// The code part of each line (before a `#` outside a string): (line start, code end).
fn code_spans(text: &str) -> Vec<(usize, usize)> {
    let mut out = vec![];
    let mut start = 0;
    for line in text.split_inclusive('\n') {
        let mut in_str = false;
        let mut end = line.trim_end_matches('\n').len();
        for (i, c) in line.char_indices() {
            match c {
                '"' => in_str = !in_str,
                '#' if !in_str => {
                    end = i;
                    break;
                }
                _ => {}
            }
        }
        out.push((start, start + end));
        start += line.len();
    }
    out
}

/// Byte spans (start, end) of one kind of token.
type Spans = Vec<(usize, usize)>;

/// Byte spans of the numbers, strings and keys in the code of `text`.
fn tokens(text: &str) -> (Spans, Spans, Spans) {
    let (mut nums, mut strs, mut keys) = (vec![], vec![], vec![]);
    let b = text.as_bytes();
    for (s, e) in code_spans(text) {
        let mut i = s;
        while i < e {
            let c = b[i];
            if c == b'"' {
                let j = (i + 1..e).find(|&j| b[j] == b'"').unwrap_or(e - 1);
                strs.push((i, j + 1));
                i = j + 1;
            } else if c.is_ascii_digit()
                || ((c == b'-' || c == b'+') && i + 1 < e && b[i + 1].is_ascii_digit())
            {
                let prev_ok = i == s || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
                let mut j = i + 1;
                while j < e && (b[j].is_ascii_alphanumeric() || b"._+-".contains(&b[j])) {
                    j += 1;
                }
                if prev_ok {
                    nums.push((i, j));
                }
                i = j;
            } else if c.is_ascii_alphabetic() || c == b'_' {
                let mut j = i + 1;
                while j < e && (b[j].is_ascii_alphanumeric() || b[j] == b'_') {
                    j += 1;
                }
                let k = (j..e).find(|&k| b[k] != b' ').unwrap_or(e);
                if k < e && b[k] == b'=' {
                    keys.push((i, j));
                }
                i = j;
            } else {
                i += 1;
            }
        }
    }
    (nums, strs, keys)
}

/// The innermost arrays `[...]` of the code of `text` (byte spans, brackets included).
fn arrays(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = vec![];
    for (s, e) in code_spans(text) {
        let mut open = None;
        for (i, &c) in b.iter().enumerate().take(e).skip(s) {
            match c {
                b'[' => open = Some(i),
                b']' => {
                    if let Some(o) = open.take() {
                        out.push((o, i + 1));
                    }
                }
                _ => {}
            }
        }
    }
    out
}

fn pick<'a, T>(rng: &mut ChaCha8Rng, xs: &'a [T]) -> Option<&'a T> {
    (!xs.is_empty()).then(|| &xs[rng.gen_range(0..xs.len())])
}

fn splice(text: &str, (s, e): (usize, usize), with: &str) -> String {
    format!("{}{with}{}", &text[..s], &text[e..])
}

/// A char boundary of `text` at or before byte `i`.
fn boundary(text: &str, mut i: usize) -> usize {
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// One mutation of `text`, and its name.
fn mutate_once(text: &str, rng: &mut ChaCha8Rng) -> (String, &'static str) {
    let lines: Vec<&str> = text.lines().collect();
    let (nums, strs, keys) = tokens(text);
    let join = |ls: Vec<&str>| ls.join("\n") + "\n";
    for _ in 0..20 {
        // Values first: most mutants should get past the TOML layer to validation.
        const WEIGHTS: [u32; 12] = [2, 1, 1, 6, 6, 4, 2, 3, 1, 4, 1, 4];
        let mut w = rng.gen_range(0..WEIGHTS.iter().sum::<u32>());
        let op = WEIGHTS
            .iter()
            .position(|&x| {
                let hit = w < x;
                w = w.saturating_sub(x);
                hit
            })
            .unwrap();
        let out = match op {
            0 if lines.len() > 1 => {
                let mut ls = lines.clone();
                ls.remove(rng.gen_range(0..ls.len()));
                Some((join(ls), "delete line"))
            }
            1 => {
                let mut ls = lines.clone();
                let k = rng.gen_range(0..ls.len());
                ls.insert(k, ls[k]);
                Some((join(ls), "duplicate line"))
            }
            2 if lines.len() > 1 => {
                let mut ls = lines.clone();
                let (a, b) = (rng.gen_range(0..ls.len()), rng.gen_range(0..ls.len()));
                ls.swap(a, b);
                Some((join(ls), "swap lines"))
            }
            3 | 4 => pick(rng, &nums).copied().map(|span| {
                let old: f64 = text[span.0..span.1].parse().unwrap_or(1.0);
                let new = match rng.gen_range(0..4) {
                    0 => format!("{}", -old),
                    1 => format!("{:e}", old * 10f64.powi(rng.gen_range(-9..10))),
                    _ => pick(rng, NUMBERS).unwrap().to_string(),
                };
                (splice(text, span, &new), "number")
            }),
            5 => pick(rng, &strs)
                .copied()
                .map(|span| (splice(text, span, pick(rng, STRINGS).unwrap()), "string")),
            6 => pick(rng, &keys).copied().map(|span| {
                let new = if rng.gen_bool(0.3) {
                    format!("{}x", &text[span.0..span.1])
                } else {
                    pick(rng, KEYS).unwrap().to_string()
                };
                (splice(text, span, &new), "key")
            }),
            7 => {
                let mut ls = lines.clone();
                let k = rng.gen_range(0..=ls.len());
                ls.insert(k, pick(rng, LINES).unwrap());
                Some((join(ls), "insert line"))
            }
            8 => {
                let at = boundary(text, rng.gen_range(0..text.len()));
                Some((text[..at].to_string(), "truncate"))
            }
            9 => pick(rng, &arrays(text)).copied().map(|(s, e)| {
                let inner = &text[s + 1..e - 1];
                let items: Vec<&str> = inner.split(',').map(str::trim).collect();
                let new = match rng.gen_range(0..4) {
                    0 => "[]".to_string(),
                    1 => format!("[{}]", items[1..].join(", ")),
                    2 => format!("[{}, {}]", inner, items[items.len() - 1]),
                    _ => format!("[[{inner}]]"),
                };
                (splice(text, (s, e), &new), "array")
            }),
            10 => {
                let at = boundary(text, rng.gen_range(0..text.len()));
                let c = *pick(
                    rng,
                    &['[', ']', '{', '}', '=', '"', ',', '.', '#', '-', '\n'],
                )
                .unwrap();
                Some(if rng.gen_bool(0.5) {
                    let next = text[at..].chars().next().map_or(0, char::len_utf8);
                    (splice(text, (at, at + next), ""), "delete char")
                } else {
                    (splice(text, (at, at), &c.to_string()), "insert char")
                })
            }
            11 => text.find("vertices_m = ").and_then(|_| {
                let spans: Vec<usize> = text.match_indices("vertices_m = ").map(|m| m.0).collect();
                let s = *pick(rng, &spans)? + "vertices_m = ".len();
                let e = text[s..].find('\n').map_or(text.len(), |k| s + k);
                Some((splice(text, (s, e), pick(rng, POLYGONS)?), "polygon"))
            }),
            _ => None,
        };
        if let Some(o) = out {
            return o;
        }
    }
    (text.to_string(), "none")
}

/// One or two mutations of `text`.
fn mutate(text: &str, rng: &mut ChaCha8Rng) -> (String, Vec<&'static str>) {
    let mut t = text.to_string();
    let mut ops = vec![];
    for _ in 0..rng.gen_range(1..=2) {
        let (m, op) = mutate_once(&t, rng);
        t = m;
        ops.push(op);
    }
    (t, ops)
}

/// How a run ended.
struct Ended {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    timed_out: bool,
}

/// Runs toparm with `args` in `dir`, killed after `bound`.
fn run(args: &[&str], dir: &Path, bound: Duration) -> Ended {
    let (o, e) = (dir.join("stdout"), dir.join("stderr"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_toparm"))
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&o).unwrap())
        .stderr(std::fs::File::create(&e).unwrap())
        .spawn()
        .expect("run toparm");
    let t0 = Instant::now();
    let mut nap = Duration::from_millis(1);
    let (status, timed_out) = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break (Some(s), false);
        }
        if t0.elapsed() > bound {
            let _ = child.kill();
            let _ = child.wait();
            break (None, true);
        }
        std::thread::sleep(nap);
        nap = (nap * 2).min(Duration::from_millis(20));
    };
    let read = |p: &Path| String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into();
    Ended {
        code: status.and_then(|s| s.code()),
        stdout: read(&o),
        stderr: read(&e),
        timed_out,
    }
}

/// Every file under `dir` (recursively).
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![];
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(files(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

/// Whether a refusal names a field (`field `X``, serde's `field `X``) or a line (TOML's
/// `at line N`).
fn names_field_or_line(err: &str) -> bool {
    err.contains("field `")
        || err
            .match_indices("line ")
            .any(|(i, m)| err[i + m.len()..].starts_with(|c: char| c.is_ascii_digit()))
}

/// The outcome classes of docs/testing.md ("Fuzzing").
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
enum Outcome {
    /// Parsed and validated.
    Accepted,
    /// Refused by the TOML or serde layer (the message gives the line).
    RefusedSyntax,
    /// Refused by validation (the message gives the field and value).
    RefusedField,
    /// A model the validation accepts and MuJoCo refuses to load (`toparm mjcf` checks
    /// the MJCF it writes). Its message names the MJCF and MuJoCo's reason, not the model
    /// file nor a field: an open fault of `toparm mjcf` (docs/testing.md, "Fuzzing").
    RefusedByMujoco,
    /// Planned and replayed: every check passed (exit 0).
    PlannedPassed,
    /// Planned and replayed: a check or the plan failed, reported (exit 1).
    PlannedFailed,
}

/// One mutant's verdict: its outcome, or what is wrong with how toparm handled it.
type Verdict = Result<Outcome, String>;

/// Judges one model mutant: `toparm mjcf`.
fn model_mutant(file: &Path, work: &Path) -> Verdict {
    let out = work.join("out");
    let xml = out.join("arm.xml");
    let f = file.to_str().unwrap();
    let r = run(&["mjcf", f, "-o", xml.to_str().unwrap()], work, PARSE_BOUND);
    common_faults(&r)?;
    let written = files(&out);
    match r.code {
        Some(0) => {
            let text = std::fs::read_to_string(&xml).map_err(|e| format!("exit 0, {e}"))?;
            if !text.trim_end().ends_with("</mujoco>") || written.len() != 1 {
                return Err(format!("exit 0 but output {written:?} incomplete"));
            }
            Ok(Outcome::Accepted)
        }
        _ => {
            if !written.is_empty() {
                return Err(format!("refused, yet wrote {written:?}"));
            }
            if r.stderr.contains("MuJoCo warning while loading (refused)") {
                return Ok(Outcome::RefusedByMujoco);
            }
            refusal(&r.stderr, f)
        }
    }
}

/// A panic or a hang, in any run.
fn common_faults(r: &Ended) -> Result<(), String> {
    if r.timed_out {
        return Err("hang: killed at the time bound".into());
    }
    if r.code == Some(101) || r.stderr.contains("panicked") {
        return Err(format!("panic (exit {:?}): {}", r.code, r.stderr));
    }
    if r.code.is_none() {
        return Err(format!("killed by a signal: {}", r.stderr));
    }
    Ok(())
}

/// A refusal's message names the file and a field or line.
fn refusal(stderr: &str, file: &str) -> Verdict {
    if !stderr.contains(file) {
        return Err(format!("the error does not name the file: {stderr}"));
    }
    if !names_field_or_line(stderr) {
        return Err(format!("the error names no field or line: {stderr}"));
    }
    Ok(
        if stderr.contains("field `") && !stderr.contains("TOML parse error") {
            Outcome::RefusedField
        } else {
            Outcome::RefusedSyntax
        },
    )
}

/// An accepted scenario's polygons are convex and counter-clockwise, judged here on their
/// own: every other vertex strictly left of every edge.
fn convex_polygons(file: &Path) -> Result<(), String> {
    let v: toml::Value = toml::from_str(&std::fs::read_to_string(file).unwrap())
        .map_err(|e| format!("accepted, yet not TOML here: {e}"))?;
    let obstacles = v.get("obstacles").and_then(|o| o.as_array());
    for (i, o) in obstacles.into_iter().flatten().enumerate() {
        let Some(vs) = o.get("vertices_m").and_then(|v| v.as_array()) else {
            continue;
        };
        let p: Vec<[f64; 2]> = vs
            .iter()
            .map(|x| {
                let c = |k: usize| {
                    let y = x.get(k)?;
                    y.as_float().or(y.as_integer().map(|n| n as f64))
                };
                [c(0).unwrap_or(f64::NAN), c(1).unwrap_or(f64::NAN)]
            })
            .collect();
        let n = p.len();
        for a in 0..n {
            let b = (a + 1) % n;
            for (j, q) in p.iter().enumerate() {
                let e = [p[b][0] - p[a][0], p[b][1] - p[a][1]];
                let cross = e[0] * (q[1] - p[a][1]) - e[1] * (q[0] - p[a][0]);
                // NaN counts as not convex.
                if j != a && j != b && cross.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
                {
                    return Err(format!("accepted obstacles[{i}], not convex: {p:?}"));
                }
            }
        }
    }
    Ok(())
}

/// The suite's refusal of `--engines none`: the file itself parsed.
const SENTINEL: &str = "field `--engines` = none";

/// Judges one scenario mutant: `toparm suite --engines none` (parse and validate), and
/// where `plan`, a second run that plans and replays it in the reference engine.
fn scenario_mutant(file: &Path, work: &Path, plan: bool) -> Verdict {
    let out = work.join("out");
    let f = file.to_str().unwrap();
    let o = out.to_str().unwrap();
    let r = run(
        &["suite", f, "--engines", "none", "--out", o],
        work,
        PARSE_BOUND,
    );
    common_faults(&r)?;
    if r.code == Some(0) {
        return Err("exit 0 with --engines none".into());
    }
    let written = files(&out);
    if !written.is_empty() || out.exists() {
        return Err(format!("refused, yet wrote {written:?}"));
    }
    if !r.stderr.contains(SENTINEL) {
        return refusal(&r.stderr, f);
    }
    convex_polygons(file)?;
    if !plan {
        return Ok(Outcome::Accepted);
    }
    let r = run(
        &["suite", f, "--engines", "reference", "--out", o, "--json"],
        work,
        PLAN_BOUND,
    );
    common_faults(&r)?;
    // No temporary file left behind, and every JSON file whole.
    for p in files(&out) {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with('.') && name.contains(".tmp") {
            return Err(format!("temporary file left: {}", p.display()));
        }
        if name.ends_with(".json") {
            let t = std::fs::read_to_string(&p).unwrap_or_default();
            serde_json::from_str::<serde_json::Value>(&t)
                .map_err(|e| format!("{} is not whole JSON: {e}", p.display()))?;
        }
    }
    match r.code {
        Some(0) => Ok(Outcome::PlannedPassed),
        Some(1) => {
            // A failed check is reported in the JSON; any other failure by an error.
            if serde_json::from_str::<serde_json::Value>(&r.stdout).is_ok()
                || r.stderr.contains("error:")
            {
                Ok(Outcome::PlannedFailed)
            } else {
                Err(format!("exit 1 without a report or an error: {}", r.stderr))
            }
        }
        c => Err(format!("exit {c:?}: {}", r.stderr)),
    }
}

fn env_usize(key: &str, default: usize) -> usize {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The fuzzing run: `mutants` mutants from the seeds in turn, `planned` of the accepted
/// scenario mutants of plannable seeds also planned.
fn fuzz(mutants: usize, planned: usize, seed: u64) {
    let scratch = Scratch::new("fuzz");
    let base = scratch.join("");
    // The layout of the repository: models/ beside scenarios/, whose paths/, schedules/
    // and models/ the scenarios name.
    std::os::unix::fs::symlink(root().join("models"), base.join("models")).unwrap();
    let scen = base.join("scenarios");
    std::fs::create_dir_all(&scen).unwrap();
    for d in ["paths", "schedules", "models"] {
        std::os::unix::fs::symlink(root().join("scenarios").join(d), scen.join(d)).unwrap();
    }
    std::fs::create_dir_all(base.join("arms")).unwrap();
    let texts: Vec<String> = SEEDS
        .iter()
        .map(|(p, _)| std::fs::read_to_string(root().join(p)).unwrap())
        .collect();
    // Every mutant, made up front in one seeded sequence: the same on every run.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut jobs = vec![];
    let mut to_plan = 0;
    for k in 0..mutants {
        let s = k % SEEDS.len();
        let (text, ops) = if k < SEEDS.len() {
            // The seeds themselves first: each must be accepted.
            (texts[s].clone(), vec!["seed"])
        } else {
            mutate(&texts[s], &mut rng)
        };
        let plan = matches!(SEEDS[s].1, Kind::Scenario { plannable: true })
            && k >= SEEDS.len()
            && to_plan < planned
            && rng.gen_bool(0.5);
        to_plan += plan as usize;
        jobs.push((k, s, text, ops, plan));
    }
    let next = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism().map_or(2, |n| n.get());
    let t0 = Instant::now();
    let mut results: Vec<(usize, Verdict, bool)> = std::thread::scope(|t| {
        let hs: Vec<_> = (0..workers)
            .map(|_| {
                t.spawn(|| {
                    let mut out = vec![];
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some((k, s, text, _, plan)) = jobs.get(i) else {
                            break out;
                        };
                        let work = base.join(format!("work{k}"));
                        std::fs::create_dir_all(&work).unwrap();
                        let v = match SEEDS[*s].1 {
                            Kind::Model => {
                                let f = base.join(format!("arms/m{k}.toml"));
                                std::fs::write(&f, text).unwrap();
                                model_mutant(&f, &work)
                            }
                            Kind::Scenario { .. } => {
                                let f = scen.join(format!("m{k}.toml"));
                                std::fs::write(&f, text).unwrap();
                                scenario_mutant(&f, &work, *plan)
                            }
                        };
                        let _ = std::fs::remove_dir_all(&work);
                        out.push((*k, v, *plan));
                    }
                })
            })
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    results.sort_by_key(|r| r.0);
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    let mut faults = vec![];
    for (k, v, plan) in &results {
        let (s, text, ops) = (jobs[*k].1, &jobs[*k].2, &jobs[*k].3);
        let seed_name = SEEDS[s].0;
        match v {
            Ok(o) => {
                *counts.entry(format!("{o:?}")).or_default() += 1;
                if ops == &["seed"] && *o != Outcome::Accepted {
                    faults.push(format!("seed {seed_name} not accepted: {o:?}"));
                }
            }
            Err(e) => {
                *counts.entry("fault".into()).or_default() += 1;
                faults.push(format!(
                    "mutant {k} of {seed_name} ({}{}): {e}\n--- mutant ---\n{text}",
                    ops.join(", "),
                    if *plan { ", planned" } else { "" }
                ));
            }
        }
    }
    let models = results
        .iter()
        .filter(|r| SEEDS[jobs[r.0].1].1 == Kind::Model)
        .count();
    eprintln!(
        "fuzz: {} mutants ({models} of models, {} of scenarios, {to_plan} planned), seed \
         {seed}, {workers} workers, {:.1} s: {counts:?}",
        results.len(),
        results.len() - models,
        t0.elapsed().as_secs_f64()
    );
    assert!(
        faults.is_empty(),
        "{} of {} mutants mishandled:\n{}",
        faults.len(),
        results.len(),
        faults.join("\n\n")
    );
}

#[test]
fn mutants_of_models_and_scenarios_never_panic_hang_or_leave_partial_output() {
    fuzz(
        env_usize("TOPARM_FUZZ_MUTANTS", 1200),
        env_usize("TOPARM_FUZZ_PLANNED", 4),
        env_usize("TOPARM_FUZZ_SEED", 24) as u64,
    );
}

/// The larger run of docs/testing.md: `cargo test --release --test fuzz -- --ignored`.
#[test]
#[ignore = "about 20000 mutants: minutes"]
fn twenty_thousand_mutants() {
    fuzz(
        env_usize("TOPARM_FUZZ_MUTANTS", 20000),
        env_usize("TOPARM_FUZZ_PLANNED", 40),
        env_usize("TOPARM_FUZZ_SEED", 2024) as u64,
    );
}
