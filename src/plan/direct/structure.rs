//! The structure of a converged direct solution: [`extract`] reads the bang-bang arcs of
//! each torque and the contacts with the obstacles off a [`DirectSolution`]: touch
//! points, where a clearance constraint is active at an isolated instant, and boundary
//! arcs, where it stays active. Each non-bang arc of a torque is classified by the
//! constraint it rides ([`classify`]). Where the torques are bang-bang or held on joint
//! limits and the contacts are touch points,
//! [`crate::plan::direct::exact::solve_touches`] pins them down exactly.

use crate::plan::common::arcs::{ArcKind, Arcs, Contact, ContactKind, JointArcs, SmoothArc};
use crate::plan::common::hold::{Hold, HOLD_BUFFER_RAD};
use crate::plan::direct::{DirectSolution, JOINT_LIMIT_BUFFER_RAD, SATURATED};

/// A stretch of intervals with the same class: (class, start, end, integral of the
/// scaled torque (s), intervals).
type Run = (i8, f64, f64, f64, usize);

/// Arcs shorter than this fraction of T, or of at most [`SWITCH_INTERVALS`] intervals,
/// between two arcs at a limit (or between the start or the end and one), hold a
/// switch; longer ones are non-bang arcs. After refinement a switch sits in one interval
/// of at most T / 40 / 4^r (r rounds), and non-bang arcs last longer (global_around:
/// none).
const SWITCH_SPAN: f64 = 0.01;

/// On a coarse mesh a switch smears over one or two intervals longer than
/// [`SWITCH_SPAN`] T (the 6-link chain's first mesh of 40 intervals: every switch but
/// u1's). A non-bang arc that short is read as a switch too; the exact solve and the
/// certificate then fail on it, and the refined mesh, which cuts such an arc's ends in
/// four, reads it as an arc.
const SWITCH_INTERVALS: usize = 2;

/// The arcs of joint `j` from the scaled torques of each interval.
fn joint_arcs<const N: usize>(s: &DirectSolution<N>, j: usize) -> JointArcs {
    let times = s.times();
    let t_final = s.t_final;
    let mut runs: Vec<Run> = vec![];
    for (k, v) in s.scaled.iter().enumerate() {
        let v = v[j];
        let class = if v >= 1.0 - SATURATED {
            1
        } else if v <= -1.0 + SATURATED {
            -1
        } else {
            0
        };
        let (a, b) = (times[k], times[k + 1]);
        match runs.last_mut() {
            Some(r) if r.0 == class => {
                r.2 = b;
                r.3 += v * (b - a);
                r.4 += 1;
            }
            _ => runs.push((class, a, b, v * (b - a), 1)),
        }
    }
    let mut out = JointArcs::default();
    let push = |out: &mut JointArcs, sign: i8, at: f64| {
        if out.signs.last() == Some(&sign) {
            return;
        }
        if !out.signs.is_empty() {
            out.switches.push(at);
        }
        out.signs.push(sign);
    };
    for (i, &(class, a, b, integral, count)) in runs.iter().enumerate() {
        if class != 0 {
            push(&mut out, class, a);
            continue;
        }
        let before = i.checked_sub(1).map(|p| runs[p].0);
        let after = runs.get(i + 1).map(|r| r.0);
        if b - a > SWITCH_SPAN * t_final && count > SWITCH_INTERVALS {
            push(&mut out, 0, a);
            continue;
        }
        // A short stretch off the limits: where the torque's integral puts the switch.
        match (before, after) {
            (Some(x), Some(y)) if x != y => {
                let (x, y) = (x as f64, y as f64);
                let tau = (integral - y * b + x * a) / (x - y);
                out.switches.push(tau.clamp(a, b));
                out.signs.push(y as i8);
            }
            (Some(x), Some(_)) => {
                // The same limit on both sides: a blip of the other sign, centred.
                let x = x as f64;
                let d = (x * (b - a) - integral) / (2.0 * x);
                if d > 1e-9 * t_final {
                    let c = 0.5 * (a + b);
                    out.switches.push(c - 0.5 * d);
                    out.signs.push(-x as i8);
                    out.switches.push(c + 0.5 * d);
                    out.signs.push(x as i8);
                }
            }
            (None, Some(y)) => {
                // At the start: a first arc of the other sign, of length d.
                let y = y as f64;
                let d = (y * (b - a) - integral) / (2.0 * y);
                if d > 1e-9 * t_final {
                    out.signs.push(-y as i8);
                }
                // The switch into y at a + d (none where the first arc is y's).
                push(&mut out, y as i8, a + d);
            }
            (Some(x), None) => {
                let x = x as f64;
                let d = (x * (b - a) - integral) / (2.0 * x);
                if d > 1e-9 * t_final {
                    out.switches.push(b - d);
                    out.signs.push(-x as i8);
                }
            }
            (None, None) => push(&mut out, 0, a),
        }
    }
    out
}

/// Boundary-arc threshold: an active stretch of a clearance constraint longer than this
/// fraction of T is a boundary arc, shorter a touch point.
const TOUCH_SPAN: f64 = 0.01;

/// The contacts: for each link-obstacle pair, the maximal runs of samples (in time) whose
/// multiplier exceeds 1e-6 of the largest and whose clearance is within 1e-6 m of the
/// margin.
fn contacts<const N: usize>(s: &DirectSolution<N>, margin: f64) -> Vec<Contact> {
    let biggest = s.samples.iter().fold(0.0f64, |m, c| m.max(c.multiplier));
    let mut pairs: Vec<(usize, usize)> = s.samples.iter().map(|c| (c.link, c.obstacle)).collect();
    pairs.sort();
    pairs.dedup();
    let mut out = vec![];
    for (link, obstacle) in pairs {
        let mut mine: Vec<&crate::plan::direct::ClearanceSample> = s
            .samples
            .iter()
            .filter(|c| c.link == link && c.obstacle == obstacle)
            .collect();
        mine.sort_by(|a, b| a.t.total_cmp(&b.t));
        let active = |c: &crate::plan::direct::ClearanceSample| {
            biggest > 0.0 && c.multiplier > 1e-6 * biggest && c.clearance <= margin + 1e-6
        };
        let mut k = 0;
        while k < mine.len() {
            if !active(mine[k]) {
                k += 1;
                continue;
            }
            let start = k;
            while k < mine.len() && active(mine[k]) {
                k += 1;
            }
            let run = &mine[start..k];
            let (t0, t1) = (run[0].t, run[run.len() - 1].t);
            let total: f64 = run.iter().map(|c| c.multiplier).sum();
            let kind = if t1 - t0 > TOUCH_SPAN * s.t_final {
                ContactKind::BoundaryArc
            } else {
                ContactKind::Touch
            };
            let time = if kind == ContactKind::Touch {
                run.iter().map(|c| c.multiplier * c.t).sum::<f64>() / total
            } else {
                t0
            };
            out.push(Contact {
                time,
                until: if kind == ContactKind::Touch { time } else { t1 },
                link: link + 1,
                obstacle,
                kind,
                multiplier: total,
            });
        }
    }
    out.sort_by(|a, b| a.time.total_cmp(&b.time));
    out
}

/// A node on a joint's bound: within this of the node bound (rad), the limit less
/// JOINT_LIMIT_BUFFER_RAD. Where the optimum rides a limit, the direct solution's nodes
/// chatter beside the bound: 3e-8 to 5e-6 below it, with strays to 4.6e-5
/// (arm3_global_discs, 232 intervals, measured with the bound 2e-3 inside).
const ON_BOUND_RAD: f64 = 1e-4;

/// What holds each non-bang arc of `joints`: a joint limit where at least half of the
/// nodes inside the arc (two at least) sit on the node bound of one limit, a clearance
/// where a clearance boundary arc overlaps it, else unresolved. A joint-limit arc becomes
/// a [`Hold`] at the limit less [`HOLD_BUFFER_RAD`], and its joint's blips beside it are
/// dropped ([`without_blips`]).
pub fn classify<const N: usize>(
    s: &DirectSolution<N>,
    joints: &mut [JointArcs],
    contacts: &[Contact],
    limits: &[[f64; 2]; N],
) -> (Vec<SmoothArc>, Vec<Hold>) {
    let times = s.times();
    let mut smooth = vec![];
    let mut holds = vec![];
    for (j, arcs) in joints.iter_mut().enumerate() {
        // (kind, constraint, held position) of each non-bang arc, in order.
        let mut found: Vec<(ArcKind, String, Option<f64>)> = vec![];
        for (a, &sign) in arcs.signs.iter().enumerate() {
            if sign != 0 {
                continue;
            }
            let (start, end) = arc_span(arcs, a, s.t_final);
            let inside: Vec<f64> = times
                .iter()
                .zip(&s.nodes)
                .filter(|(t, _)| **t >= start && **t <= end)
                .map(|(_, x)| x.q[j])
                .collect();
            let [lo, hi] = limits[j];
            let on = |bound: f64| {
                let n = inside
                    .iter()
                    .filter(|q| (**q - bound).abs() <= ON_BOUND_RAD)
                    .count();
                bound.is_finite() && n >= 2 && 2 * n >= inside.len()
            };
            let riding = contacts
                .iter()
                .find(|c| c.kind == ContactKind::BoundaryArc && c.time < end && c.until > start);
            let side = if on(hi - JOINT_LIMIT_BUFFER_RAD) {
                Some((hi, "upper", hi - HOLD_BUFFER_RAD))
            } else if on(lo + JOINT_LIMIT_BUFFER_RAD) {
                Some((lo, "lower", lo + HOLD_BUFFER_RAD))
            } else {
                None
            };
            found.push(if let Some((limit, side, at)) = side {
                (
                    ArcKind::JointLimit,
                    format!(
                        "q{} on its {side} limit {limit} rad (held at {at} rad)",
                        j + 1
                    ),
                    Some(at),
                )
            } else if let Some(c) = riding {
                (
                    ArcKind::Clearance,
                    format!(
                        "link {} at the margin from obstacle {} from {:.6} to {:.6} s",
                        c.link, c.obstacle, c.time, c.until
                    ),
                    None,
                )
            } else {
                (
                    ArcKind::Unresolved,
                    "no joint limit or clearance is active over the arc (a singular arc is \
                     not solved)"
                        .into(),
                    None,
                )
            });
        }
        let held: Vec<bool> = found.iter().map(|f| f.2.is_some()).collect();
        if held.iter().any(|&h| h) {
            let (cleaned, kept) = without_blips(arcs, &held, s.t_final);
            *arcs = cleaned;
            let mut all = found.into_iter().map(Some).collect::<Vec<_>>();
            found = kept.iter().filter_map(|&k| all[k].take()).collect();
        }
        let zeros = arcs.signs.iter().enumerate().filter(|(_, &x)| x == 0);
        for ((a, _), (kind, constraint, at)) in zeros.zip(found) {
            let (start, end) = arc_span(arcs, a, s.t_final);
            if let Some(at_rad) = at {
                holds.push(Hold {
                    joint: j,
                    arc: a,
                    at_rad,
                });
            }
            smooth.push(SmoothArc {
                kind,
                joint: j + 1,
                index: a,
                start,
                end,
                constraint,
                solved: false,
                solved_by: "direct",
            });
        }
    }
    (smooth, holds)
}

/// Start and end of arc `a` of `arcs` (s).
fn arc_span(arcs: &JointArcs, a: usize, t_final: f64) -> (f64, f64) {
    let start = if a == 0 { 0.0 } else { arcs.switches[a - 1] };
    (start, arcs.switches.get(a).copied().unwrap_or(t_final))
}

/// `arcs` without the blips beside its held arcs (`held`: which of its non-bang arcs
/// are): a bang arc shorter than [`SWITCH_SPAN`] T within 2 [`SWITCH_SPAN`] T of a held
/// arc, between it and a bang arc (merged, the switch at the blip's middle), between two
/// arcs of the same sign or between two held arcs (the three merged). Returns the arcs and
/// which of the original non-bang arcs each of theirs is. Around a joint limit the direct solution
/// chatters into such blips (arm3_optimal_free: + for 1.1 ms, 2.4 ms after the arc;
/// arm3_optimal_discs: + for 0.3 ms on either side), and the exact solve with them
/// stalls where they would shrink to nothing (200 iterations, dual infeasibility 3e-6).
fn without_blips(arcs: &JointArcs, held: &[bool], t_final: f64) -> (JointArcs, Vec<usize>) {
    let mut a = arcs.clone();
    let short = SWITCH_SPAN * t_final;
    // Which of the original non-bang arcs each of `a`'s is.
    let mut origin: Vec<usize> = (0..held.len()).collect();
    let zero_at = |a: &JointArcs, i: usize| a.signs[..i].iter().filter(|&&x| x == 0).count();
    let near_hold = |a: &JointArcs, origin: &[usize], k: usize| {
        let (s0, s1) = arc_span(a, k, t_final);
        (0..a.signs.len()).any(|i| {
            let (h0, h1) = arc_span(a, i, t_final);
            a.signs[i] == 0
                && held[origin[zero_at(a, i)]]
                && s0 <= h1 + 2.0 * short
                && s1 >= h0 - 2.0 * short
        })
    };
    loop {
        let n = a.signs.len();
        let blip = (1..n.saturating_sub(1)).find(|&k| {
            let (s0, s1) = arc_span(&a, k, t_final);
            a.signs[k] != 0 && s1 - s0 < short && near_hold(&a, &origin, k)
        });
        let Some(k) = blip else {
            return (a, origin);
        };
        let (before, after) = (a.signs[k - 1], a.signs[k + 1]);
        let both_held = before == 0
            && after == 0
            && held[origin[zero_at(&a, k - 1)]]
            && held[origin[zero_at(&a, k + 1)]];
        if (before != 0 && before == after) || both_held {
            if both_held {
                origin.remove(zero_at(&a, k + 1));
            }
            a.signs.drain(k..=k + 1);
            a.switches.drain(k - 1..=k);
        } else {
            let mid = 0.5 * (a.switches[k - 1] + a.switches[k]);
            a.signs.remove(k);
            a.switches.remove(k);
            a.switches[k - 1] = mid;
        }
    }
}

/// The arcs and contacts of a direct solution (`margin`: the clearance it was solved
/// for, m; `limits`: the joints' position limits, rad).
pub fn extract<const N: usize>(s: &DirectSolution<N>, margin: f64, limits: &[[f64; 2]; N]) -> Arcs {
    let mut joints: Vec<JointArcs> = (0..N).map(|j| joint_arcs(s, j)).collect();
    let contacts = contacts(s, margin);
    let (smooth, holds) = classify(s, &mut joints, &contacts, limits);
    Arcs {
        joints,
        contacts,
        smooth,
        holds,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::schedule::Schedule;
    use crate::nlp;
    use crate::plan::common::replay::dense_check;
    use crate::plan::common::State;
    use crate::plan::direct::{ClearanceSample, Mesh};

    /// A direct solution on `k` equal intervals of T = 1 s with the given scaled torques
    /// of one joint and clearance samples (t, clearance, multiplier) of link 2.
    fn solution(v: &[f64], samples: &[(f64, f64, f64)]) -> DirectSolution<1> {
        let k = v.len();
        DirectSolution {
            t_final: 1.0,
            mesh: Mesh {
                fractions: vec![1.0 / k as f64; k],
                substeps: vec![1; k],
            },
            nodes: vec![State::rest([0.0]); k + 1],
            torques: v.iter().map(|x| [*x]).collect(),
            scaled: v.iter().map(|x| [*x]).collect(),
            samples: samples
                .iter()
                .map(|&(t, clearance, multiplier)| ClearanceSample {
                    t,
                    link: 1,
                    obstacle: 0,
                    clearance,
                    multiplier,
                })
                .collect(),
            nlp: nlp::Solution::default(),
            solve_s: 0.0,
        }
    }

    #[test]
    fn a_switch_inside_an_interval_sits_where_the_torque_integral_puts_it() {
        // 200 intervals of 5 ms; interval 80 holds v = 0.2: a + to - switch 60 % into it.
        let mut v = vec![1.0; 80];
        v.push(0.2);
        v.extend(vec![-1.0; 119]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![1, -1]);
        assert!(
            (a.switches[0] - (0.4 + 0.6 * 0.005)).abs() < 1e-15,
            "{:?}",
            a.switches
        );
        // A long stretch off the limits (10 % of T) is a non-bang arc.
        let mut v = vec![1.0; 80];
        v.extend(vec![0.3; 20]);
        v.extend(vec![-1.0; 100]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![1, 0, -1]);
        assert!((a.switches[0] - 0.4).abs() < 1e-12 && (a.switches[1] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_switch_smeared_over_two_coarse_intervals_is_one_switch() {
        // 40 intervals of 25 ms (each longer than SWITCH_SPAN T): two intervals off the
        // limits between + and - hold one switch where the integral puts it.
        let mut v = vec![1.0; 10];
        v.extend([0.5, -0.7]);
        v.extend(vec![-1.0; 28]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![1, -1]);
        // The integral over [0.25, 0.30] is 0.025 * (0.5 - 0.7) = -0.005: + for 0.0225 s.
        assert!((a.switches[0] - 0.2725).abs() < 1e-12, "{:?}", a.switches);
        // Three such intervals are a non-bang arc.
        let mut v = vec![1.0; 10];
        v.extend([0.5, 0.0, -0.7]);
        v.extend(vec![-1.0; 27]);
        assert_eq!(joint_arcs(&solution(&v, &[]), 0).signs, vec![1, 0, -1]);
    }

    #[test]
    fn a_replay_that_is_not_finite_is_infinitely_far_from_the_goal() {
        let chain = crate::base::model::ArmSpec::geering().chain::<2>().unwrap();
        let sched = Schedule::bang_bang(0.1, &[vec![], vec![]], &[1.0, -1.0], &chain.umax).unwrap();
        let start = State::rest([0.0, 0.0]);
        let near = dense_check(&chain, &[], &[], &sched, start, start, 1e-3);
        assert!(near.terminal_error.is_finite() && near.terminal_error > 0.0);
        // A NaN anywhere in the end state (here through the goal) fails every limit.
        let goal = State::rest([f64::NAN, 0.0]);
        let d = dense_check(&chain, &[], &[], &sched, start, goal, 1e-3);
        assert_eq!(d.terminal_error, f64::INFINITY);
    }

    #[test]
    fn a_first_interval_off_its_limit_starts_with_the_other_sign_and_one_switch() {
        // The first interval at 0.5 before +: - for a quarter of it, then + (one switch;
        // it was counted twice).
        let mut v = vec![0.5];
        v.extend(vec![1.0; 99]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![-1, 1]);
        assert_eq!(a.switches.len(), 1, "{:?}", a.switches);
        assert!((a.switches[0] - 0.0025).abs() < 1e-15, "{:?}", a.switches);
    }

    #[test]
    fn blips_beside_a_held_arc_merge_and_others_stay() {
        // arm3_optimal_discs' wrist on 40 intervals of T = 0.35 s: + - [+ 0.3 ms] ~
        // [+ 0.2 ms] - + - +, the short + arcs chatter beside the limit.
        let t = 0.35;
        let arcs = JointArcs {
            signs: vec![1, -1, 1, 0, 1, -1, 1, -1, 1],
            switches: vec![0.066, 0.1400, 0.1403, 0.2050, 0.2052, 0.279, 0.304, 0.326],
        };
        let (a, kept) = without_blips(&arcs, &[true], t);
        assert_eq!(kept, vec![0]);
        assert_eq!(a.signs, vec![1, -1, 0, -1, 1, -1, 1]);
        // Each merged switch sits at its blip's middle.
        let want = [0.066, 0.14015, 0.2051, 0.279, 0.304, 0.326];
        for (x, y) in a.switches.iter().zip(want) {
            assert!((x - y).abs() < 1e-12, "{:?}", a.switches);
        }
        // arm3_optimal_free's: - for 2.4 ms after the arc, then + for 1.1 ms. Both are
        // shorter than 1 % of T and merge into the arc in turn, its exit at the middle of
        // the second.
        let arcs = JointArcs {
            signs: vec![1, -1, 0, -1, 1, -1, 1],
            switches: vec![0.0663, 0.1503, 0.1693, 0.1717, 0.1728, 0.2661],
        };
        let (a, _) = without_blips(&arcs, &[true], 0.315);
        assert_eq!(a.signs, vec![1, -1, 0, -1, 1]);
        let want = [
            0.0663,
            0.1503,
            0.5 * (0.5 * (0.1693 + 0.1717) + 0.1728),
            0.2661,
        ];
        for (x, y) in a.switches.iter().zip(want) {
            assert!((x - y).abs() < 1e-12, "{:?}", a.switches);
        }
        // Not beside a held arc (an unresolved one), or far from it: kept.
        assert_eq!(without_blips(&arcs, &[false], 0.315).0, arcs);
        let far = JointArcs {
            signs: vec![1, -1, 0, -1, 1, -1, 1],
            switches: vec![0.0663, 0.1503, 0.1693, 0.2300, 0.2311, 0.2661],
        };
        assert_eq!(without_blips(&far, &[true], 0.315).0, far);
        // Two held arcs with a blip between: one arc.
        let two = JointArcs {
            signs: vec![1, -1, 0, 1, 0, -1, 1],
            switches: vec![0.0663, 0.1503, 0.1693, 0.1700, 0.1900, 0.2661],
        };
        let (a, kept) = without_blips(&two, &[true, true], 0.315);
        assert_eq!(a.signs, vec![1, -1, 0, -1, 1]);
        assert_eq!(a.switches, vec![0.0663, 0.1503, 0.1900, 0.2661]);
        assert_eq!(kept, vec![0]);
    }

    #[test]
    fn an_isolated_active_stretch_is_a_touch_and_a_long_one_a_boundary_arc() {
        let v = vec![1.0; 100];
        let margin = 0.01;
        let mut smp: Vec<(f64, f64, f64)> =
            (0..100).map(|i| (i as f64 / 100.0, 0.05, 0.0)).collect();
        // Two adjacent samples at the margin with multipliers: a touch between them,
        // at the multiplier-weighted time.
        smp[40] = (0.40, margin, 0.3);
        smp[41] = (0.41, margin, 0.1);
        let c = contacts(&solution(&v, &smp), margin);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].kind, ContactKind::Touch);
        assert!((c[0].time - 0.4025).abs() < 1e-12, "{}", c[0].time);
        assert_eq!((c[0].link, c[0].obstacle), (2, 0));
        // Active from 0.60 to 0.70: a boundary arc of 10 % of T.
        for s in &mut smp[60..=70] {
            (s.1, s.2) = (margin, 0.05);
        }
        let c = contacts(&solution(&v, &smp), margin);
        assert_eq!(c.len(), 2);
        assert_eq!(c[1].kind, ContactKind::BoundaryArc);
        assert_eq!((c[1].time, c[1].until), (0.6, 0.7));
        // A sample at the margin whose multiplier is zero holds nothing: no contact.
        let mut quiet = smp.clone();
        for s in &mut quiet {
            s.2 = 0.0;
        }
        quiet[0].2 = 1e-3;
        quiet[0].1 = 0.05;
        assert!(contacts(&solution(&v, &quiet), margin).is_empty());
    }
}
