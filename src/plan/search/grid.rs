//! The global search's graph (the paper's sections 2.1 - 2.5) for a planar 2-joint arm:
//! a uniform grid over a box of joint space, nodes augmented with the arrival
//! direction, edges to the 3^n - 1 = 8 neighbours with sharp turns pruned, the
//! configuration-space obstacles CO(b) (eq. 2.4) from the link capsules, and a branch
//! and bound search over grid paths, shortest first, with the lower-bound tests t1
//! (eq. 2.6) and t2 (eq. 2.7), cheapest first, against an upper bound, and the tube rule.
//!
//! Costs are on the grid path as a polyline: an edge's t2 is the integral of
//! ds / v_max along the straight segment, v_max the velocity limit of a straight path
//! in that direction (Simpson's rule on the two ends and the midpoint); its t1 is its
//! length over V_max, the largest of those speeds over the whole grid. So t1 <= t2 on
//! every edge, prefix and path. The cost-to-go of t2 (backward Dijkstra, turns
//! ignored) and the straight distance to the goal over V_max are lower bounds on every
//! completion, so pruning a prefix whose bound exceeds the upper bound loses no grid
//! path below it.

use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::Chain;
use crate::plan::common::Setting;
use crate::plan::path::coeffs;
use crate::plan::search::edges::{clearance_lipschitz, segment_keeps_margin, Entry};
use serde::Serialize;
use std::collections::BinaryHeap;

/// The 8 directions in grid steps, counter-clockwise: a turn from k to k' is
/// min(|k - k'|, 8 - |k - k'|) steps of 45 degrees.
pub const DIRS: [[i64; 2]; 8] = [
    [1, 0],
    [1, 1],
    [0, 1],
    [-1, 1],
    [-1, 0],
    [-1, -1],
    [0, -1],
    [1, -1],
];

/// Most tubes a search can be asked to leave (the state carries one bit per tube).
pub const MAX_TUBES: usize = 6;

/// Grid settings.
#[derive(Clone, Debug)]
pub struct GridOptions {
    /// Joint-space box [[phi_lo, phi_hi], [psi_lo, psi_hi]] (rad).
    pub bounds: [[f64; 2]; 2],
    /// Spacing per joint (rad).
    pub spacing: [f64; 2],
    /// Largest turn between consecutive edges (degrees, a multiple of 45 is exact).
    pub turn_limit_deg: f64,
}

/// The grid: nodes, their clearance, and per-edge costs.
pub struct Grid {
    /// Joint angles of node (0, 0) (rad), aligned so that the start is a node.
    pub origin: [f64; 2],
    pub spacing: [f64; 2],
    /// Nodes per joint.
    pub n: [usize; 2],
    /// Smallest signed link-obstacle clearance at each node (m); infinite without obstacles.
    pub clearance: Vec<f64>,
    /// Whether the edge from node `i` in direction `k` is collision-free (index 8 i + k).
    pub edge_free: Vec<bool>,
    /// The edge's t2 (s) (index 8 i + k); infinite where the velocity limit is zero.
    pub edge_t2: Vec<f64>,
    /// The edge's joint-space length (rad).
    pub edge_len: [f64; 8],
    /// The largest joint-space speed on the limit curve over all edge samples (rad/s);
    /// infinite where some direction has no velocity limit.
    pub v_max: f64,
    /// Turn limit in 45-degree steps.
    pub max_turn: usize,
}

/// Counts of what the search did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SearchStats {
    /// Grid nodes, those free of the obstacles, and directed edges (free ones).
    pub nodes: usize,
    pub free_nodes: usize,
    pub edges: usize,
    pub free_edges: usize,
    /// Direction-augmented states (grid node, arrival direction) the searches expanded.
    pub expanded: usize,
    /// Edges relaxed (prefix extended by one edge).
    pub relaxed: usize,
    /// Prefixes bounded out by t1, then by t2 (against the upper bound).
    pub bounded_t1: usize,
    pub bounded_t2: usize,
    /// Searches run (one per candidate asked for).
    pub searches: usize,
}

/// A grid path: node indices and its polyline bounds (s).
#[derive(Clone, Debug, Serialize)]
pub struct GridPath {
    pub nodes: Vec<usize>,
    /// Joint angles of the nodes (rad).
    pub points: Vec<[f64; 2]>,
    /// Joint-space length (rad).
    pub length: f64,
    pub t1: f64,
    pub t2: f64,
}

/// Most cells [`walled_off`] lays out at one size (2.9 million at 0.00625 rad over the
/// paper arm's limits).
const MAX_WALL_CELLS: usize = 10_000_000;
/// What [`walled_off`] allows for rounding in a cell's clearance and centre (m).
const WALL_ROUNDING_M: f64 = 1e-12;

/// Cell sides (rad) at which [`walled_off`] tries to prove a goal unreachable, coarse first.
pub const WALL_CELLS_RAD: [f64; 4] = [0.05, 0.025, 0.0125, 0.00625];

/// Whether the obstacles provably wall every goal off from the start inside `bounds`
/// (rad; the joint limits, for the proof to cover every motion): the side (rad) of the
/// first cells of [`WALL_CELLS_RAD`] that prove it, or `None`, which proves nothing.
///
/// On square cells of side `cell`, a cell is surely blocked when one link's clearance at
/// its centre plus that link's Lipschitz bound over the cell stays below `margin`: every
/// configuration in it comes closer to an obstacle than the margin. Blocked cells are
/// closed, so two cells that share only a corner with a blocked cell cannot be passed
/// between there, and the cells a motion can cross are joined through shared edges. If
/// no chain of edge-adjacent cells that are not surely blocked joins the start's cell to
/// any goal's, no collision-free motion joins them at any resolution.
///
/// Conversely a cell is surely free when every link's clearance at its centre minus its
/// bound stays at or above `margin`. A chain of surely free cells inside `bounds` from
/// the start's cell to a goal's is a collision-free motion, which no finer cells can
/// wall off: the search stops there with `None`, as the finer sizes would.
pub fn walled_off(setting: &Setting<2>, bounds: [[f64; 2]; 2], goals: &[[f64; 2]]) -> Option<f64> {
    let (chain, radii, obstacles) = (setting.chain, setting.radii, setting.obstacles);
    let (margin, start) = (setting.margin, setting.start.q);
    if obstacles.is_empty() || goals.is_empty() {
        return None;
    }
    if bounds.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    for cell in WALL_CELLS_RAD {
        let Some(cells) = WallCells::new(chain, radii, obstacles, margin, bounds, cell) else {
            continue;
        };
        let Some(s) = cells.index(start) else {
            continue;
        };
        let targets: Vec<usize> = goals.iter().filter_map(|g| cells.index(*g)).collect();
        if targets.len() != goals.len() || cells.state[s] == WallCell::Blocked {
            continue;
        }
        if !cells.joins(s, &targets, |k| cells.state[k] != WallCell::Blocked) {
            return Some(cell);
        }
        let inside_free = |k: usize| {
            cells.state[k] == WallCell::Free && (cells.inside(k) || k == s || targets.contains(&k))
        };
        if cells.joins(s, &targets, inside_free) {
            return None;
        }
    }
    None
}

/// What [`walled_off`] knows of one cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum WallCell {
    /// Every configuration in it comes closer to an obstacle than the margin.
    Blocked,
    /// Every configuration in it keeps the margin.
    Free,
    /// Neither is proved.
    Unknown,
}

/// Square cells of one side over a joint box, each blocked, free or unknown.
struct WallCells {
    bounds: [[f64; 2]; 2],
    cell: f64,
    n: [usize; 2],
    state: Vec<WallCell>,
}

impl WallCells {
    /// The cells of side `cell` (rad) over `bounds`; `None` where they are too many to
    /// afford (wide joint limits).
    fn new(
        chain: &Chain<2>,
        radii: &[f64],
        obstacles: &[Obstacle],
        margin: f64,
        bounds: [[f64; 2]; 2],
        cell: f64,
    ) -> Option<Self> {
        use rayon::prelude::*;
        // One cell more than the box needs, so that rounding leaves no sliver of the box
        // outside the cells (cells beyond the box only add room to pass).
        let n: [usize; 2] =
            std::array::from_fn(|i| ((bounds[i][1] - bounds[i][0]) / cell).ceil() as usize + 1);
        if n[0].saturating_mul(n[1]) > MAX_WALL_CELLS {
            return None;
        }
        // Per link: link 1 moves with phi alone, its points at most l1 |dphi| (half a
        // cell side from the centre); link 2 by the whole arm's bound over the
        // half-diagonal.
        let slack = [
            chain.length[0] * 0.5 * cell,
            clearance_lipschitz(chain) * cell * std::f64::consts::FRAC_1_SQRT_2,
        ];
        let state = (0..n[0] * n[1])
            .into_par_iter()
            .map(|k| {
                let q = [
                    bounds[0][0] + ((k / n[1]) as f64 + 0.5) * cell,
                    bounds[1][0] + ((k % n[1]) as f64 + 0.5) * cell,
                ];
                let joints = chain.joint_positions(&q);
                let c: [f64; 2] = std::array::from_fn(|l| {
                    arm_clearance(&joints[l..l + 2], &radii[l..l + 1], obstacles)
                        .unwrap_or(f64::INFINITY)
                });
                if (0..2).any(|l| c[l] + slack[l] < margin - WALL_ROUNDING_M) {
                    WallCell::Blocked
                } else if (0..2).all(|l| c[l] - slack[l] >= margin + WALL_ROUNDING_M) {
                    WallCell::Free
                } else {
                    WallCell::Unknown
                }
            })
            .collect();
        Some(WallCells {
            bounds,
            cell,
            n,
            state,
        })
    }

    /// The cell that holds `q` (rad), if `q` lies inside the box.
    fn index(&self, q: [f64; 2]) -> Option<usize> {
        let mut k = [0usize; 2];
        for i in 0..2 {
            if !(q[i] >= self.bounds[i][0] && q[i] <= self.bounds[i][1]) {
                return None;
            }
            k[i] = (((q[i] - self.bounds[i][0]) / self.cell) as usize).min(self.n[i] - 1);
        }
        Some(k[0] * self.n[1] + k[1])
    }

    /// Whether cell `k` lies wholly inside the box.
    fn inside(&self, k: usize) -> bool {
        let a = [k / self.n[1], k % self.n[1]];
        (0..2).all(|i| self.bounds[i][0] + (a[i] + 1) as f64 * self.cell <= self.bounds[i][1])
    }

    /// Whether a chain of edge-adjacent cells that `pass` admits joins cell `s` to one of
    /// `targets` (breadth first).
    fn joins(&self, s: usize, targets: &[usize], pass: impl Fn(usize) -> bool) -> bool {
        let n = self.n;
        let mut seen = vec![false; self.state.len()];
        let mut queue = std::collections::VecDeque::from([s]);
        seen[s] = true;
        while let Some(k) = queue.pop_front() {
            if targets.contains(&k) {
                return true;
            }
            let (a, b) = (k / n[1], k % n[1]);
            let next = [
                (a > 0).then(|| k - n[1]),
                (a + 1 < n[0]).then(|| k + n[1]),
                (b > 0).then(|| k - 1),
                (b + 1 < n[1]).then(|| k + 1),
            ];
            for j in next.into_iter().flatten() {
                if !seen[j] && pass(j) {
                    seen[j] = true;
                    queue.push_back(j);
                }
            }
        }
        false
    }
}

impl Grid {
    /// Builds the grid through the setting's start over `opts.bounds`, with the
    /// clearance of every node and edge among its obstacles (link capsules of its radii)
    /// and the edge costs; an edge is free where it keeps the setting's margin.
    pub fn new(setting: &Setting<2>, opts: &GridOptions) -> Grid {
        let (chain, obstacles) = (setting.chain, setting.obstacles);
        let (start, margin) = (setting.start.q, setting.margin);
        let h = opts.spacing;
        let origin: [f64; 2] = std::array::from_fn(|i| {
            start[i] - ((start[i] - opts.bounds[i][0]) / h[i] + 1e-9).floor() * h[i]
        });
        let n: [usize; 2] = std::array::from_fn(|i| {
            ((opts.bounds[i][1] - origin[i]) / h[i] + 1e-9).floor() as usize + 1
        });
        let count = n[0] * n[1];
        let clear = |q: [f64; 2]| setting.clearance(q);
        let mut g = Grid {
            origin,
            spacing: h,
            n,
            clearance: Vec::with_capacity(count),
            edge_free: vec![false; 8 * count],
            edge_t2: vec![f64::INFINITY; 8 * count],
            edge_len: std::array::from_fn(|k| {
                let d = DIRS[k];
                ((d[0] as f64 * h[0]).powi(2) + (d[1] as f64 * h[1]).powi(2)).sqrt()
            }),
            v_max: 0.0,
            max_turn: (opts.turn_limit_deg / 45.0 + 1e-9).floor().clamp(0.0, 4.0) as usize,
        };
        for i in 0..count {
            let q = g.point(i);
            g.clearance.push(clear(q));
        }
        let lip = clearance_lipschitz(chain);
        // mu_max along direction k at a point (1/s, per unit of the edge parameter).
        let mu_max = |q: [f64; 2], k: usize| -> f64 {
            let d = [DIRS[k][0] as f64 * h[0], DIRS[k][1] as f64 * h[1]];
            match coeffs(chain, &[q, d, [0.0; 2]]).x_max(&chain.umax) {
                Some(x) => x.sqrt(),
                None => 0.0,
            }
        };
        let mut v_max = 0.0f64;
        for i in 0..count {
            for k in 0..8 {
                let Some(j) = g.neighbour(i, k) else {
                    continue;
                };
                let (a, b) = (g.point(i), g.point(j));
                let ends = [g.clearance[i], g.clearance[j]];
                let free = ends[0] >= margin
                    && ends[1] >= margin
                    && (obstacles.is_empty()
                        || segment_keeps_margin(a, b, ends, margin, lip, clear));
                g.edge_free[8 * i + k] = free;
                let m = [a, [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])], b];
                let mus = m.map(|q| mu_max(q, k));
                for mu in mus {
                    // An unbounded speed (e.g. the paper's arm turning rigidly at psi = 0)
                    // makes V_max infinite and t1 zero: honest, and useless there.
                    v_max = v_max.max(mu * g.edge_len[k]);
                }
                g.edge_t2[8 * i + k] = (1.0 / mus[0] + 4.0 / mus[1] + 1.0 / mus[2]) / 6.0;
            }
        }
        g.v_max = v_max;
        g
    }

    pub fn count(&self) -> usize {
        self.n[0] * self.n[1]
    }

    /// Joint angles of node `i` (rad).
    pub fn point(&self, i: usize) -> [f64; 2] {
        let (a, b) = (i / self.n[1], i % self.n[1]);
        [
            self.origin[0] + a as f64 * self.spacing[0],
            self.origin[1] + b as f64 * self.spacing[1],
        ]
    }

    /// The node nearest to `q`, if `q` lies inside the grid's box (half a step of slack).
    pub fn nearest(&self, q: [f64; 2]) -> Option<usize> {
        let mut ij = [0usize; 2];
        for d in 0..2 {
            let v = ((q[d] - self.origin[d]) / self.spacing[d]).round();
            if v < 0.0 || v >= self.n[d] as f64 {
                return None;
            }
            ij[d] = v as usize;
        }
        Some(ij[0] * self.n[1] + ij[1])
    }

    /// The neighbour of node `i` in direction `k`, if inside the grid.
    pub fn neighbour(&self, i: usize, k: usize) -> Option<usize> {
        let (a, b) = ((i / self.n[1]) as i64, (i % self.n[1]) as i64);
        let (a2, b2) = (a + DIRS[k][0], b + DIRS[k][1]);
        (a2 >= 0 && b2 >= 0 && a2 < self.n[0] as i64 && b2 < self.n[1] as i64)
            .then(|| a2 as usize * self.n[1] + b2 as usize)
    }

    /// Whether a turn from arrival direction `k` (8: none yet) to `k2` is allowed.
    fn turn_ok(&self, k: usize, k2: usize) -> bool {
        if k == 8 {
            return true;
        }
        let d = k.abs_diff(k2);
        d.min(8 - d) <= self.max_turn
    }

    /// t2 cost-to-go to the nearest goal over free edges (s), turns ignored: a lower
    /// bound on every completion. Infinite where no goal can be reached.
    pub fn cost_to_go(&self, goals: &[usize]) -> Vec<f64> {
        let mut h = vec![f64::INFINITY; self.count()];
        let mut heap = BinaryHeap::new();
        for &g in goals {
            h[g] = 0.0;
            heap.push(Entry { f: 0.0, state: g });
        }
        while let Some(Entry { f, state: j }) = heap.pop() {
            if f > h[j] {
                continue;
            }
            // Edges i -> j arrive from the neighbour i in the opposite direction.
            for k in 0..8 {
                let Some(i) = self.neighbour(j, (k + 4) % 8) else {
                    continue;
                };
                let e = 8 * i + k;
                if !self.edge_free[e] {
                    continue;
                }
                let v = f + self.edge_t2[e];
                if v < h[i] {
                    h[i] = v;
                    heap.push(Entry { f: v, state: i });
                }
            }
        }
        h
    }

    /// Free nodes and free directed edges.
    pub fn free_counts(&self, margin: f64) -> (usize, usize, usize) {
        let free = self.clearance.iter().filter(|&&c| c >= margin).count();
        let edges = (0..self.count())
            .flat_map(|i| (0..8).filter_map(move |k| self.neighbour(i, k)))
            .count();
        let free_edges = self.edge_free.iter().filter(|&&f| f).count();
        (free, edges, free_edges)
    }

    /// The shortest grid path (joint-space length, the numerator of t1) from `start` to
    /// any of `goals` that leaves every tube (`inside[j][i]`: node i lies within tube j),
    /// with the t1 and t2 tests against `upper` (s): a prefix whose t1 bound (length so
    /// far plus the straight distance to the goal, over V_max) or t2 bound (t2 so far
    /// plus the t2 cost-to-go `h2`) exceeds it is bounded out. Length, not t2, orders the
    /// search: the arm's short motions are limited by acceleration, not by the velocity
    /// limit, and t2's cheapest path hugs wherever the limit is high (for the paper's
    /// arm the rigid turn at psi = 0 has none), whatever the detour.
    /// `goal_q` are the goals' joint angles.
    #[allow(clippy::too_many_arguments)]
    pub fn search(
        &self,
        start: usize,
        goals: &[usize],
        goal_q: &[[f64; 2]],
        h2: &[f64],
        inside: &[Vec<bool>],
        upper: f64,
        stats: &mut SearchStats,
    ) -> Option<GridPath> {
        assert!(inside.len() <= MAX_TUBES);
        stats.searches += 1;
        let masks = 1usize << inside.len();
        let full = masks - 1;
        let bits = |i: usize| -> usize {
            inside
                .iter()
                .enumerate()
                .filter(|(_, t)| !t[i])
                .fold(0, |m, (j, _)| m | (1 << j))
        };
        let dist_to_goal = |i: usize| -> f64 {
            let q = self.point(i);
            goal_q
                .iter()
                .map(|g| ((q[0] - g[0]).powi(2) + (q[1] - g[1]).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min)
        };
        let is_goal: Vec<bool> = {
            let mut v = vec![false; self.count()];
            for &g in goals {
                v[g] = true;
            }
            v
        };
        // State s = (node i, arrival k in 0..=8, mask m): (i * 9 + k) * masks + m.
        let n_states = self.count() * 9 * masks;
        let mut len = vec![f64::INFINITY; n_states];
        let mut t2 = vec![0.0f64; n_states];
        let mut parent = vec![usize::MAX; n_states];
        let mut heap = BinaryHeap::new();
        let s0 = (start * 9 + 8) * masks + bits(start);
        len[s0] = 0.0;
        heap.push(Entry {
            f: dist_to_goal(start),
            state: s0,
        });
        let mut done = None;
        while let Some(Entry { f, state }) = heap.pop() {
            let m = state % masks;
            let k = (state / masks) % 9;
            let i = state / masks / 9;
            let g = len[state];
            if f > g + dist_to_goal(i) + 1e-12 * (1.0 + f) {
                continue; // stale
            }
            if is_goal[i] && m == full {
                done = Some(state);
                break;
            }
            stats.expanded += 1;
            for k2 in 0..8 {
                if !self.turn_ok(k, k2) {
                    continue;
                }
                let e = 8 * i + k2;
                if !self.edge_free[e] {
                    continue;
                }
                let Some(j) = self.neighbour(i, k2) else {
                    continue;
                };
                stats.relaxed += 1;
                let l2 = g + self.edge_len[k2];
                let d2 = dist_to_goal(j);
                if (l2 + d2) / self.v_max > upper {
                    stats.bounded_t1 += 1;
                    continue;
                }
                let c2 = t2[state] + self.edge_t2[e];
                if c2 + h2[j] > upper {
                    stats.bounded_t2 += 1;
                    continue;
                }
                let s2 = (j * 9 + k2) * masks + (m | bits(j));
                if l2 < len[s2] {
                    len[s2] = l2;
                    t2[s2] = c2;
                    parent[s2] = state;
                    heap.push(Entry {
                        f: l2 + d2,
                        state: s2,
                    });
                }
            }
        }
        let end = done?;
        let mut nodes = vec![];
        let mut s = end;
        while s != usize::MAX {
            nodes.push(s / masks / 9);
            s = parent[s];
        }
        nodes.reverse();
        Some(GridPath {
            points: nodes.iter().map(|&i| self.point(i)).collect(),
            nodes,
            length: len[end],
            t1: len[end] / self.v_max,
            t2: t2[end],
        })
    }
}

/// Distance from `q` to a polyline (rad).
pub fn polyline_distance(q: [f64; 2], pts: &[[f64; 2]]) -> f64 {
    if pts.len() == 1 {
        return ((q[0] - pts[0][0]).powi(2) + (q[1] - pts[0][1]).powi(2)).sqrt();
    }
    pts.windows(2)
        .map(|w| crate::base::geometry::point_segment_distance(q, w[0], w[1]))
        .fold(f64::INFINITY, f64::min)
}

/// Tip positions (m) that the tip cannot take on inverse-kinematics branch `elbow`
/// (+1: psi in (0, pi), -1: psi in (-pi, 0)) without a link meeting an obstacle: the
/// obstacle shadow OS(b) of eq. 2.5, sampled on a square grid of `step` (m) over the
/// reachable annulus.
pub fn obstacle_shadow(
    chain: &Chain<2>,
    radii: &[f64],
    obstacles: &[Obstacle],
    elbow: f64,
    step: f64,
) -> Vec<[f64; 2]> {
    let [l1, l2] = chain.length;
    let (r_lo, r_hi) = ((l1 - l2).abs(), l1 + l2);
    let k = (r_hi / step).ceil() as i64;
    let mut out = vec![];
    for a in -k..=k {
        for b in -k..=k {
            let p = [a as f64 * step, b as f64 * step];
            let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
            if r <= r_lo || r >= r_hi {
                continue;
            }
            let c = ((r * r - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
            let psi = elbow * c.acos();
            let phi = p[1].atan2(p[0]) - (l2 * psi.sin()).atan2(l1 + l2 * psi.cos());
            let q = [phi, psi];
            if arm_clearance(&chain.joint_positions(&q), radii, obstacles).is_some_and(|c| c < 0.0)
            {
                out.push(p);
            }
        }
    }
    out
}
