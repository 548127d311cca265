//! The structure of a motion of a chain of any number of joints: the bang-bang arcs of
//! each torque and the contacts with the obstacles, and the schedule they make.

use crate::base::dynamics::Dynamics;
use crate::base::schedule::Schedule;
use crate::error::Result;
use crate::plan::common::structure::Structure;
use serde::Serialize;

/// Arcs of one joint's torque: +1 / -1 at the upper / lower limit, 0 for a non-bang
/// (singular or boundary) arc, and the times between them (s).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointArcs {
    pub signs: Vec<i8>,
    pub switches: Vec<f64>,
}

/// What kind of contact a link makes with an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactKind {
    /// The clearance reaches the margin at one instant.
    Touch,
    /// The clearance stays at the margin over an interval.
    BoundaryArc,
}

/// A contact of the motion with an obstacle.
#[derive(Clone, Debug, Serialize)]
pub struct Contact {
    /// Time of the touch, or the start of a boundary arc (s).
    pub time: f64,
    /// The end of a boundary arc (s); equal to `time` for a touch.
    pub until: f64,
    /// The link (1-based, as u1..un) and the obstacle (0-based, as in the scenario file).
    pub link: usize,
    pub obstacle: usize,
    pub kind: ContactKind,
    /// The clearance constraint's multiplier (>= 0 on a true contact), summed over the
    /// contact's samples (s/m: how much T would fall per metre of margin given up).
    pub multiplier: f64,
}

/// What holds a non-bang arc of a torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ArcKind {
    /// The joint rides a position limit: q = limit, q' = 0, and its torque keeps q'' = 0.
    JointLimit,
    /// A link rides an obstacle at the margin over the arc.
    Clearance,
    /// No active constraint was found on the arc, and it is not solved.
    Unresolved,
}

impl ArcKind {
    /// Its name in the JSON reports.
    pub fn name(self) -> &'static str {
        match self {
            ArcKind::JointLimit => "joint_limit",
            ArcKind::Clearance => "clearance",
            ArcKind::Unresolved => "unresolved",
        }
    }
}

/// A non-bang arc of one joint's torque: what holds it, and whether the plan solves it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SmoothArc {
    pub kind: ArcKind,
    /// The joint (1-based, as u1..un).
    pub joint: usize,
    /// Which of the joint's arcs it is (index into its signs).
    #[serde(skip)]
    pub index: usize,
    /// Where the arc starts and ends (s).
    #[serde(rename = "start_s")]
    pub start: f64,
    #[serde(rename = "end_s")]
    pub end: f64,
    /// The constraint it rides, or why it is unresolved, in words.
    pub constraint: String,
    /// The plan's torque on this arc comes from the constraint, solved with exact entry
    /// and exit times; false where the direct solution's torques are the plan.
    pub solved: bool,
    /// How the plan's torque on the arc was found: `exact` (solved as above),
    /// `regularised` (the direct solve with a torque-rate penalty, smooth but not exact)
    /// or `direct` (the direct solution's own torques).
    pub solved_by: &'static str,
}

impl SmoothArc {
    /// Whether instant `t` (s) lies in the arc's span, its ends included.
    pub fn spans(&self, t: f64) -> bool {
        t >= self.start && t <= self.end
    }
}

/// The arcs and contacts of a direct solution: its [`Structure`] with the switch times,
/// and what holds each non-bang arc.
#[derive(Clone, Debug)]
pub struct Arcs {
    pub joints: Vec<JointArcs>,
    pub contacts: Vec<Contact>,
    /// Every non-bang arc, in the order of the joints and of their arcs.
    pub smooth: Vec<SmoothArc>,
    /// The joint-limit arcs among them, as the exact solve holds them.
    pub holds: Vec<crate::plan::common::hold::Hold>,
}

impl Arcs {
    /// The arc signs of every joint.
    pub fn structure(&self) -> Structure {
        Structure {
            u: self.joints.iter().map(|j| j.signs.clone()).collect(),
        }
    }
    /// Every arc at a limit.
    pub fn bang_bang(&self) -> bool {
        self.structure().bang_bang()
    }
    /// Every arc at a limit or on a joint limit (each of those has its hold).
    pub fn bang_bang_or_held(&self) -> bool {
        self.smooth.iter().all(|a| a.kind == ArcKind::JointLimit)
    }
    /// Every contact a touch point.
    pub fn touches_only(&self) -> bool {
        self.contacts.iter().all(|c| c.kind == ContactKind::Touch)
    }
    /// `u1=+-+-,u2=-+` (`~` marks a non-bang arc).
    pub fn describe(&self) -> String {
        self.structure().to_string()
    }
}

/// `joints`' arc signs with new switch times (s), one list per joint.
pub fn with_switches(joints: &[JointArcs], switches: &[Vec<f64>]) -> Vec<JointArcs> {
    joints
        .iter()
        .zip(switches)
        .map(|(j, sw)| JointArcs {
            signs: j.signs.clone(),
            switches: sw.clone(),
        })
        .collect()
}

/// The bang-bang schedule of `joints` (all arcs at a limit) ending at `t_final` (s).
pub fn bang_bang_schedule<const N: usize>(
    chain: &impl Dynamics<N>,
    joints: &[JointArcs],
    t_final: f64,
) -> Result<Schedule> {
    let first: Vec<f64> = joints.iter().map(|j| j.signs[0] as f64).collect();
    let switches: Vec<Vec<f64>> = joints.iter().map(|j| j.switches.clone()).collect();
    Schedule::bang_bang(t_final, &switches, &first, &chain.torque_limits())
}

#[cfg(test)]
mod tests {
    use super::ArcKind;

    #[test]
    fn an_arc_kind_is_named_as_in_the_json() {
        for k in [ArcKind::JointLimit, ArcKind::Clearance, ArcKind::Unresolved] {
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
    }
}
