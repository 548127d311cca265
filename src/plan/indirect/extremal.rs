//! An extremal of the minimum principle, for any chain: a bang-bang motion, its initial
//! costates and the certificate that checks the principle along it.
//!
//! The 2-link arm's extremals are found by shooting ([`super::pmp`], the paper's closed
//! form); those of any chain by fitting the costates to a solved structure
//! ([`super::adjoint`]). Both are this one type; [`Found`] holds what only one method has.

use crate::base::state::State;
use crate::plan::common::structure::{Goal, Structure};
use serde::{Serialize, Serializer};

/// What the minimum principle says about a solution, checked along the trajectory.
#[derive(Clone, Debug, Serialize)]
pub struct Certificate {
    /// max |H(t)| over the grid; H = 0 on a time-optimal extremal.
    pub hamiltonian_max_abs: f64,
    /// max |h_i(t_s)| / max |h_i| at the switches of u_i.
    pub switch_residual_max: f64,
    /// Grid samples where sign(h_i) contradicts u_i = -u_max sign(h_i).
    pub sign_violations: usize,
    /// Samples where |h_i| is below 1e-7 max|h_i| away from a switch (a singular arc).
    pub near_singular_samples: usize,
    /// Sign of h_i matches u_i on every arc, each switch at a zero of h_i.
    pub consistent: bool,
    /// Samples where a joint is outside the model's position limits.
    pub joint_limit_violations: usize,
    /// max |x(T) - goal| (rad, rad/s).
    pub terminal_error: f64,
    /// All checks pass: a feasible extremal of the minimum principle.
    pub optimal: bool,
}

/// A bang-bang extremal of a chain of any number of joints.
#[derive(Clone, Debug, Serialize)]
pub struct Extremal {
    /// `u1=+-,u2=-+,...` in the JSON.
    #[serde(serialize_with = "as_text")]
    pub structure: Structure,
    /// The goal state it reaches (rad, rad/s).
    #[serde(skip)]
    pub goal: State,
    /// Final time (s).
    #[serde(rename = "T")]
    pub t_final: f64,
    /// Switch times per joint (s).
    pub switches: Vec<Vec<f64>>,
    /// Initial costates [p_q, p_q'] (the 2-link shooting's order: [p_phi, p_phi', p_psi,
    /// p_psi']).
    pub p0: Vec<f64>,
    pub certificate: Certificate,
    /// What the method that found it adds.
    #[serde(flatten)]
    pub found: Found,
}

/// How an extremal was found, and what that method alone knows.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Found {
    /// Shooting from the initial costates and T (the 2-link minimum principle).
    Shooting(Shooting),
    /// The costates fitted to a solved structure's switches (any chain).
    Fit(Fit),
}

/// What the 2-link shooting knows about its extremal.
#[derive(Clone, Debug, Serialize)]
pub struct Shooting {
    /// Newton iterations.
    pub iterations: usize,
    /// Steps of the shooting grid.
    pub n_steps: usize,
    /// Shooting Jacobian at the solution, for warm starts of neighbours.
    #[serde(skip)]
    pub jacobian: Option<[[f64; 5]; 5]>,
}

/// What the costate fit knows about its extremal.
#[derive(Clone, Debug, Serialize)]
pub struct Fit {
    /// Switch conditions beyond the 2N - 1 that fix p(0): where positive, the fit is
    /// over-determined and the certificate's switch residual tests it.
    pub redundant_switches: i64,
    /// The RK4 step of the costate fit and of the certificate's propagation (s).
    pub certify_dt_s: f64,
    /// The switching functions h = dH/du (1/(N m)) at t = 0 and after every step of a
    /// propagation at the prediction's steps (t in s, h).
    #[serde(skip)]
    pub switching: Vec<(f64, Vec<f64>)>,
}

impl Extremal {
    /// The 2-link rest goal (phi_b, psi_b) it reaches (rad): the goal's first two angles.
    pub fn rest_goal(&self) -> Goal {
        Goal {
            phi_b: self.goal.q[0],
            psi_b: self.goal.q[1],
        }
    }
    /// The shooting's data, where it was shot.
    pub fn shooting(&self) -> Option<&Shooting> {
        match &self.found {
            Found::Shooting(s) => Some(s),
            Found::Fit(_) => None,
        }
    }
    /// The costate fit's data, where it was fitted.
    pub fn fit(&self) -> Option<&Fit> {
        match &self.found {
            Found::Fit(f) => Some(f),
            Found::Shooting(_) => None,
        }
    }
}

fn as_text<S: Serializer>(s: &Structure, ser: S) -> Result<S::Ok, S::Error> {
    ser.collect_str(s)
}
