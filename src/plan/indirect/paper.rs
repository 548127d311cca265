//! The paper's four printed examples (section 4, figures 1-4), as printed.
//!
//! These are the regression targets and the anchors the planner's continuation starts
//! from; the planner's own digits are the truth (docs/results.md compares them).

use crate::base::schedule::Schedule;

/// One printed example: goal, arc signs and the printed switch times (s).
#[derive(Clone, Debug)]
pub struct PaperExample {
    /// Paper's type number (1-4).
    pub kind: u8,
    /// Target of joint 1 (rad).
    pub phi_b: f64,
    /// Target of joint 2 (rad): 0 or -2 pi.
    pub psi_b: f64,
    /// Arc signs of u1 and u2 (+1: +u_max).
    pub u1: &'static [i8],
    pub u2: &'static [i8],
    /// Printed switch times of u1 and u2 (s); "T/2" is resolved with the printed T.
    pub switches_u1: Vec<f64>,
    pub switches_u2: Vec<f64>,
    /// Printed final time (s).
    pub t_final: f64,
}

impl PaperExample {
    /// The printed schedule with the arm's limits (N m).
    pub fn printed_schedule(&self, umax: &[f64]) -> Schedule {
        Schedule::bang_bang(
            self.t_final,
            &[self.switches_u1.clone(), self.switches_u2.clone()],
            &[self.u1[0] as f64, self.u2[0] as f64],
            umax,
        )
        .expect("the printed schedules are well formed")
    }
}

/// The four examples of figures 1-4. Figure captions write psi_b for phi_b and "7/2"
/// for T/2 (OCR); those misprints are resolved here.
pub fn examples() -> Vec<PaperExample> {
    let tau = std::f64::consts::TAU;
    vec![
        PaperExample {
            kind: 1,
            phi_b: 0.979,
            psi_b: 0.0,
            u1: &[1, -1],
            u2: &[-1, 1, -1],
            switches_u1: vec![0.5425],
            switches_u2: vec![0.088, 0.588],
            t_final: 1.085,
        },
        PaperExample {
            kind: 2,
            phi_b: 0.981,
            psi_b: 0.0,
            u1: &[1, -1, 1],
            u2: &[-1, 1, -1],
            switches_u1: vec![0.513, 1.056],
            switches_u2: vec![0.113, 0.634],
            t_final: 1.085,
        },
        PaperExample {
            kind: 3,
            phi_b: 0.76,
            psi_b: -tau,
            u1: &[1, -1, 1, -1],
            u2: &[-1, 1],
            switches_u1: vec![0.190, 0.9755 / 2.0, 0.785],
            switches_u2: vec![0.9755 / 2.0],
            t_final: 0.9755,
        },
        PaperExample {
            kind: 4,
            phi_b: std::f64::consts::PI,
            psi_b: -tau,
            u1: &[1, -1],
            u2: &[-1, 1, -1, 1],
            switches_u1: vec![1.252 / 2.0],
            switches_u2: vec![0.278, 1.252 / 2.0, 0.974],
            t_final: 1.252,
        },
    ]
}
