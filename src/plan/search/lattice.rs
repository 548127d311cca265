//! The global search's grid for an arm of any number of joints (the 3-link arm's 3-D
//! grid): a uniform grid over a box of joint space with the start and the goal on nodes,
//! search states augmented with the arrival direction (3^n - 1 = 26 for n = 3), edges to
//! every neighbour with turns above the limit pruned, edges kept only where every link
//! capsule keeps the margin (samples with the Lipschitz bound between them), and
//! Dijkstra on t2, the integral of ds / v_max along each straight edge (the paper's
//! eq. 2.7, Simpson's rule on the ends and the midpoint). The 2-link search
//! ([`crate::plan::search::grid`]) adds the paper's branch and bound over several candidates in
//! their tubes; here the fastest grid path seeds the direct transcription.

use crate::base::dynamics::Dynamics;
use crate::error::{Error, Result};
use crate::plan::common::Problem;
use crate::plan::path::coeffs;
use crate::plan::search::edges::{clearance_lipschitz, segment_keeps_margin, Entry};
use serde::Serialize;
use std::collections::BinaryHeap;

/// Most grid nodes a search lays out (each carries 3^n search states: 27 million states
/// for 3 joints).
pub const MAX_NODES: usize = 1_000_000;

/// Settings of the grid.
#[derive(Clone, Debug)]
pub struct LatticeOptions<const N: usize> {
    /// Joint-space box per joint (rad); it must hold the start and the goal.
    pub bounds: [[f64; 2]; N],
    /// Largest spacing per joint (rad): each joint gets the largest spacing up to this
    /// that puts the goal on a node.
    pub spacing: [f64; N],
    /// Largest turn between consecutive edges (degrees).
    pub turn_limit_deg: f64,
}

/// The fastest grid path and what the search did (`lattice` in the JSON outputs).
#[derive(Clone, Debug, Serialize)]
pub struct LatticePath {
    /// Its nodes from the start to the goal (rad).
    pub points: Vec<Vec<f64>>,
    /// Its t2 (s): the time along the polyline at the velocity limit, a lower bound.
    pub t2_s: f64,
    /// Spacing per joint (rad).
    pub spacing_rad: Vec<f64>,
    /// Grid nodes, and those clear of the obstacles by the margin.
    pub nodes: usize,
    pub free_nodes: usize,
    /// Arrival directions per node (3^n - 1).
    pub directions: usize,
    /// Search states (node, arrival direction) settled, and edges whose clearance and
    /// cost were evaluated.
    pub settled: usize,
    pub edges_evaluated: usize,
    pub search_s: f64,
}

impl LatticePath {
    /// The nodes as joint vectors.
    pub fn points_of<const N: usize>(&self) -> Vec<[f64; N]> {
        self.points
            .iter()
            .map(|p| std::array::from_fn(|i| p[i]))
            .collect()
    }
}

/// Offsets in {-1, 0, 1}^N but the zero.
fn directions<const N: usize>() -> Vec<[i64; N]> {
    (0..3usize.pow(N as u32))
        .map(|c| std::array::from_fn(|i| (c / 3usize.pow(i as u32) % 3) as i64 - 1))
        .filter(|d: &[i64; N]| d.iter().any(|x| *x != 0))
        .collect()
}

/// The fastest grid path of `problem`, from its start to its goal (rad) among its
/// obstacles, every link a capsule of its radii (m), every edge keeping its margin.
pub fn search<const N: usize, M: Dynamics<N>>(
    problem: &Problem<N, M>,
    opts: &LatticeOptions<N>,
) -> Result<LatticePath> {
    let (chain, obstacles) = (problem.chain, problem.obstacles);
    let (start, goal, margin) = (problem.start.q, problem.goal.q, problem.margin);
    let t0 = std::time::Instant::now();
    check_box(opts, start, goal)?;
    let lat = Lattice::new(opts, start, goal)?;
    let (count, h) = (lat.count, lat.h);
    let clear = |q: [f64; N]| problem.clearance(q);
    let clearance: Vec<f64> = (0..count).map(|i| clear(lat.point(i))).collect();
    let free_nodes = clearance.iter().filter(|c| **c >= margin).count();
    let dirs = directions::<N>();
    let nd = dirs.len();
    let turn_ok = turns(&dirs, opts.turn_limit_deg);
    let lip = clearance_lipschitz(chain);
    // mu_max along direction k at q (1/s, per unit of the edge parameter).
    let mu_max = |q: [f64; N], k: usize| -> f64 {
        let d: [f64; N] = std::array::from_fn(|i| dirs[k][i] as f64 * h[i]);
        coeffs(chain, &[q, d, [0.0; N]])
            .x_max(&chain.torque_limits())
            .map_or(0.0, f64::sqrt)
    };
    // Edge costs on demand: NaN until evaluated, infinite where blocked.
    let mut edge = vec![f64::NAN; count * nd];
    let mut evaluated = 0usize;
    let mut cost = |i: usize, k: usize, j: usize| -> f64 {
        let c = &mut edge[i * nd + k];
        if c.is_nan() {
            evaluated += 1;
            let (a, b) = (lat.point(i), lat.point(j));
            let ends = [clearance[i], clearance[j]];
            let free = ends[0] >= margin
                && ends[1] >= margin
                && (obstacles.is_empty() || segment_keeps_margin(a, b, ends, margin, lip, clear));
            *c = if free {
                let mid: [f64; N] = std::array::from_fn(|x| 0.5 * (a[x] + b[x]));
                let mus = [a, mid, b].map(|q| mu_max(q, k));
                (1.0 / mus[0] + 4.0 / mus[1] + 1.0 / mus[2]) / 6.0
            } else {
                f64::INFINITY
            };
        }
        *c
    };
    let found = dijkstra(&lat, &dirs, &turn_ok, goal, &mut cost);
    let Some((t2, nodes)) = found.path else {
        return Err(Error::NoPath(format!(
            "no collision-free path on the {}-D grid (spacing {:?} rad, {free_nodes} of \
             {count} nodes clear by {} m, turns up to {} degrees)",
            N, h, margin, opts.turn_limit_deg
        )));
    };
    let mut points: Vec<Vec<f64>> = nodes.iter().map(|&i| lat.point(i).to_vec()).collect();
    // The ends exactly (the nodes are within rounding of them).
    points[0] = start.to_vec();
    *points.last_mut().expect("a path has nodes") = goal.to_vec();
    Ok(LatticePath {
        points,
        t2_s: t2,
        spacing_rad: h.to_vec(),
        nodes: count,
        free_nodes,
        directions: nd,
        settled: found.settled,
        edges_evaluated: evaluated,
        search_s: t0.elapsed().as_secs_f64(),
    })
}

/// The box must be finite with positive spacings, and hold the start and the goal.
fn check_box<const N: usize>(
    opts: &LatticeOptions<N>,
    start: [f64; N],
    goal: [f64; N],
) -> Result<()> {
    for (i, (b, h)) in opts.bounds.iter().zip(&opts.spacing).enumerate() {
        if !(b[0].is_finite() && b[1].is_finite() && b[0] < b[1]) {
            return Err(Error::invalid(
                "global search",
                format!("box of joint {}", i + 1),
                format!("[{}, {}]", b[0], b[1]),
                "needs a finite box (the model's joint limits or `box_rad`)",
            ));
        }
        if !(h.is_finite() && *h > 0.0) {
            return Err(Error::invalid(
                "global search",
                format!("spacing of joint {}", i + 1),
                h,
                "must be finite and > 0",
            ));
        }
    }
    for (i, b) in opts.bounds.iter().enumerate() {
        for (what, q) in [("start", start[i]), ("goal", goal[i])] {
            if !(b[0] <= q && q <= b[1]) {
                return Err(Error::invalid(
                    "global search",
                    format!("box of joint {}", i + 1),
                    format!("[{}, {}]", b[0], b[1]),
                    format!("must hold the {what} ({q} rad)"),
                ));
            }
        }
    }
    Ok(())
}

/// The grid: nodes at spacing `h` (rad) through the start, the goal on a node, `below`
/// nodes under the start per joint, `n` per joint, `count` in all (node index =
/// sum of k_i stride_i).
struct Lattice<const N: usize> {
    start: [f64; N],
    h: [f64; N],
    below: [usize; N],
    n: [usize; N],
    stride: [usize; N],
    count: usize,
}

impl<const N: usize> Lattice<N> {
    fn new(opts: &LatticeOptions<N>, start: [f64; N], goal: [f64; N]) -> Result<Self> {
        // Spacing: the goal on a node.
        let h: [f64; N] = std::array::from_fn(|i| {
            let d = (goal[i] - start[i]).abs();
            if d < 1e-12 {
                opts.spacing[i]
            } else {
                d / (d / opts.spacing[i]).ceil()
            }
        });
        // Nodes below and above the start per joint.
        let below: [usize; N] = std::array::from_fn(|i| {
            ((start[i] - opts.bounds[i][0]) / h[i] + 1e-9).floor() as usize
        });
        let above: [usize; N] = std::array::from_fn(|i| {
            ((opts.bounds[i][1] - start[i]) / h[i] + 1e-9).floor() as usize
        });
        let n: [usize; N] = std::array::from_fn(|i| below[i] + above[i] + 1);
        let count = n
            .iter()
            .try_fold(1usize, |c, k| c.checked_mul(*k))
            .filter(|c| *c <= MAX_NODES)
            .ok_or_else(|| {
                Error::invalid(
                    "global search",
                    "spacing_rad",
                    format!("{h:?}"),
                    format!(
                        "makes a grid of {n:?} nodes per joint, more than {MAX_NODES} in all: \
                         use a coarser spacing or a smaller box"
                    ),
                )
            })?;
        let mut stride = [1usize; N];
        for i in 1..N {
            stride[i] = stride[i - 1] * n[i - 1];
        }
        Ok(Lattice {
            start,
            h,
            below,
            n,
            stride,
            count,
        })
    }

    /// The joint angles of a node (rad).
    fn point(&self, node: usize) -> [f64; N] {
        std::array::from_fn(|i| {
            let k = node / self.stride[i] % self.n[i];
            self.start[i] + (k as f64 - self.below[i] as f64) * self.h[i]
        })
    }

    /// The node nearest to `q` (rad).
    fn node_of(&self, q: [f64; N]) -> usize {
        (0..N)
            .map(|i| {
                (((q[i] - self.start[i]) / self.h[i]).round() as i64 + self.below[i] as i64)
                    as usize
                    * self.stride[i]
            })
            .sum()
    }

    /// The neighbour of `node` one step along `d`, if inside the grid.
    fn neighbour(&self, node: usize, d: &[i64; N]) -> Option<usize> {
        let mut j = node;
        for i in 0..N {
            let c = (node / self.stride[i] % self.n[i]) as i64 + d[i];
            if c < 0 || c >= self.n[i] as i64 {
                return None;
            }
            j = (j as i64 + d[i] * self.stride[i] as i64) as usize;
        }
        Some(j)
    }
}

/// Turns allowed between directions (angles in grid steps): `[a * nd + b]` for a turn
/// from direction a to b.
fn turns<const N: usize>(dirs: &[[i64; N]], turn_limit_deg: f64) -> Vec<bool> {
    let nd = dirs.len();
    let norm = |d: &[i64; N]| d.iter().map(|x| (x * x) as f64).sum::<f64>().sqrt();
    let cos_limit = turn_limit_deg.to_radians().cos() - 1e-12;
    (0..nd * nd)
        .map(|c| {
            let (a, b) = (&dirs[c / nd], &dirs[c % nd]);
            let dot: i64 = (0..N).map(|i| a[i] * b[i]).sum();
            dot as f64 / (norm(a) * norm(b)) >= cos_limit
        })
        .collect()
}

/// What Dijkstra found: t2 (s) and the nodes of the fastest path, where the goal was
/// reached, and how many states it settled.
struct Found {
    path: Option<(f64, Vec<usize>)>,
    settled: usize,
}

/// Dijkstra over (node, arrival direction) from the lattice's start to `goal`, with the
/// turns `turn_ok` allowed and `cost(node, direction, next)` per edge; direction nd:
/// none (the start).
fn dijkstra<const N: usize>(
    lat: &Lattice<N>,
    dirs: &[[i64; N]],
    turn_ok: &[bool],
    goal: [f64; N],
    cost: &mut dyn FnMut(usize, usize, usize) -> f64,
) -> Found {
    let nd = dirs.len();
    let states = lat.count * (nd + 1);
    let mut dist = vec![f64::INFINITY; states];
    let mut prev = vec![usize::MAX; states];
    let (s0, g) = (lat.node_of(lat.start), lat.node_of(goal));
    let s0 = s0 * (nd + 1) + nd;
    dist[s0] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Entry { f: 0.0, state: s0 });
    let mut settled = 0usize;
    let mut reached = None;
    while let Some(Entry { f: d, state: s }) = heap.pop() {
        if d > dist[s] {
            continue;
        }
        settled += 1;
        let (node, arrival) = (s / (nd + 1), s % (nd + 1));
        if node == g {
            reached = Some(s);
            break;
        }
        for k in 0..nd {
            if arrival < nd && !turn_ok[arrival * nd + k] {
                continue;
            }
            let Some(j) = lat.neighbour(node, &dirs[k]) else {
                continue;
            };
            let c = cost(node, k, j);
            let t = j * (nd + 1) + k;
            if d + c < dist[t] {
                dist[t] = d + c;
                prev[t] = s;
                heap.push(Entry { f: d + c, state: t });
            }
        }
    }
    let path = reached.map(|mut s| {
        let t2 = dist[s];
        let mut nodes = vec![s / (nd + 1)];
        while prev[s] != usize::MAX {
            s = prev[s];
            nodes.push(s / (nd + 1));
        }
        nodes.reverse();
        (t2, nodes)
    });
    Found { path, settled }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::geometry::{arm_clearance, Obstacle};
    use crate::base::model::{planar3, Chain};
    use crate::plan::common::{Setting, State};

    /// The problem from rest at 0 to rest at `goal` (rad).
    fn problem<'a>(
        chain: &'a Chain<3>,
        radii: &'a [f64],
        obstacles: &'a [Obstacle],
        margin: f64,
        goal: [f64; 3],
    ) -> Problem<'a, 3> {
        let setting = Setting {
            chain,
            radii,
            obstacles,
            margin,
            start: State::rest([0.0; 3]),
        };
        setting.to(State::rest(goal))
    }

    #[test]
    fn a_3d_grid_has_26_directions_and_finds_the_straight_diagonal_when_free() {
        assert_eq!(directions::<3>().len(), 26);
        assert_eq!(directions::<2>().len(), 8);
        let chain = planar3();
        let opts = LatticeOptions {
            bounds: [[-1.0, 1.0]; 3],
            spacing: [0.25; 3],
            turn_limit_deg: 45.0,
        };
        let free = problem(&chain, &[0.02; 3], &[], 0.0, [0.5; 3]);
        // Without obstacles: the path starts and ends exactly and moves one grid step
        // per edge.
        let p = search(&free, &opts).unwrap();
        assert_eq!(p.points.first().unwrap(), &vec![0.0; 3]);
        assert_eq!(p.points.last().unwrap(), &vec![0.5; 3]);
        for w in p.points.windows(2) {
            for i in 0..3 {
                assert!((w[1][i] - w[0][i]).abs() <= 0.25 + 1e-12);
            }
        }
        assert!(p.t2_s.is_finite() && p.t2_s > 0.0);
        // A model without joint limits gives no finite box; a fine spacing too many nodes.
        let open = LatticeOptions {
            bounds: [[f64::NEG_INFINITY, f64::INFINITY]; 3],
            ..opts.clone()
        };
        let e = search(&free, &open).unwrap_err();
        assert!(e.to_string().contains("finite box"), "{e}");
        let fine = LatticeOptions {
            spacing: [0.01; 3],
            ..opts
        };
        let e = search(&free, &fine).unwrap_err();
        assert!(e.to_string().contains("coarser spacing"), "{e}");
    }

    #[test]
    fn an_obstacle_on_the_straight_path_sends_the_grid_path_round_it() {
        let chain = planar3();
        let opts = LatticeOptions {
            bounds: [[-2.0, 2.0]; 3],
            spacing: [0.25; 3],
            turn_limit_deg: 45.0,
        };
        // A disc where the straight line's arm passes at q = (0.75, 0, 0).
        let q_mid = [0.75, 0.0, 0.0];
        let tip = *chain.joint_positions(&q_mid).last().unwrap();
        let obs = [Obstacle::Circle {
            center_m: tip,
            radius_m: 0.05,
        }];
        let radii = [0.02; 3];
        let p = search(&problem(&chain, &radii, &obs, 0.01, [1.5, 0.0, 0.0]), &opts).unwrap();
        // Every node of the path keeps the margin, and the path leaves the line.
        let clear = |q: &[f64]| {
            let q: [f64; 3] = std::array::from_fn(|i| q[i]);
            arm_clearance(&chain.joint_positions(&q), &radii, &obs).unwrap()
        };
        assert!(p.points.iter().all(|q| clear(q) >= 0.01));
        assert!(p
            .points
            .iter()
            .any(|q| q[1].abs() > 0.1 || q[2].abs() > 0.1));
        // Walled in by a disc over the whole reach, there is no path.
        let wall = [Obstacle::Circle {
            center_m: [0.0, 0.0],
            radius_m: 2.0,
        }];
        assert!(search(
            &problem(&chain, &radii, &wall, 0.01, [1.5, 0.0, 0.0]),
            &opts
        )
        .is_err());
    }
}
