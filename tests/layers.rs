//! The layering of `src/`: each top-level module imports only the modules listed before
//! it in `src/lib.rs` (core maths at the bottom, the CLI at the top), so the data flow
//! scenario -> plan -> engines -> checks -> records has no import cycle. Inside `plan`,
//! the method families are layers too: each imports only its own family and those listed
//! before it in [`PLAN_LAYERS`].

use std::path::Path;

/// The layers, bottom up (`error` sits beside `base`: it imports nothing).
const LAYERS: &[&str] = &[
    "error", "base", "nlp", "plan", "sim", "check", "scenario", "pipeline", "output", "cli",
];

/// The planning layer's families, bottom up; `global`, `point` and `outcome` (files
/// directly in `src/plan/`) compose them on top.
const PLAN_LAYERS: &[&str] = &[
    "common", "path", "search", "indirect", "direct", "global", "point", "outcome",
];

fn plan_layer(module: &str) -> Option<usize> {
    PLAN_LAYERS.iter().position(|l| *l == module)
}

fn layer(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| *l == module)
}

/// Every `crate::MODULE` a file names.
fn imports(text: &str) -> Vec<String> {
    names_after(text, "crate::")
}

/// Every name that follows `prefix` in `text`.
fn names_after(text: &str, prefix: &str) -> Vec<String> {
    let mut out = vec![];
    let mut rest = text;
    while let Some(i) = rest.find(prefix) {
        rest = &rest[i + prefix.len()..];
        let m: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        out.push(m);
    }
    out
}

fn visit(dir: &Path, files: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            visit(&p, files);
        } else if p.extension().is_some_and(|x| x == "rs") {
            files.push(p);
        }
    }
}

#[test]
fn every_module_imports_only_the_layers_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = vec![];
    visit(&src, &mut files);
    let mut bad = vec![];
    let mut seen = 0;
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        let Some(mine) = layer(&top) else { continue };
        seen += 1;
        for m in imports(&std::fs::read_to_string(f).unwrap()) {
            match layer(&m) {
                Some(l) if l > mine => bad.push(format!("{}: imports crate::{m}", rel.display())),
                _ => {}
            }
        }
    }
    assert!(seen > 40, "only {seen} files found under src/");
    assert!(
        bad.is_empty(),
        "imports that point up:\n  {}",
        bad.join("\n  ")
    );
}

#[test]
fn the_check_sees_an_import_that_points_up() {
    // The rule itself can fail: a planner naming the pipeline is caught.
    let text = "use crate::base::model::Chain;\nuse crate::pipeline::Run;";
    let up: Vec<String> = imports(text)
        .into_iter()
        .filter(|m| layer(m) > layer("plan"))
        .collect();
    assert_eq!(up, vec!["pipeline".to_string()]);
}

/// The family of a file under `src/plan/` (its folder, or the file's own name for the
/// composition on top); `None` for `plan/mod.rs`.
fn family(rel: &Path) -> Option<String> {
    let parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    match parts.as_slice() {
        [_, file] if file == "mod.rs" => None,
        [_, file] => Some(file.trim_end_matches(".rs").to_string()),
        [_, dir, ..] => Some(dir.clone()),
        _ => None,
    }
}

/// The imports of a file in family `mine` that point up or sideways to a later family:
/// `crate::plan::X` and, from the files on top, `super::X`; `super::super` is refused
/// (it would name a family without saying which).
fn plan_violations(mine: &str, nested: bool, text: &str) -> Vec<String> {
    let own = plan_layer(mine).expect("a known family");
    let mut named = names_after(text, "crate::plan::");
    if !nested {
        named.extend(names_after(text, "super::"));
    }
    let mut bad: Vec<String> = named
        .into_iter()
        .filter(|m| plan_layer(m).is_some_and(|l| l > own))
        .map(|m| format!("imports plan::{m}"))
        .collect();
    if text.contains("super::super") {
        bad.push("names super::super".into());
    }
    bad
}

#[test]
fn every_planning_family_imports_only_itself_and_the_families_below() {
    let plan = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/plan");
    let mut files = vec![];
    visit(&plan, &mut files);
    let mut bad = vec![];
    let mut seen = std::collections::BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(plan.parent().unwrap()).unwrap();
        let Some(mine) = family(rel) else { continue };
        let Some(_) = plan_layer(&mine) else {
            bad.push(format!("{}: in no family of PLAN_LAYERS", rel.display()));
            continue;
        };
        seen.insert(mine.clone());
        let nested = rel.components().count() > 2;
        for v in plan_violations(&mine, nested, &std::fs::read_to_string(f).unwrap()) {
            bad.push(format!("{}: {v}", rel.display()));
        }
    }
    assert_eq!(seen.len(), PLAN_LAYERS.len(), "families found: {seen:?}");
    assert!(
        bad.is_empty(),
        "imports that point up inside plan/:\n  {}",
        bad.join("\n  ")
    );
}

#[test]
fn the_family_check_sees_the_cycle_that_was() {
    // The cycle this order broke: the n-link certificate (indirect) named the hand-off
    // type (outcome) for its step, and the optimiser (direct) names the certificate.
    let adjoint = "pub const CERTIFY_DT: f64 = crate::plan::outcome::PREDICTION_DT;";
    assert_eq!(
        plan_violations("indirect", true, adjoint),
        vec!["imports plan::outcome".to_string()]
    );
    assert!(plan_violations("direct", true, "use crate::plan::indirect::adjoint;").is_empty());
    let top = "use super::direct::optimal; use super::outcome::Plan;";
    assert_eq!(
        plan_violations("global", false, top),
        vec!["imports plan::outcome".to_string()]
    );
}
