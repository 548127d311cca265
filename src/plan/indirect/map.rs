//! The global optimum map over the target angle: every candidate structure for
//! psi_b in {0, -2 pi, +2 pi} followed by continuation along the phi_b grid, the best
//! certified one kept, and the boundaries between optimal types located by bisection.

use super::pmp::{self, Extremal, Options};
use crate::base::model::Chain;
use crate::error::Result;
use crate::plan::common::structure::{candidates, paper_type, Goal, Structure};
use rayon::prelude::*;
use serde::Serialize;
use std::f64::consts::{PI, TAU};

/// One family: a structure for one psi_b.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Family {
    pub structure: Structure,
    pub psi_b: f64,
    /// The paper's type ("1", "1'" for the mirror twin, "3-" for type 3 negated).
    pub kind: String,
}

impl Family {
    pub fn label(&self) -> String {
        format!(
            "type {} ({}, psi_b = {})",
            self.kind,
            self.structure,
            crate::plan::common::structure::fmt_angle(self.psi_b)
        )
    }
}

/// The families the map searches.
pub fn families() -> Vec<Family> {
    [0.0, -TAU, TAU]
        .iter()
        .flat_map(|&psi| {
            candidates(psi).into_iter().map(move |s| Family {
                kind: paper_type(&s).unwrap_or_else(|| s.to_string()),
                structure: s,
                psi_b: psi,
            })
        })
        .collect()
}

/// The phi_b grid: 0 to 3.14 in steps of 0.01, and pi.
pub fn grid() -> Vec<f64> {
    let mut g: Vec<f64> = (0..=314).map(|i| i as f64 * 0.01).collect();
    g.push(PI);
    g
}

/// The map: `solutions[f][i]` is family f's certified extremal at grid point i.
pub struct OptimumMap {
    pub grid: Vec<f64>,
    pub families: Vec<Family>,
    pub solutions: Vec<Vec<Option<Extremal>>>,
    pub boundaries: Vec<Boundary>,
}

/// Where the optimal type changes.
#[derive(Clone, Debug, Serialize)]
pub struct Boundary {
    /// "global", or "psi_b=0" etc. for the best among one psi_b's structures.
    pub scope: String,
    pub phi_b: f64,
    /// T at the boundary (s).
    #[serde(rename = "T")]
    pub t_final: f64,
    /// Optimal structure below and above.
    pub below: String,
    pub above: String,
    pub below_type: String,
    pub above_type: String,
    pub below_psi_b: f64,
    pub above_psi_b: f64,
    /// Width of the final bisection bracket (rad).
    pub bracket: f64,
    /// "crossing": both structures are certified across the bracket and their T cross;
    /// "existence": the lower-T structure ends (no certified extremal past this point);
    /// "gap": neither structure is certified inside the bracket, whose ends (the lower
    /// structure's last certified point, the upper one's first) are each located by
    /// bisection; T is the mean there.
    /// "transition": a gap whose two structures both end by an arc shrinking to zero
    /// (length ~ sqrt(|phi_b - phi*|)) at the same phi* within 1e-3 rad: `phi_b` is
    /// the mean of the two extrapolated ends.
    pub kind: String,
    /// For gaps: where the lower structure's shortest arc extrapolates to zero length.
    pub below_end_extrapolated: Option<f64>,
    /// For gaps: where the upper structure's shortest arc extrapolates to zero length.
    pub above_start_extrapolated: Option<f64>,
}

/// Shortest arc of either control (s).
fn shortest_arc(e: &Extremal) -> f64 {
    e.switches
        .iter()
        .map(|sw| {
            let mut t = vec![0.0];
            t.extend(sw.iter().copied());
            t.push(e.t_final);
            t.windows(2)
                .map(|w| w[1] - w[0])
                .fold(f64::INFINITY, f64::min)
        })
        .fold(f64::INFINITY, f64::min)
}

/// The phi_b where the shortest arc's length^2, linear in phi_b near a merge of two
/// switches, extrapolates to zero, from the solution nearest `end` and the one farthest
/// from it among `known`.
fn shortest_arc_root(known: &[Extremal], end: f64) -> Option<f64> {
    let near = known.iter().min_by(|a, b| {
        (a.rest_goal().phi_b - end)
            .abs()
            .total_cmp(&(b.rest_goal().phi_b - end).abs())
    })?;
    let far = known.iter().max_by(|a, b| {
        (a.rest_goal().phi_b - near.rest_goal().phi_b)
            .abs()
            .total_cmp(&(b.rest_goal().phi_b - near.rest_goal().phi_b).abs())
    })?;
    let (x1, x2) = (near.rest_goal().phi_b, far.rest_goal().phi_b);
    let (y1, y2) = (shortest_arc(near).powi(2), shortest_arc(far).powi(2));
    if (x2 - x1).abs() < 1e-5 || y1 == y2 {
        return None;
    }
    let root = x1 - y1 * (x2 - x1) / (y2 - y1);
    root.is_finite().then_some(root)
}

/// Marches a solved extremal along the grid in one direction; stops where the family
/// ends (no convergence or no certificate).
fn march(
    chain: &Chain<2>,
    start: &Extremal,
    idx: impl Iterator<Item = usize>,
    grid: &[f64],
    opts: &Options,
    tick: &(dyn Fn() + Sync),
) -> Vec<(usize, Extremal)> {
    let mut out = Vec::new();
    let mut cur = start.clone();
    let mut prev: Option<Extremal> = None;
    let z = |e: &Extremal| [e.p0[0], e.p0[1], e.p0[2], e.p0[3], e.t_final];
    for i in idx {
        let Ok(goal) = Goal::new(grid[i], cur.rest_goal().psi_b) else {
            break;
        };
        let mut guess = z(&cur);
        if let Some(p) = &prev {
            let r = (goal.phi_b - cur.rest_goal().phi_b)
                / (cur.rest_goal().phi_b - p.rest_goal().phi_b);
            let (a, b) = (z(&cur), z(p));
            guess = std::array::from_fn(|k| a[k] + r * (a[k] - b[k]));
        }
        let next = match pmp::shoot_warm(
            chain,
            &goal,
            &cur.structure,
            [guess[0], guess[1], guess[2], guess[3]],
            guess[4],
            cur.shooting().and_then(|s| s.jacobian),
            opts,
        ) {
            Ok(e) if e.certificate.optimal => Some(e),
            _ => pmp::continuation(chain, &cur, &goal, opts)
                .ok()
                .filter(|e| e.certificate.optimal),
        };
        tick();
        match next {
            Some(e) => {
                out.push((i, e.clone()));
                prev = Some(std::mem::replace(&mut cur, e));
            }
            None => break,
        }
    }
    out
}

/// Runs the map; `tick` is called once per grid point and family (for a progress bar).
pub fn run(chain: &Chain<2>, opts: &Options, tick: &(dyn Fn() + Sync)) -> Result<OptimumMap> {
    let grid = grid();
    let fams = families();
    // Each family: its anchor, continued to the nearest grid point (once), then marched
    // both ways along the grid in parallel.
    let firsts: Vec<Option<(usize, Extremal)>> = fams
        .par_iter()
        .map(|f| {
            let a = pmp::solve_anchor(chain, &f.structure, opts).ok()?;
            let near = grid
                .iter()
                .enumerate()
                .min_by(|x, y| {
                    (x.1 - a.rest_goal().phi_b)
                        .abs()
                        .total_cmp(&(y.1 - a.rest_goal().phi_b).abs())
                })
                .map_or(0, |p| p.0);
            // phi_b = 0 with psi_b = 0 is the start itself.
            let near = if f.psi_b == 0.0 && near == 0 { 1 } else { near };
            let goal = Goal::new(grid[near], f.psi_b).ok()?;
            let first = pmp::continuation(chain, &a, &goal, opts)
                .ok()
                .filter(|e| e.certificate.optimal)?;
            Some((near, first))
        })
        .collect();
    let tasks: Vec<(usize, bool)> = (0..fams.len())
        .flat_map(|f| [(f, true), (f, false)])
        .collect();
    let results: Vec<(usize, Vec<(usize, Extremal)>)> = tasks
        .par_iter()
        .map(|&(f, up)| {
            let Some((near, first)) = &firsts[f] else {
                return (f, Vec::new());
            };
            let near = *near;
            let mut v = Vec::new();
            if up {
                v.push((near, first.clone()));
                v.extend(march(chain, first, near + 1..grid.len(), &grid, opts, tick));
            } else {
                v.extend(march(chain, first, (0..near).rev(), &grid, opts, tick));
            }
            (f, v)
        })
        .collect();
    let mut solutions: Vec<Vec<Option<Extremal>>> = vec![vec![None; grid.len()]; fams.len()];
    for (f, v) in results {
        for (i, e) in v {
            solutions[f][i] = Some(e);
        }
    }
    let mut map = OptimumMap {
        grid,
        families: fams,
        solutions,
        boundaries: Vec::new(),
    };
    let scopes: Vec<(String, Vec<usize>)> =
        std::iter::once(("global".to_string(), (0..map.families.len()).collect()))
            .chain([0.0, -TAU, TAU].iter().map(|&psi| {
                (
                    format!("psi_b={}", crate::plan::common::structure::fmt_angle(psi)),
                    (0..map.families.len())
                        .filter(|&f| map.families[f].psi_b == psi)
                        .collect(),
                )
            }))
            .collect();
    let mut jobs = Vec::new();
    for (scope, fs) in &scopes {
        for i in 0..map.grid.len() - 1 {
            if let (Some(a), Some(b)) = (map.best_in(i, fs), map.best_in(i + 1, fs)) {
                if a != b && !map.tied(i, a, b) && !map.tied(i + 1, a, b) {
                    jobs.push((scope.clone(), i, a, b));
                }
            }
        }
    }
    let found: Vec<Boundary> = jobs
        .par_iter()
        .filter_map(|(scope, i, a, b)| map.bisect(chain, scope, *i, *a, *b, opts))
        .collect();
    map.boundaries = found;
    Ok(map)
}

impl OptimumMap {
    /// Best family among `fs` at grid point i (ties go to the first listed).
    pub fn best_in(&self, i: usize, fs: &[usize]) -> Option<usize> {
        fs.iter()
            .filter_map(|&f| self.solutions[f][i].as_ref().map(|e| (f, e.t_final)))
            .fold(None, |best: Option<(usize, f64)>, (f, t)| match best {
                Some((_, bt)) if bt <= t + 1e-12 => best,
                _ => Some((f, t)),
            })
            .map(|p| p.0)
    }

    /// Best family overall at grid point i.
    pub fn best(&self, i: usize) -> Option<usize> {
        self.best_in(i, &(0..self.families.len()).collect::<Vec<_>>())
    }

    /// Equal T within 1e-9 s at grid point i (mirror twins without friction or gravity;
    /// psi_b = -2 pi and +2 pi at phi_b = 0): a change of the best there is no boundary.
    fn tied(&self, i: usize, a: usize, b: usize) -> bool {
        match (&self.solutions[a][i], &self.solutions[b][i]) {
            (Some(x), Some(y)) => (x.t_final - y.t_final).abs() < 1e-9,
            _ => false,
        }
    }

    fn bisect(
        &self,
        chain: &Chain<2>,
        scope: &str,
        i: usize,
        a: usize,
        b: usize,
        opts: &Options,
    ) -> Option<Boundary> {
        let (mut lo, mut hi) = (self.grid[i], self.grid[i + 1]);
        // Warm starts: every solution of each family found in the bracket so far; a solve
        // continues from the nearest, then from the next nearest if that fails.
        let known = |f: usize| -> Vec<Extremal> {
            [&self.solutions[f][i], &self.solutions[f][i + 1]]
                .into_iter()
                .flatten()
                .cloned()
                .collect()
        };
        let (mut ka, mut kb) = (known(a), known(b));
        let solve = |known: &mut Vec<Extremal>, phi: f64| -> Option<Extremal> {
            known.sort_by(|x, y| {
                (x.rest_goal().phi_b - phi)
                    .abs()
                    .total_cmp(&(y.rest_goal().phi_b - phi).abs())
            });
            for e in known.iter() {
                let Ok(goal) = Goal::new(phi, e.rest_goal().psi_b) else {
                    return None;
                };
                if let Some(x) = pmp::continuation(chain, e, &goal, opts)
                    .ok()
                    .filter(|x| x.certificate.optimal)
                {
                    known.push(x.clone());
                    return Some(x);
                }
            }
            None
        };
        let ea = ka.first().cloned();
        let mut t_at = ea.as_ref().map_or(f64::NAN, |e| e.t_final);
        let mut kind = "crossing";
        let (mut ext_below, mut ext_above, mut phi_at) = (None, None, None);
        while hi - lo > 1e-4 {
            let mid = 0.5 * (lo + hi);
            let (sa, sb) = (solve(&mut ka, mid), solve(&mut kb, mid));
            let ta = sa.as_ref().map_or(f64::INFINITY, |e| e.t_final);
            let tb = sb.as_ref().map_or(f64::INFINITY, |e| e.t_final);
            if ta.is_infinite() && tb.is_infinite() {
                // Neither structure reaches mid: locate where the lower one ends and the
                // upper one starts, each by bisection of its existence.
                kind = "gap";
                // The last point (to 1e-4 rad) where a structure is certified, going from
                // `good` (certified) towards `bad` (not).
                let edge = |known: &mut Vec<Extremal>, mut good: f64, mut bad: f64| {
                    while (good - bad).abs() > 1e-4 {
                        let m = 0.5 * (good + bad);
                        match solve(known, m) {
                            Some(_) => good = m,
                            None => bad = m,
                        }
                    }
                    good
                };
                let a_lo = edge(&mut ka, lo, mid);
                let b_hi = edge(&mut kb, hi, mid);
                lo = a_lo;
                hi = b_hi;
                let at = |k: &Vec<Extremal>, phi: f64| {
                    k.iter()
                        .find(|e| (e.rest_goal().phi_b - phi).abs() < 1e-12)
                        .map(|e| e.t_final)
                };
                if let (Some(x), Some(y)) = (at(&ka, a_lo), at(&kb, b_hi)) {
                    t_at = 0.5 * (x + y);
                }
                // Where a structure ends by two switches merging, its shortest arc shrinks
                // like sqrt(|phi_b - phi*|): extrapolate that arc's length^2 linearly to
                // zero from the two solutions nearest each end.
                ext_below = shortest_arc_root(&ka, a_lo);
                ext_above = shortest_arc_root(&kb, b_hi);
                if let (Some(x), Some(y)) = (ext_below, ext_above) {
                    if (x - y).abs() < 1e-3 && x > lo - 1e-3 && y < hi + 1e-3 {
                        kind = "transition";
                        phi_at = Some(0.5 * (x + y));
                    }
                }
                break;
            }
            if ta.is_infinite() || tb.is_infinite() {
                kind = "existence";
            }
            t_at = ta.min(tb);
            if ta <= tb {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (fa, fb) = (&self.families[a], &self.families[b]);
        Some(Boundary {
            scope: scope.to_string(),
            phi_b: phi_at.unwrap_or(0.5 * (lo + hi)),
            t_final: t_at,
            below_end_extrapolated: ext_below,
            above_start_extrapolated: ext_above,
            below: fa.structure.to_string(),
            above: fb.structure.to_string(),
            below_type: fa.kind.clone(),
            above_type: fb.kind.clone(),
            below_psi_b: fa.psi_b,
            above_psi_b: fb.psi_b,
            bracket: hi - lo,
            kind: kind.to_string(),
        })
    }
}
