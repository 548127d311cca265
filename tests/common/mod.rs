//! Helpers shared by the integration tests. Each test crate uses part of them.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use toparm::base::model::ArmSpec;

/// The arm model `models/NAME` of the repository.
pub fn model(name: &str) -> ArmSpec {
    ArmSpec::from_file(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join(name),
    )
    .unwrap()
}

/// The scenario `scenarios/NAME.toml` of the repository.
pub fn scenario(name: &str) -> toparm::scenario::Scenario {
    toparm::scenario::Scenario::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.toml")),
    )
    .unwrap()
}

/// A fresh, empty folder under the system temp dir, unique to this process, `name` and
/// call; it is removed with everything in it when the value is dropped, so no test can
/// pass on an earlier run's leftovers.
pub struct Scratch(PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("toparm-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        Scratch(dir)
    }

    /// `name` inside the folder.
    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

// Closed-form planar geometry, written independently of toparm's own
// (src/base/geometry.rs), to judge every engine's clearance against.

/// Distance from point p to segment ab (m).
pub fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    (a[0] + t * dx - p[0]).hypot(a[1] + t * dy - p[1])
}

fn segments_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let cross = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| {
        (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])
    };
    cross(a, b, c) * cross(a, b, d) < 0.0 && cross(c, d, a) * cross(c, d, b) < 0.0
}

/// Distance between segments ab and cd (m); 0 where they cross.
pub fn segment_segment(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> f64 {
    if segments_cross(a, b, c, d) {
        return 0.0;
    }
    point_segment(a, c, d)
        .min(point_segment(b, c, d))
        .min(point_segment(c, a, b))
        .min(point_segment(d, a, b))
}

/// Signed distance between the arm's link capsules at `q` and a circle (m).
pub fn capsules_to_circle(spec: &ArmSpec, q: &[f64], center: [f64; 2], radius: f64) -> f64 {
    let p = spec.any_chain().unwrap().joint_positions(q);
    (0..spec.dof())
        .map(|i| point_segment(center, p[i], p[i + 1]) - spec.links[i].radius_m - radius)
        .fold(f64::INFINITY, f64::min)
}

/// Distance between the arm's link capsules at `q` and a convex polygon the links'
/// axes stay outside of (m): the nearest edge minus the capsule radius.
pub fn capsules_to_polygon(spec: &ArmSpec, q: &[f64], v: &[[f64; 2]]) -> f64 {
    let p = spec.any_chain().unwrap().joint_positions(q);
    let mut best = f64::INFINITY;
    for i in 0..spec.dof() {
        for k in 0..v.len() {
            let d = segment_segment(p[i], p[i + 1], v[k], v[(k + 1) % v.len()]);
            best = best.min(d - spec.links[i].radius_m);
        }
    }
    best
}
