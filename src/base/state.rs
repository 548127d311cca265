//! The state of a chain: joint angles and rates.
//!
//! One type for every joint count. Its storage is `[f64; N]` where the count is known
//! when the code is compiled (the planners, `State<[f64; N]>`) and `Vec<f64>` where a
//! scenario file sets it (the engines, the checks and the outcome, plain `State`).

use serde::Serialize;

/// Joint angles `q` (rad) and rates `qd` (rad/s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct State<V = Vec<f64>> {
    pub q: V,
    pub qd: V,
}

/// The storage of a joint vector: a fixed array or a `Vec`.
pub trait Joints: AsRef<[f64]> + Clone {
    /// The same length, every entry zero.
    fn zeros_like(&self) -> Self;
}

impl<const N: usize> Joints for [f64; N] {
    fn zeros_like(&self) -> Self {
        [0.0; N]
    }
}

impl Joints for Vec<f64> {
    fn zeros_like(&self) -> Self {
        vec![0.0; self.len()]
    }
}

impl<V: Joints> State<V> {
    /// At rest at `q`.
    pub fn rest(q: V) -> Self {
        let qd = q.zeros_like();
        State { q, qd }
    }
    /// The paper's order: [q1, q1', q2, q2', ...] (for the 2-link arm [phi, phi', psi, psi']).
    pub fn interleaved(&self) -> Vec<f64> {
        let (q, qd) = (self.q.as_ref(), self.qd.as_ref());
        q.iter().zip(qd).flat_map(|(a, b)| [*a, *b]).collect()
    }
    /// Max abs difference of all components.
    pub fn max_abs_diff<W: Joints>(&self, o: &State<W>) -> f64 {
        self.interleaved()
            .iter()
            .zip(o.interleaved())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }
    /// The same state with the joint count read at run time.
    pub fn to_dynamic(&self) -> State {
        State {
            q: self.q.as_ref().to_vec(),
            qd: self.qd.as_ref().to_vec(),
        }
    }
}

impl State {
    /// At rest at `q`, the joint count read at run time.
    pub fn at_rest(q: &[f64]) -> Self {
        State::rest(q.to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_and_dynamic_storage_agree() {
        let fixed = State {
            q: [0.5, -1.0],
            qd: [2.0, 3.0],
        };
        let dynamic = fixed.to_dynamic();
        assert_eq!(dynamic.interleaved(), vec![0.5, 2.0, -1.0, 3.0]);
        assert_eq!(fixed.max_abs_diff(&dynamic), 0.0);
        assert_eq!(State::rest(vec![1.0, 2.0]).qd, vec![0.0, 0.0]);
        assert_eq!(
            State::rest([1.0]).max_abs_diff(&State::rest(vec![1.5])),
            0.5
        );
    }
}
