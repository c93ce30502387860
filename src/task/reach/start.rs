//! The reaching task's start pose and DMP goal, checked against the arm's joint limits.
//!
//! A locked joint (lower = upper with position limits enforced: a stuck joint of a damaged arm)
//! starts at its lock angle whatever `start_pose` or `start_angle` say, and its default goal is
//! the lock angle too, so that its DMP starts and ends where the joint is; otherwise every stuck
//! arm would be a start outside its limits.

use crate::robot::{PlanarChain, PlanarJoint, SimConfig};
use crate::{Error, Result};

use super::ReachTaskConfig;

/// The angle a joint is locked at: `Some` when position limits are enforced and its limits
/// are equal (and finite).
pub(super) fn lock_angle(joint: &PlanarJoint, sim: &SimConfig) -> Option<f64> {
    let l = &joint.limits;
    (sim.enforce_position_limits && l.lower == l.upper && l.lower.is_finite()).then_some(l.lower)
}

/// Where an episode starts and what its DMP aims for.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct StartAndGoal {
    /// The start pose before the context is added to joint 1, locked joints at their lock.
    pub start: Vec<f64>,
    /// Whether joint 1 is locked (the context then moves nothing).
    pub first_joint_locked: bool,
    /// The DMP goal.
    pub goal: Vec<f64>,
}

impl StartAndGoal {
    /// The start pose and goal of `config` on `chain`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a `start_pose` or `goal` without one entry per joint.
    pub fn new(chain: &PlanarChain, config: &ReachTaskConfig) -> Result<Self> {
        let dof = chain.dof();
        let mut start = if config.start_pose.is_empty() {
            let mut q = vec![0.0; dof];
            q[0] = config.start_angle;
            q
        } else if config.start_pose.len() == dof {
            config.start_pose.clone()
        } else {
            return Err(Error::invalid(
                "start_pose",
                format!("{:?}", config.start_pose),
                format!("one entry per joint ({dof}) or empty"),
            ));
        };
        let default_goal = config.goal.is_empty();
        let mut goal = if default_goal {
            vec![0.0; dof]
        } else if config.goal.len() == dof {
            config.goal.clone()
        } else {
            return Err(Error::invalid(
                "goal",
                format!("{:?}", config.goal),
                format!("one entry per joint ({dof}) or empty"),
            ));
        };
        let mut first_joint_locked = false;
        for (i, joint) in chain.joints().iter().enumerate() {
            if let Some(angle) = lock_angle(joint, &config.sim) {
                start[i] = angle;
                if default_goal {
                    goal[i] = angle;
                }
                first_joint_locked |= i == 0;
            }
        }
        Ok(Self {
            start,
            first_joint_locked,
            goal,
        })
    }

    /// q₀(s): the start pose with the context added to joint 1 (unless it is locked).
    pub fn at(&self, s: f64) -> Vec<f64> {
        let mut q = self.start.clone();
        if !self.first_joint_locked {
            q[0] += s;
        }
        q
    }

    /// The start poses over the context range against the joint limits (an error), locked
    /// joints and a goal beyond a limit (warnings).
    ///
    /// # Errors
    /// [`Error::StartOutsideLimits`] naming the first joint whose start can leave its limits.
    pub fn check(&self, chain: &PlanarChain, config: &ReachTaskConfig) -> Result<Vec<String>> {
        let (lo, hi) = config.context_range;
        let mut warnings = Vec::new();
        for (i, joint) in chain.joints().iter().enumerate() {
            let l = &joint.limits;
            if lock_angle(joint, &config.sim).is_some() {
                warnings.push(format!(
                    "joint `{}` is locked (lower = upper = {}): the reaching task cannot move it",
                    joint.name, l.lower
                ));
            } else {
                // Joint 1 sweeps the context range, the others sit at their start.
                let start = if i == 0 {
                    [self.start[0] + lo, self.start[0] + hi]
                } else {
                    [self.start[i]; 2]
                };
                if start[0] < l.lower || start[1] > l.upper {
                    return Err(Error::StartOutsideLimits {
                        joint: joint.name.clone(),
                        start,
                        limits: [l.lower, l.upper],
                    });
                }
            }
            if !(l.lower..=l.upper).contains(&self.goal[i]) {
                warnings.push(format!(
                    "the goal of joint `{}` ({}) is outside its limits [{}, {}]: the arm stops at the limit",
                    joint.name, self.goal[i], l.lower, l.upper
                ));
            }
        }
        Ok(warnings)
    }
}
