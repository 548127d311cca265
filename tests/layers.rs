//! The layering of `src/`: each top-level module imports only the modules listed before
//! it in `src/lib.rs` (core maths at the bottom, the CLI at the top), so the data flow
//! scenario -> plan -> engines -> checks -> records has no import cycle.

use std::path::Path;

/// The layers, bottom up (`error` sits beside `base`: it imports nothing).
const LAYERS: &[&str] = &[
    "error", "base", "nlp", "plan", "sim", "check", "scenario", "pipeline", "output", "cli",
];

fn layer(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| *l == module)
}

/// Every `crate::MODULE` a file names.
fn imports(text: &str) -> Vec<String> {
    let mut out = vec![];
    let mut rest = text;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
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
