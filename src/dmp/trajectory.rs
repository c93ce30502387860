//! The reference trajectory a DMP rollout produces, one row per control step.

use nalgebra::DMatrix;

/// A joint-space reference trajectory sampled at control steps k = 0..steps−1.
///
/// **Timing.** Row k is the DMP state at the *start* of control step k, time tₖ = k·dt, before
/// the integrator advances it: `positions` and `velocities` are y(tₖ) and ẏ(tₖ), and
/// `accelerations` is the ÿ(tₖ) the DMP computes from that state, the one the Euler step then
/// applies. Row 0 is therefore the start state (y₀, ẏ₀ = 0). That is what a tracking controller
/// needs at the start of step k: the target (q_ref, q̇_ref) and the feedforward q̈_ref of the same
/// instant (rapier's implicit motor wants the reference at the start of the step: measured, 5× less
/// tracking error).
/// The state after the last step, at t = steps·dt = T, is kept apart in `final_*`.
///
/// Storage is flat and step-major (`index = k · joints + j`), so one step's joint values are one
/// contiguous slice; [`crate::dmp::Dmp::rollout_into`] reuses the buffers between episodes.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Trajectory {
    pub(super) joints: usize,
    pub(super) steps: usize,
    pub(super) dt: f64,
    pub(super) positions: Vec<f64>,
    pub(super) velocities: Vec<f64>,
    pub(super) accelerations: Vec<f64>,
    pub(super) final_positions: Vec<f64>,
    pub(super) final_velocities: Vec<f64>,
    pub(super) final_accelerations: Vec<f64>,
}

impl Trajectory {
    /// An empty trajectory, to be filled by [`crate::dmp::Dmp::rollout_into`].
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Resizes every buffer to `steps × joints` (keeping their capacity) and records the shape.
    /// Entries that were already there keep their values: the rollout overwrites them all.
    pub(super) fn reshape(&mut self, joints: usize, steps: usize, dt: f64) {
        self.joints = joints;
        self.steps = steps;
        self.dt = dt;
        // A rollout overwrites every entry: a buffer of the right length keeps its old values
        // rather than being zeroed first.
        for buffer in [
            &mut self.positions,
            &mut self.velocities,
            &mut self.accelerations,
        ] {
            buffer.resize(steps * joints, 0.0);
        }
        for buffer in [
            &mut self.final_positions,
            &mut self.final_velocities,
            &mut self.final_accelerations,
        ] {
            buffer.clear();
            buffer.resize(joints, 0.0);
        }
    }

    /// Number of joints.
    #[must_use]
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Number of control steps (rows).
    #[must_use]
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Control period dt in seconds.
    #[must_use]
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Movement duration T = steps · dt, the time of the `final_*` state.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Time tₖ = k · dt of row k (the start of control step k).
    #[must_use]
    pub fn time(&self, step: usize) -> f64 {
        step as f64 * self.dt
    }

    /// All reference positions, flat and step-major (`k · joints + j`).
    #[must_use]
    pub fn positions(&self) -> &[f64] {
        &self.positions
    }

    /// All reference velocities, flat and step-major.
    #[must_use]
    pub fn velocities(&self) -> &[f64] {
        &self.velocities
    }

    /// All reference accelerations, flat and step-major.
    #[must_use]
    pub fn accelerations(&self) -> &[f64] {
        &self.accelerations
    }

    /// q_ref(tₖ) of every joint; `None` if `step` ≥ `steps`.
    #[must_use]
    pub fn positions_at(&self, step: usize) -> Option<&[f64]> {
        self.row(&self.positions, step)
    }

    /// q̇_ref(tₖ) of every joint; `None` if `step` ≥ `steps`.
    #[must_use]
    pub fn velocities_at(&self, step: usize) -> Option<&[f64]> {
        self.row(&self.velocities, step)
    }

    /// q̈_ref(tₖ) of every joint; `None` if `step` ≥ `steps`.
    #[must_use]
    pub fn accelerations_at(&self, step: usize) -> Option<&[f64]> {
        self.row(&self.accelerations, step)
    }

    /// Position of `joint` at row `step`; `None` if either is out of range.
    #[must_use]
    pub fn position(&self, step: usize, joint: usize) -> Option<f64> {
        self.positions_at(step)?.get(joint).copied()
    }

    /// One joint's positions over the rows (empty if `joint` is out of range), e.g. for plotting.
    pub fn joint_positions(&self, joint: usize) -> impl Iterator<Item = f64> + '_ {
        self.column(&self.positions, joint)
    }

    /// One joint's velocities over the rows (empty if `joint` is out of range).
    pub fn joint_velocities(&self, joint: usize) -> impl Iterator<Item = f64> + '_ {
        self.column(&self.velocities, joint)
    }

    /// One joint's accelerations over the rows (empty if `joint` is out of range).
    pub fn joint_accelerations(&self, joint: usize) -> impl Iterator<Item = f64> + '_ {
        self.column(&self.accelerations, joint)
    }

    /// y(T): the state after the last Euler step, one entry per joint.
    #[must_use]
    pub fn final_positions(&self) -> &[f64] {
        &self.final_positions
    }

    /// ẏ(T), one entry per joint.
    #[must_use]
    pub fn final_velocities(&self) -> &[f64] {
        &self.final_velocities
    }

    /// ÿ(T): the DMP acceleration evaluated at the final state, one entry per joint.
    #[must_use]
    pub fn final_accelerations(&self) -> &[f64] {
        &self.final_accelerations
    }

    /// Positions as a `steps × joints` matrix (allocates; for analysis, not the hot path).
    #[must_use]
    pub fn positions_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.steps, self.joints, &self.positions)
    }

    /// Velocities as a `steps × joints` matrix (allocates).
    #[must_use]
    pub fn velocities_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.steps, self.joints, &self.velocities)
    }

    /// Accelerations as a `steps × joints` matrix (allocates).
    #[must_use]
    pub fn accelerations_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.steps, self.joints, &self.accelerations)
    }

    /// The reaching task's smoothness cost Σₖ ‖q̈_ref(tₖ)‖² · dt over rows k = 0..steps−1
    /// (the reaching reward's acceleration term, without its −1.0 factor). The final state's acceleration is not
    /// included: no control step starts at T.
    #[must_use]
    pub fn acceleration_penalty(&self) -> f64 {
        self.accelerations.iter().map(|a| a * a).sum::<f64>() * self.dt
    }

    fn row<'a>(&self, buffer: &'a [f64], step: usize) -> Option<&'a [f64]> {
        let start = step.checked_mul(self.joints)?;
        if step >= self.steps {
            return None;
        }
        buffer.get(start..start + self.joints)
    }

    fn column<'a>(&self, buffer: &'a [f64], joint: usize) -> impl Iterator<Item = f64> + 'a {
        let rows = if joint < self.joints { self.steps } else { 0 };
        buffer
            .iter()
            .skip(joint)
            .step_by(self.joints.max(1))
            .take(rows)
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_joint_three_steps() -> Trajectory {
        let mut t = Trajectory::new();
        t.reshape(2, 3, 0.5);
        t.positions
            .copy_from_slice(&[0.0, 10.0, 1.0, 11.0, 2.0, 12.0]);
        t.accelerations
            .copy_from_slice(&[1.0, 2.0, 0.0, 0.0, 3.0, 0.0]);
        t
    }

    #[test]
    fn accessors_are_step_major() {
        let t = two_joint_three_steps();
        assert_eq!(t.positions_at(1), Some(&[1.0, 11.0][..]));
        assert_eq!(t.position(2, 1), Some(12.0));
        assert_eq!(t.position(3, 0), None);
        assert_eq!(t.position(0, 2), None);
        assert_eq!(t.joint_positions(1).collect::<Vec<_>>(), [10.0, 11.0, 12.0]);
        assert_eq!(t.joint_positions(5).count(), 0);
        let m = t.positions_matrix();
        assert_eq!((m.nrows(), m.ncols()), (3, 2));
        assert_eq!(m[(2, 1)], 12.0);
        assert_eq!(t.time(2), 1.0);
        assert_eq!(t.duration(), 1.5);
    }

    #[test]
    fn acceleration_penalty_sums_squares_times_dt() {
        let t = two_joint_three_steps();
        assert_eq!(t.acceleration_penalty(), (1.0 + 4.0 + 9.0) * 0.5);
        assert_eq!(Trajectory::new().acceleration_penalty(), 0.0);
    }
}
