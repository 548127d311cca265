//! The global search (issue 7): the grid's collision guarantee, the obstacle shadows,
//! the ordering of the lower bounds inside the search, and its failures. The claims
//! against the free optimum and both engines' clearance are the `global_*` scenarios.

use toparm::geometry::{arm_clearance, Obstacle};
use toparm::model::{ArmSpec, Chain};
use toparm::plan::global::{plan, GlobalOptions, World};
use toparm::plan::grid::{obstacle_shadow, Grid, GridOptions, DIRS};

fn arm() -> (Chain<2>, Vec<f64>) {
    let spec = ArmSpec::geering();
    let radii = spec.radii();
    (spec.chain::<2>().unwrap(), radii)
}

fn disc(x: f64, y: f64, r: f64) -> Obstacle {
    Obstacle::Circle {
        center_m: [x, y],
        radius_m: r,
    }
}

/// The two discs of scenarios/global_gap.toml.
fn gap_layout() -> Vec<Obstacle> {
    vec![disc(0.44, 0.25, 0.04), disc(0.159, 0.469, 0.043)]
}

fn clearance(chain: &Chain<2>, radii: &[f64], obs: &[Obstacle], q: [f64; 2]) -> f64 {
    arm_clearance(&chain.joint_positions(&q), radii, obs).unwrap()
}

/// Every edge the grid calls free keeps the margin everywhere along it, not only at the
/// samples it checked (the Lipschitz bound covers the gaps): checked at 400 points per
/// edge. Nodes it calls blocked are within the margin.
#[test]
fn free_edges_keep_the_margin() {
    let (chain, radii) = arm();
    let obs = gap_layout();
    let margin = 0.01;
    let g = Grid::new(
        &chain,
        &radii,
        &obs,
        [0.0, 0.0],
        &GridOptions {
            bounds: [[-1.0, 2.0], [-3.0, 3.0]],
            spacing: [0.25, 0.25],
            turn_limit_deg: 45.0,
            margin,
        },
    );
    let (mut free, mut blocked) = (0, 0);
    let mut worst = f64::INFINITY;
    for i in 0..g.count() {
        let c = clearance(&chain, &radii, &obs, g.point(i));
        assert_eq!(g.clearance[i], c);
        for k in 0..8 {
            let Some(j) = g.neighbour(i, k) else { continue };
            if !g.edge_free[8 * i + k] {
                blocked += 1;
                continue;
            }
            free += 1;
            let (a, b) = (g.point(i), g.point(j));
            for s in 0..=400 {
                let t = s as f64 / 400.0;
                let q = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                worst = worst.min(clearance(&chain, &radii, &obs, q));
            }
        }
    }
    assert!(
        free > 1000 && blocked > 50,
        "free {free}, blocked {blocked}"
    );
    assert!(worst >= margin, "a free edge comes within {worst} m");
    assert_eq!(DIRS.len(), 8);
}

/// The obstacle shadows (eq. 2.5): a tip position is in the shadow of its elbow branch
/// exactly when the arm reaching it on that branch meets an obstacle.
#[test]
fn shadows_are_the_configuration_obstacles_seen_from_the_tip() {
    let (chain, radii) = arm();
    let obs = gap_layout();
    let [l1, l2] = chain.length;
    for elbow in [1.0, -1.0] {
        let shadow = obstacle_shadow(&chain, &radii, &obs, elbow, 0.01);
        assert!(shadow.len() > 50, "elbow {elbow}: {} points", shadow.len());
        let ik = |p: [f64; 2]| {
            let r2 = p[0] * p[0] + p[1] * p[1];
            let c = ((r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
            let psi = elbow * c.acos();
            [
                p[1].atan2(p[0]) - (l2 * psi.sin()).atan2(l1 + l2 * psi.cos()),
                psi,
            ]
        };
        for p in &shadow {
            let q = ik(*p);
            let tip = *chain.joint_positions(&q).last().unwrap();
            assert!((tip[0] - p[0]).abs() < 1e-9 && (tip[1] - p[1]).abs() < 1e-9);
            assert!(clearance(&chain, &radii, &obs, q) < 0.0);
        }
        // Points on the same sampling lattice outside the shadow: clear.
        let set: std::collections::HashSet<(i64, i64)> = shadow
            .iter()
            .map(|p| ((p[0] / 0.01).round() as i64, (p[1] / 0.01).round() as i64))
            .collect();
        let mut outside = 0;
        for a in -65i64..=65 {
            for b in -65i64..=65 {
                let p = [a as f64 * 0.01, b as f64 * 0.01];
                let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
                if r <= (l1 - l2).abs() || r >= l1 + l2 || set.contains(&(a, b)) {
                    continue;
                }
                outside += 1;
                assert!(clearance(&chain, &radii, &obs, ik(p)) >= 0.0, "{p:?}");
            }
        }
        assert!(outside > 1000);
    }
}

/// Inside the search, on every candidate: the polyline's t1 <= t2, and the smoothed
/// path's t1 <= t2 <= t3 <= t4; a candidate bounded out by t3 or t4 has that bound above
/// the final upper bound, and the plan is never faster than the free optimum between
/// the same states (T = 1.0837 s, type 2', scenarios/global_around.toml).
#[test]
fn bounds_are_ordered_inside_the_search() {
    let (chain, radii) = arm();
    let obs = vec![disc(0.44, 0.25, 0.04)];
    let world = World {
        chain: &chain,
        radii: &radii,
        obstacles: &obs,
    };
    let opts = GlobalOptions {
        margin: 0.01,
        control_points: [5, 6],
        ..Default::default()
    };
    let p = plan(&world, [0.0, 0.0], [0.979, 0.0], &opts, &|_| {}).unwrap();
    assert!(p.candidates.len() >= 2);
    let mut ordered = 0;
    for c in &p.candidates {
        assert!(c.grid_path.t1 <= c.grid_path.t2, "{:?}", c.grid_path);
        let b = c.bounds;
        if b.iter().all(|v| v.is_finite()) {
            assert!(b[0] <= b[1] && b[1] <= b[2] && b[2] <= b[3], "{b:?}");
            ordered += 1;
        }
        match c.verdict.as_str() {
            "bounded_t3" => assert!(b[2] > p.upper_bound, "{b:?} vs {}", p.upper_bound),
            "bounded_t4" => assert!(b[3] > p.upper_bound, "{b:?} vs {}", p.upper_bound),
            _ => {}
        }
    }
    assert!(ordered >= 2);
    assert!(p.search.expanded > 0 && p.search.relaxed >= p.search.expanded);
    assert!(p.epsilon >= 0.0 && p.epsilon_from_sensitivity);
    // Never below the free optimum (1.083694 s, certified in tests/pmp.rs's terms).
    assert!(p.solution.t_final >= 1.0836, "T = {}", p.solution.t_final);
    // Clear of the disc by the margin along the whole path.
    let best = p.candidates[p.best].optimised.as_ref().unwrap();
    assert!(best.min_clearance >= 0.01);
}

/// A grid too coarse to pass the channel: a clear "no collision-free path" error, no plan.
#[test]
fn a_coarse_grid_reports_no_path() {
    let (chain, radii) = arm();
    let obs = gap_layout();
    let world = World {
        chain: &chain,
        radii: &radii,
        obstacles: &obs,
    };
    let opts = GlobalOptions {
        margin: 0.01,
        spacing: [0.5, 0.5],
        ..Default::default()
    };
    let e = plan(&world, [0.0, 0.0], [0.979, 0.0], &opts, &|_| {}).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("no collision-free path at this resolution"),
        "{m}"
    );
}

/// A goal the arm cannot take without touching an obstacle: an error naming the goal
/// and the obstacle, before any search.
#[test]
fn a_goal_inside_an_obstacle_is_an_error() {
    let (chain, radii) = arm();
    let obs = vec![disc(2.0, 2.0, 0.1), disc(0.36, 0.54, 0.05)];
    let world = World {
        chain: &chain,
        radii: &radii,
        obstacles: &obs,
    };
    let opts = GlobalOptions {
        margin: 0.01,
        ..Default::default()
    };
    let m = plan(&world, [0.0, 0.0], [0.979, 0.0], &opts, &|_| {})
        .unwrap_err()
        .to_string();
    assert!(m.contains("goal") && m.contains("obstacles[1]"), "{m}");
}

/// The evidence behind README's "only the other winding is free" gap: 3000 random layouts
/// of 1 - 4 discs (centres 0.25 - 0.85 m from the base, radii 0.02 - 0.12 m) and goals
/// (phi_b, 0), phi_b in [0.4, 3], with start and goal at least 1.5 cm clear. In none is
/// the psi_b = 0 goal unreachable while the -2 pi or +2 pi copy of it is reachable, on
/// grids of 0.1 and 0.05 rad (any node within 0.12 rad of the goal counts). Measured: 0
/// layouts. A measurement (about 2 minutes), not part of the default run:
/// `cargo test --release --test global -- --ignored`.
#[test]
#[ignore]
fn no_random_disc_layout_blocks_exactly_one_winding() {
    use rand::{Rng, SeedableRng};
    use rayon::prelude::*;
    let (chain, radii) = arm();
    let reach = |g: &Grid, s: usize| {
        let mut seen = vec![false; g.count()];
        let mut q = std::collections::VecDeque::from([s]);
        seen[s] = true;
        while let Some(i) = q.pop_front() {
            for k in 0..8 {
                if let Some(j) = g.neighbour(i, k) {
                    if g.edge_free[8 * i + k] && !seen[j] {
                        seen[j] = true;
                        q.push_back(j);
                    }
                }
            }
        }
        seen
    };
    let found: Vec<String> = (0..3000u64)
        .into_par_iter()
        .filter_map(|seed| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let n = rng.gen_range(1..=4);
            let phib: f64 = rng.gen_range(0.4..3.0);
            let obs: Vec<Obstacle> = (0..n)
                .map(|_| {
                    let r: f64 = rng.gen_range(0.25..0.85);
                    let a: f64 = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
                    disc(r * a.cos(), r * a.sin(), rng.gen_range(0.02..0.12))
                })
                .collect();
            if clearance(&chain, &radii, &obs, [phib, 0.0]) < 0.015
                || clearance(&chain, &radii, &obs, [0.0, 0.0]) < 0.015
            {
                return None;
            }
            let windings = |h: f64| -> Option<[bool; 3]> {
                let g = Grid::new(
                    &chain,
                    &radii,
                    &obs,
                    [0.0, 0.0],
                    &GridOptions {
                        bounds: [[-4.0, 4.0], [-7.0, 7.0]],
                        spacing: [h, h],
                        turn_limit_deg: 180.0,
                        margin: 0.01,
                    },
                );
                let r = reach(&g, g.nearest([0.0, 0.0])?);
                let near = |q: [f64; 2]| {
                    (0..g.count()).any(|i| {
                        let p = g.point(i);
                        r[i] && ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() <= 0.12
                    })
                };
                let t = std::f64::consts::TAU;
                Some([near([phib, 0.0]), near([phib, -t]), near([phib, t])])
            };
            for h in [0.1, 0.05] {
                let [zero, minus, plus] = windings(h)?;
                if zero || !(minus || plus) {
                    return None;
                }
            }
            Some(format!("seed {seed}: phi_b {phib}, {obs:?}"))
        })
        .collect();
    assert!(
        found.is_empty(),
        "a layout that blocks one winding only: {found:#?}"
    );
}
