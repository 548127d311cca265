//! The global search (issue 7): the grid's collision guarantee, the obstacle shadows,
//! the ordering of the lower bounds inside the search, and its failures. The claims
//! against the free optimum and both engines' clearance are the `global_*` scenarios.

use toparm::base::geometry::{arm_clearance, Obstacle};
use toparm::base::model::{ArmSpec, Chain};
use toparm::error::Result;
use toparm::plan::common::{Setting, State};
use toparm::plan::global::{plan, GlobalOptions, GlobalPlan, Verdict};
use toparm::plan::search::edges::{clearance_lipschitz, segment_keeps_margin};
use toparm::plan::search::grid::{obstacle_shadow, walled_off, Grid, GridOptions, DIRS};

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

/// The link-obstacle clearance every plan here keeps (m).
const MARGIN: f64 = 0.01;

/// The global plan on the paper's arm from rest at (0, 0) to rest at `goal` among `obs`,
/// keeping [`MARGIN`].
fn plan_among(obs: &[Obstacle], goal: [f64; 2], opts: &GlobalOptions) -> Result<GlobalPlan> {
    let (chain, radii) = arm();
    let setting = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: obs,
        margin: MARGIN,
        start: State::rest([0.0, 0.0]),
    };
    plan(&setting.to(State::rest(goal)), opts, &|_| {})
}

/// The paper's arm among `obs` from rest at (0, 0), keeping `margin` (m).
fn at_rest<'a>(
    chain: &'a Chain<2>,
    radii: &'a [f64],
    obs: &'a [Obstacle],
    margin: f64,
) -> Setting<'a, 2> {
    Setting {
        chain,
        radii,
        obstacles: obs,
        margin,
        start: State::rest([0.0, 0.0]),
    }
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
        &at_rest(&chain, &radii, &obs, margin),
        &GridOptions {
            bounds: [[-1.0, 2.0], [-3.0, 3.0]],
            spacing: [0.25, 0.25],
            turn_limit_deg: 45.0,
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
    let opts = GlobalOptions {
        control_points: [5, 6],
        ..Default::default()
    };
    let p = plan_among(&[disc(0.44, 0.25, 0.04)], [0.979, 0.0], &opts).unwrap();
    assert!(p.candidates.len() >= 2);
    let mut ordered = 0;
    for c in &p.candidates {
        assert!(c.grid_path.t1 <= c.grid_path.t2, "{:?}", c.grid_path);
        let b = c.bounds;
        if b.iter().all(|v| v.is_finite()) {
            assert!(b[0] <= b[1] && b[1] <= b[2] && b[2] <= b[3], "{b:?}");
            ordered += 1;
        }
        match c.verdict {
            Verdict::BoundedT3 => assert!(b[2] > p.upper_bound, "{b:?} vs {}", p.upper_bound),
            Verdict::BoundedT4 => assert!(b[3] > p.upper_bound, "{b:?} vs {}", p.upper_bound),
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
    let opts = GlobalOptions {
        spacing: [0.5, 0.5],
        grid_halvings: 0,
        refine: None,
        ..Default::default()
    };
    let e = plan_among(&obs, [0.979, 0.0], &opts).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("no collision-free path at this resolution"),
        "{m}"
    );
    // Allowed one halving, the planner gets through at 0.25 rad itself.
    let g = plan_among(
        &obs,
        [0.979, 0.0],
        &GlobalOptions {
            grid_halvings: 1,
            ..opts.clone()
        },
    )
    .unwrap();
    assert_eq!(
        (g.spacing, g.coarser_spacings.clone()),
        ([0.25, 0.25], vec![[0.5, 0.5]])
    );
    // A path exists (global_gap passes at 0.25 rad): the cell proof must never claim
    // otherwise, at any of its cell sizes.
    assert_eq!(
        walled_off(
            &at_rest(&chain, &radii, &obs, 0.01),
            chain.position_limits,
            &[[0.979, 0.0]]
        ),
        None
    );
}

/// A goal the arm cannot take without touching an obstacle: an error naming the goal
/// and the obstacle, before any search.
#[test]
fn a_goal_inside_an_obstacle_is_an_error() {
    let obs = vec![disc(2.0, 2.0, 0.1), disc(0.36, 0.54, 0.05)];
    let opts = GlobalOptions {
        ..Default::default()
    };
    let m = plan_among(&obs, [0.979, 0.0], &opts)
        .unwrap_err()
        .to_string();
    assert!(m.contains("goal") && m.contains("obstacles[1]"), "{m}");
}

/// The obstacles of scenarios/global_one_winding.toml: a post at 0.47 m and two pins
/// 9 - 10 cm from the shoulder.
fn one_winding_layout() -> Vec<Obstacle> {
    vec![
        disc(0.44, 0.17, 0.015),
        disc(0.07, -0.07, 0.015),
        disc(0.0, 0.09, 0.01),
    ]
}

/// scenarios/global_one_winding.toml walls off the psi_b = 0 winding and leaves -2 pi
/// free, proved rather than sampled:
/// - the lines phi = -0.25 and phi = 1.05 rad are blocked for every psi (link 1 alone is
///   within the margin of a pin there);
/// - between them, a piecewise-linear wall psi = g(phi) through the post's obstacle is
///   blocked everywhere: each vertex p_i has clearance c_i < margin, so the ball of
///   radius (margin - c_i) / L around it is blocked (L the clearance's Lipschitz
///   constant), and consecutive balls overlap;
/// - the start (0, 0) lies below the wall and the goal (0.76, 0) above it, so every
///   motion between them crosses the wall or a blocked line;
/// - a chain of certified grid edges (0.05 rad) joins the start to (0.76, -2 pi).
#[test]
fn one_winding_layout_walls_off_psi_zero_only() {
    let (chain, radii) = arm();
    let obs = one_winding_layout();
    let margin = MARGIN;
    let lip = clearance_lipschitz(&chain);
    let cl = |q: [f64; 2]| clearance(&chain, &radii, &obs, q);
    let link = |k: usize, q: [f64; 2]| {
        arm_clearance(&chain.joint_positions(&q)[k..k + 2], &radii[k..k + 1], &obs).unwrap()
    };
    let (phi_l, phi_r) = (-0.25, 1.05);
    for phi in [phi_l, phi_r] {
        let c = link(0, [phi, 0.0]);
        assert!(c < margin, "link 1 at phi {phi}: {c} m");
    }
    // The wall's vertices: at each phi, the psi in [-pi, pi] where link 2 comes nearest
    // an obstacle (sampled every 1e-3 rad; any psi would do if its ball is big enough).
    let n = 260;
    let wall: Vec<[f64; 2]> = (0..=n)
        .map(|i| {
            let phi = phi_l + (phi_r - phi_l) * i as f64 / n as f64;
            let psi = (0..=6284)
                .map(|k| -std::f64::consts::PI + k as f64 * 1e-3)
                .min_by(|a, b| link(1, [phi, *a]).total_cmp(&link(1, [phi, *b])))
                .unwrap();
            [phi, psi]
        })
        .collect();
    let radius = |p: [f64; 2]| (margin - cl(p)) / lip;
    let mut thinnest = f64::INFINITY;
    for w in wall.windows(2) {
        let (ra, rb) = (radius(w[0]), radius(w[1]));
        let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        assert!(
            ra > 0.0 && rb > 0.0 && d < ra + rb,
            "gap at {w:?}: {d} vs {ra} + {rb}"
        );
        thinnest = thinnest.min(ra + rb - d);
    }
    let g = |phi: f64| {
        let w = wall
            .windows(2)
            .find(|w| w[0][0] <= phi && phi <= w[1][0])
            .unwrap();
        let t = (phi - w[0][0]) / (w[1][0] - w[0][0]);
        w[0][1] + t * (w[1][1] - w[0][1])
    };
    assert!(
        g(0.0) > 0.0 && g(0.76) < 0.0,
        "g(0) {}, g(0.76) {}",
        g(0.0),
        g(0.76)
    );
    println!(
        "wall: g(0) = {:.3}, g(0.76) = {:.3} rad, balls overlap by >= {thinnest:.2e} rad",
        g(0.0),
        g(0.76)
    );

    // -2 pi is reachable: breadth first over certified edges, then a certified segment.
    let grid = Grid::new(
        &at_rest(&chain, &radii, &obs, margin),
        &GridOptions {
            bounds: [[-4.0, 4.0], [-7.0, 7.0]],
            spacing: [0.05, 0.05],
            turn_limit_deg: 180.0,
        },
    );
    let start = grid.nearest([0.0, 0.0]).unwrap();
    assert_eq!(grid.point(start), [0.0, 0.0]);
    let mut seen = vec![false; grid.count()];
    let mut queue = std::collections::VecDeque::from([start]);
    seen[start] = true;
    while let Some(i) = queue.pop_front() {
        for k in 0..8 {
            if let Some(j) = grid.neighbour(i, k) {
                if grid.edge_free[8 * i + k] && !seen[j] {
                    seen[j] = true;
                    queue.push_back(j);
                }
            }
        }
    }
    let goal = [0.76, -std::f64::consts::TAU];
    let joins = |q: [f64; 2]| {
        (0..grid.count()).any(|i| {
            let p = grid.point(i);
            seen[i]
                && (p[0] - q[0]).hypot(p[1] - q[1]) < 0.1
                && segment_keeps_margin(p, q, [cl(p), cl(q)], margin, lip, cl)
        })
    };
    assert!(joins(goal), "no certified route to (0.76, -2 pi)");
    // Consistent with the wall: the grid reaches nothing at the psi = 0 goal.
    assert!(!joins([0.76, 0.0]));

    // The planner's own proof (cells of 0.0125 rad within the joint limits) agrees: it
    // walls off psi_b = 0, not -2 pi, and the planner says so.
    let limits = chain.position_limits;
    let here = at_rest(&chain, &radii, &obs, margin);
    let wall = |g: [f64; 2]| walled_off(&here, limits, &[g]);
    assert_eq!(wall([0.76, 0.0]), Some(0.0125));
    assert_eq!(wall(goal), None);
    let opts = GlobalOptions {
        ..Default::default()
    };
    let m = plan_among(&obs, [0.76, 0.0], &opts)
        .unwrap_err()
        .to_string();
    assert!(m.contains("no collision-free path exists"), "{m}");
}

/// The 3-link arm's 3-D grid (plan::lattice): every edge of its fastest path among the
/// discs of scenarios/arm3_global_discs.toml keeps the margin when sampled 100x finer
/// than the search's own samples (whose gaps the Lipschitz bound covers), and the
/// Lipschitz bound itself holds on random pairs of poses.
#[test]
fn the_3d_grid_path_keeps_the_margin_between_its_samples() {
    use toparm::plan::search::lattice::{search, LatticeOptions};
    let spec = ArmSpec::from_file(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/planar3.toml"),
    )
    .unwrap();
    let chain = spec.chain::<3>().unwrap();
    let radii = spec.radii();
    let obs = [disc(0.85, -0.12, 0.05), disc(0.29, 0.70, 0.08)];
    let clear = |q: [f64; 3]| arm_clearance(&chain.joint_positions(&q), &radii, &obs).unwrap();
    let opts = LatticeOptions {
        bounds: chain.position_limits,
        spacing: [0.25; 3],
        turn_limit_deg: 45.0,
    };
    let setting = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: &obs,
        margin: 0.01,
        start: State::rest([0.0; 3]),
    };
    let p = search(&setting.to(State::rest([1.4, -1.0, 0.5])), &opts).unwrap();
    let pts = p.points_of::<3>();
    let mut least = f64::INFINITY;
    for w in pts.windows(2) {
        for s in 0..=5000 {
            let t = s as f64 / 5000.0;
            least = least.min(clear(std::array::from_fn(|i| {
                w[0][i] + t * (w[1][i] - w[0][i])
            })));
        }
    }
    eprintln!("least clearance along the 3-D grid path {least:.4} m");
    assert!(least >= 0.01, "{least}");
    // |c(a) - c(b)| <= L |a - b| on random pose pairs (xorshift, fixed seed).
    let lip = clearance_lipschitz(&chain);
    let mut x = 0x9e3779b97f4a7c15u64;
    let mut rnd = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
    };
    for _ in 0..2000 {
        let a: [f64; 3] = std::array::from_fn(|_| rnd());
        let b: [f64; 3] = std::array::from_fn(|i| a[i] + 0.05 * rnd());
        let d = (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
        assert!((clear(a) - clear(b)).abs() <= lip * d + 1e-12);
    }
}

/// A winding that no grid path reaches may hold the optimum: on this seeded layout
/// (scripts/independent_layouts.py, seed 2026, `random_02`) the grid at 0.25 rad finds
/// paths only to psi_b = 0 and +2 pi, while the fastest motion ends at psi_b = -2 pi. The
/// independent multi-start (scripts/casadi_global.py, 120 intervals) finds 0.9171653 s
/// there; toparm planned 1.2430095 s at psi_b = 0 until the free optimum of every winding
/// not proved walled off seeded the refinement (docs/reports/2026-12-21-independent-optimum.md).
#[test]
fn the_refinement_finds_the_optimum_in_a_winding_the_grid_misses() {
    let obs = [
        disc(0.090613, 0.528704, 0.041198),
        disc(-0.252699, 0.567787, 0.034221),
    ];
    let opts = GlobalOptions {
        same_pose: true,
        ..GlobalOptions::default()
    };
    let g = plan_among(&obs, [1.602833, 0.0], &opts).unwrap();
    let o = match &g.refined {
        Some(Ok(o)) => o,
        other => panic!(
            "no refined plan: {:?}",
            other.as_ref().map(|r| r.as_ref().err())
        ),
    };
    assert!(
        (o.goal.q[1] + std::f64::consts::TAU).abs() < 1e-12,
        "ends at psi_b = {}",
        o.goal.q[1]
    );
    // The independent optimum, which lies above the exact one by its mesh's error
    // (2e-6 to 6e-5 of T on these layouts), plus 5e-5 of T.
    assert!(
        o.report.t_final < 0.9171653 * (1.0 + 5e-5),
        "T = {} s",
        o.report.t_final
    );
}

/// A seed whose goal winding's free optimum (a lower bound on every motion to it) lies
/// beyond the coarse solves worth refining is not solved; the plan is still the fastest
/// winding's certified extremal. Without obstacles to phi_b = pi: psi_b = -2 pi takes
/// 1.251965 s, psi_b = 0 at least 1.512849 s, 21 % more than the 0.5 % refined.
#[test]
fn a_seed_whose_winding_cannot_win_is_not_solved() {
    let opts = GlobalOptions {
        same_pose: true,
        ..GlobalOptions::default()
    };
    let g = plan_among(&[], [std::f64::consts::PI, 0.0], &opts).unwrap();
    let Some(Ok(o)) = &g.refined else {
        panic!("no refined plan")
    };
    let fastest = g
        .free_optima
        .iter()
        .map(|e| e.t_final)
        .fold(f64::INFINITY, f64::min);
    // The exact plan is the extremal itself (re-solved from the direct switch times:
    // equal to 1e-15 on the suite).
    assert!(
        (o.report.t_final - fastest).abs() <= 1e-9 * fastest,
        "T = {} s, the fastest free optimum {fastest} s",
        o.report.t_final
    );
    let seed = |psi: &str| {
        o.report
            .seeds
            .iter()
            .find(|s| s.label.starts_with("free optimum") && s.label.contains(psi))
            .unwrap_or_else(|| panic!("no free-optimum seed to {psi}: {:?}", o.report.seeds))
    };
    let far = seed("psi_b = 0,");
    assert!(
        far.coarse_t.is_none()
            && far
                .error
                .as_deref()
                .is_some_and(|e| e.starts_with("not solved")),
        "{far:?}"
    );
    let near = seed("psi_b = -2pi");
    assert!(near.coarse_t.is_some(), "{near:?}");
}

/// A candidate whose goal winding's free optimum (a lower bound on its local optimum)
/// lies beyond the drop ratio of the best first local optimum is not optimised, and the
/// plan is still the optimum. The seeded layout random_04 of
/// scripts/independent_layouts.py (seed 2026): psi_b = 0 takes at least 1.2917 s, the
/// best candidate at psi_b = -2 pi 0.9604 s; the independent multi-start
/// (docs/reports/2026-12-21-independent-optimum.md) finds 0.9533716 s, toparm's exact
/// extremal lies below it by that solve's mesh error (1.8e-6).
#[test]
fn a_candidate_whose_winding_cannot_win_is_not_optimised() {
    let obs = [
        disc(-0.045858, 0.539016, 0.02654),
        Obstacle::Polygon {
            vertices_m: vec![
                [0.234132, -0.552169],
                [0.257074, -0.531909],
                [0.236814, -0.508968],
                [0.213873, -0.529227],
            ],
        },
    ];
    let opts = GlobalOptions {
        same_pose: true,
        ..GlobalOptions::default()
    };
    let g = plan_among(&obs, [1.868455, 0.0], &opts).unwrap();
    let best_first = g
        .candidates
        .iter()
        .filter_map(|c| c.optimised.as_ref())
        .map(|o| o.stages[0].1)
        .fold(f64::INFINITY, f64::min);
    let mut beyond = 0;
    for c in &g.candidates {
        if let Verdict::Beyond(b) = c.verdict {
            let free = g
                .free_optima
                .iter()
                .find(|e| e.goal.q == c.goal)
                .expect("a bound is a free optimum");
            assert_eq!(b, free.t_final);
            assert!(b * 0.95 > 1.1 * best_first, "{b} vs {best_first}");
            assert!(c.optimised.is_none());
            beyond += 1;
        }
    }
    assert!(
        beyond > 0,
        "{:?}",
        g.candidates.iter().map(|c| &c.verdict).collect::<Vec<_>>()
    );
    let Some(Ok(o)) = &g.refined else {
        panic!("no refined plan")
    };
    let t = o.report.t_final;
    assert!(t < 0.9533716 && t > 0.9533716 * (1.0 - 5e-5), "T = {t} s");
}
