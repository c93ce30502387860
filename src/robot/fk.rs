//! Forward kinematics of a [`PlanarChain`]: the plane pose of every body and every URDF link frame.

use serde::Serialize;

use super::model::{PlanarChain, PlanarPose};
use crate::{Error, Result};

/// The plane pose of one named frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NamedPose {
    /// The URDF link name.
    pub name: String,
    /// Its pose in plane coordinates.
    pub pose: PlanarPose,
}

impl PlanarChain {
    /// Fails unless `q` has one entry per DoF.
    pub(crate) fn check_q(&self, what: &'static str, q: &[f64]) -> Result<()> {
        if q.len() == self.dof() {
            Ok(())
        } else {
            Err(Error::length(what, self.dof(), q.len()))
        }
    }

    /// Pose of body `i + 1` given the pose of body `i` and joint coordinate `q_i`.
    fn child_pose(&self, i: usize, parent: &PlanarPose, q_i: f64) -> PlanarPose {
        let joint = &self.joints()[i];
        let mut pose = parent.compose(&joint.origin);
        pose.theta += joint.axis_sign * q_i;
        pose
    }

    /// Plane poses of all bodies (base first) written into `out`, without allocating.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `q` or `out` has the wrong length (`dof` and `dof + 1`).
    pub fn body_poses_into(&self, q: &[f64], out: &mut [PlanarPose]) -> Result<()> {
        self.check_q("q", q)?;
        if out.len() != self.dof() + 1 {
            return Err(Error::length("body poses", self.dof() + 1, out.len()));
        }
        out[0] = PlanarPose::IDENTITY;
        for (i, &q_i) in q.iter().enumerate() {
            out[i + 1] = self.child_pose(i, &out[i], q_i);
        }
        Ok(())
    }

    /// Plane poses of all bodies, base first.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `q` does not have one entry per DoF.
    pub fn body_poses(&self, q: &[f64]) -> Result<Vec<PlanarPose>> {
        let mut out = vec![PlanarPose::IDENTITY; self.dof() + 1];
        self.body_poses_into(q, &mut out)?;
        Ok(out)
    }

    /// Pose of one frame (index into [`PlanarChain::frames`]), without allocating.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a wrong `q`, [`Error::UnknownName`] for a bad index.
    pub fn frame_pose(&self, q: &[f64], frame: usize) -> Result<PlanarPose> {
        self.check_q("q", q)?;
        let f = self.frames().get(frame).ok_or_else(|| Error::UnknownName {
            what: "frame",
            name: format!("#{frame}"),
        })?;
        let mut pose = PlanarPose::IDENTITY;
        for (i, &q_i) in q.iter().enumerate().take(f.body) {
            pose = self.child_pose(i, &pose, q_i);
        }
        Ok(pose.compose(&f.pose))
    }

    /// Plane poses of every URDF link frame, in URDF order.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `q` does not have one entry per DoF.
    pub fn frame_poses(&self, q: &[f64]) -> Result<Vec<NamedPose>> {
        let bodies = self.body_poses(q)?;
        Ok(self
            .frames()
            .iter()
            .map(|f| NamedPose {
                name: f.name.clone(),
                pose: bodies[f.body].compose(&f.pose),
            })
            .collect())
    }

    /// Pose of the tip frame.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `q` does not have one entry per DoF.
    pub fn tip_pose(&self, q: &[f64]) -> Result<PlanarPose> {
        self.frame_pose(q, self.tip_frame_index())
    }

    /// Position of the tip frame's origin in plane coordinates.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `q` does not have one entry per DoF.
    pub fn tip_position(&self, q: &[f64]) -> Result<[f64; 2]> {
        Ok(self.tip_pose(q)?.position())
    }
}
