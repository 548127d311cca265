//! What the grid searches share: the search state on the heap and the rule that decides
//! whether a straight joint-space edge keeps the margin from the obstacles.

use crate::base::dynamics::Dynamics;
use crate::plan::common::Setting;
use std::cmp::Ordering;

/// A search state in a min-heap on its cost `f` (ties: the lower state first).
#[derive(PartialEq)]
pub(crate) struct Entry {
    pub f: f64,
    pub state: usize,
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        o.f.total_cmp(&self.f).then(o.state.cmp(&self.state))
    }
}

/// Clearance samples per radian along a segment (the Lipschitz bound covers the gaps).
const SAMPLES_PER_RAD: f64 = 50.0;

/// Lipschitz constant of the link-obstacle clearance in q (m/rad): a point of link k moves
/// at most (the sum of the lengths up to it) times the change of each joint angle before it.
/// By Cauchy-Schwarz, the tip's bound is the norm of the lengths summed outward from
/// each joint: sqrt((l1 + l2)^2 + l2^2) for two links.
pub fn clearance_lipschitz<const N: usize>(chain: &impl Dynamics<N>) -> f64 {
    (0..N)
        .map(|j| chain.link_lengths()[j..].iter().sum::<f64>().powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Whether the straight joint-space segment from `a` to `b` keeps `margin` (m) along its
/// whole length: `clear` at samples every 1/[`SAMPLES_PER_RAD`] rad, `ends` the
/// clearances at `a` and `b` (already known to the caller), each sample less the
/// Lipschitz bound `lip` over half a sample gap.
pub fn segment_keeps_margin<const N: usize>(
    a: [f64; N],
    b: [f64; N],
    ends: [f64; 2],
    margin: f64,
    lip: f64,
    clear: impl Fn([f64; N]) -> f64,
) -> bool {
    let len = (0..N).map(|i| (b[i] - a[i]).powi(2)).sum::<f64>().sqrt();
    let steps = (len * SAMPLES_PER_RAD).ceil().max(1.0) as usize;
    let slack = lip * len / steps as f64 / 2.0;
    ends[0].min(ends[1]) - slack >= margin
        && (1..steps).all(|s| {
            let t = s as f64 / steps as f64;
            clear(std::array::from_fn(|i| a[i] + t * (b[i] - a[i]))) - slack >= margin
        })
}

/// Whether the straight joint-space segment from `a` to `b` keeps the setting's margin
/// (m), by the rule the grid's edges follow.
pub fn segment_clear(setting: &Setting<2>, a: [f64; 2], b: [f64; 2]) -> bool {
    setting.obstacles.is_empty()
        || segment_keeps_margin(
            a,
            b,
            [setting.clearance(a), setting.clearance(b)],
            setting.margin,
            clearance_lipschitz(setting.chain),
            |q| setting.clearance(q),
        )
}
