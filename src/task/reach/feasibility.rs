//! Whether a reaching task can be learnt as configured, asked before training.
//!
//! [`ReachTask::new`] accepts an arm whose joints are locked and via-points it cannot reach,
//! because evaluating a trained policy on a damaged arm is exactly that case; training on it
//! is not meaningful, so the `reach` command asks [`ReachTask::check_feasible`] first.

use super::start::lock_angle;
use super::ReachTask;
use crate::robot::PlanarChain;
use crate::{Error, Infeasibility, Result};

/// Relative slack on the reach: a point exactly at full stretch is reachable, rounding of its
/// coordinates must not make it "beyond".
const REACH_SLACK: f64 = 1e-9;

/// The farthest the tip frame can be from the first joint: the distances between successive
/// joint origins, then from the last joint before the tip to the tip frame, summed (all
/// joints straight). Joint limits can make the reachable set smaller; never larger.
#[must_use]
pub fn arm_reach(chain: &PlanarChain) -> f64 {
    let joints = chain.joints();
    let tip = chain.tip_frame();
    if tip.body == 0 {
        // A tip on the fixed base never moves: its distance from the first joint is all there is.
        let [x, y] = tip.pose.position();
        let [jx, jy] = joints[0].origin.position();
        return (x - jx).hypot(y - jy);
    }
    // Body b's frame sits at joint b − 1; joint b's origin is given in it.
    let links: f64 = joints[1..tip.body]
        .iter()
        .map(|j| j.origin.x.hypot(j.origin.y))
        .sum();
    links + tip.pose.x.hypot(tip.pose.y)
}

impl ReachTask {
    /// The arm's reach from its first joint (m), see [`arm_reach`].
    #[must_use]
    pub fn reach(&self) -> f64 {
        arm_reach(self.chain())
    }

    /// Everything that makes the task unlearnable as configured, in order: locked joints (lower
    /// = upper, with position limits enforced), then via-point candidates beyond the arm's reach
    /// (a necessary condition only: a point within reach may still be out of the joints'
    /// limits). A start pose outside the limits is refused by [`ReachTask::new`] already.
    #[must_use]
    pub fn feasibility(&self) -> Vec<Infeasibility> {
        let chain = self.chain();
        let config = self.config();
        let mut problems: Vec<Infeasibility> = chain
            .joints()
            .iter()
            .filter_map(|joint| {
                lock_angle(joint, &config.sim).map(|angle| Infeasibility::LockedJoint {
                    joint: joint.name.clone(),
                    angle,
                })
            })
            .collect();
        let first = &chain.joints()[0];
        let [jx, jy] = first.origin.position();
        let reach = self.reach();
        for (set, via) in config.via_points.iter().enumerate() {
            for (index, point) in via.points.iter().enumerate() {
                let distance = (point[0] - jx).hypot(point[1] - jy);
                if distance > reach * (1.0 + REACH_SLACK) + REACH_SLACK {
                    problems.push(Infeasibility::UnreachablePoint {
                        set,
                        step: via.step,
                        index,
                        point: *point,
                        joint: first.name.clone(),
                        distance,
                        reach,
                    });
                }
            }
        }
        problems
    }

    /// `Ok` when [`Self::feasibility`] finds nothing.
    ///
    /// # Errors
    /// [`Error::Infeasible`] with the first problem found.
    pub fn check_feasible(&self) -> Result<()> {
        match self.feasibility().into_iter().next() {
            None => Ok(()),
            Some(problem) => Err(Error::Infeasible { problem }),
        }
    }
}
