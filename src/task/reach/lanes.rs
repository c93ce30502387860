//! Reaching episodes a batch at a time: up to [`ArmBatch::lanes`] episodes start together and
//! step in lockstep on the worker's batch simulator, each with its own reference, tips and
//! obstacle penalty. Every episode's result is the one [`ReachTask::run`] gives it alone: the
//! same checks in the same order, the same simulator bits (the batch's contract), the same reward
//! arithmetic ([`ReachTask::finish`]) and the same error messages.

use nalgebra::DVector;

use super::{
    checked_context, nearest_squared_distance, ReachTask, ReachWorker, ACCELERATION_TERM,
    OBSTACLE_TERM,
};
use crate::dmp::Trajectory;
use crate::robot::JointReference;
use crate::task::{Evaluation, RewardTerm};
use crate::{Error, Result};

/// A simulator's error at step `k` of an episode, with what the episode was.
pub(super) fn step_error(
    e: &Error,
    k: usize,
    context: &DVector<f64>,
    action: &DVector<f64>,
    trajectory: &Trajectory,
) -> Error {
    Error::Simulation {
        reason: format!(
            "{e} at step {k} of the episode (context {:.4}, largest |DMP weight| {:.4e}, reference |q̈| up to {:.4e} rad/s²)",
            context[0],
            action.amax(),
            trajectory.accelerations().iter().fold(0.0_f64, |m, a| m.max(a.abs()))
        ),
    }
}

/// The mask entry of a lane whose episode already has its result (an obstacle error): it is
/// not stepped any more. Never reported.
fn stopped() -> Error {
    Error::Simulation {
        reason: "episode stopped".into(),
    }
}

impl ReachTask {
    /// The reward terms of an episode from its via-point tips, its obstacle penalty sum (with
    /// obstacles and all terms) and its reference; the tips (x, y per via-point set) are its
    /// behaviour descriptor.
    pub(super) fn finish(
        &self,
        tips: &[[f64; 2]],
        obstacle_sum: Option<f64>,
        trajectory: &Trajectory,
        all_terms: bool,
    ) -> Result<Evaluation> {
        let vias = &self.config.via_points;
        let mut terms: Vec<RewardTerm> = vias
            .iter()
            .zip(tips.iter())
            .zip(&self.term_names)
            .map(|((via, tip), name)| RewardTerm {
                name,
                value: -self.config.via_point_weight * nearest_squared_distance(*tip, &via.points),
            })
            .collect();
        if let Some(obstacle_sum) = obstacle_sum {
            terms.push(RewardTerm {
                name: OBSTACLE_TERM,
                value: -self.config.obstacle_weight * obstacle_sum * self.config.dmp.dt,
            });
        }
        if all_terms {
            terms.push(RewardTerm {
                name: ACCELERATION_TERM,
                value: -self.config.acceleration_weight * trajectory.acceleration_penalty(),
            });
        }
        // The behaviour descriptor: the tip at each via-point step, in the sets' order.
        let behaviour = tips.iter().flat_map(|t| [t[0], t[1]]).collect();
        let evaluation = Evaluation::from_terms(terms).with_behaviour(behaviour);
        if !evaluation.reward.is_finite() {
            return Err(Error::Simulation {
                reason: format!("non-finite reward {} (tips {:?})", evaluation.reward, tips),
            });
        }
        Ok(evaluation)
    }

    /// The episodes `(contexts[i], actions[i])` in batches on the worker's [`ArmBatch`], built
    /// at the first call; if it cannot be built, one at a time on the worker's simulator.
    pub(super) fn run_lanes(
        &self,
        worker: &mut ReachWorker,
        contexts: &[DVector<f64>],
        actions: &[DVector<f64>],
        all_terms: bool,
    ) -> Vec<Result<Evaluation>> {
        if worker.batch.is_none() {
            worker.batch = self
                .simulators
                .build_batch(&self.chain, &self.config.sim)
                .ok();
        }
        let lanes = worker.batch.as_ref().map_or(1, |b| b.lanes());
        if worker.batch.is_none() {
            return self.one_at_a_time(worker, contexts, actions, all_terms);
        }
        let mut out = Vec::with_capacity(contexts.len());
        for (ss, aa) in contexts.chunks(lanes).zip(actions.chunks(lanes)) {
            out.extend(self.run_chunk(worker, ss, aa, all_terms));
        }
        out
    }

    fn one_at_a_time(
        &self,
        worker: &mut ReachWorker,
        contexts: &[DVector<f64>],
        actions: &[DVector<f64>],
        all_terms: bool,
    ) -> Vec<Result<Evaluation>> {
        contexts
            .iter()
            .zip(actions)
            .map(|(s, a)| self.run(worker, s, a, all_terms, |_, _| {}))
            .collect()
    }

    /// At most one batch of episodes.
    fn run_chunk(
        &self,
        worker: &mut ReachWorker,
        contexts: &[DVector<f64>],
        actions: &[DVector<f64>],
        all_terms: bool,
    ) -> Vec<Result<Evaluation>> {
        let m = contexts.len();
        let mut results: Vec<Option<Result<Evaluation>>> = (0..m).map(|_| None).collect();
        if worker.lane_trajectories.len() < m {
            worker.lane_trajectories.resize_with(m, Trajectory::new);
        }
        // The checks and the reference of each episode, as `run` does them before it simulates.
        let mut starts: Vec<Vec<f64>> = Vec::with_capacity(m);
        let mut episode_of_lane = Vec::with_capacity(m);
        for i in 0..m {
            match self.prepare(worker, i, &contexts[i], &actions[i]) {
                Ok(q0) => {
                    starts.push(q0);
                    episode_of_lane.push(i);
                }
                Err(e) => results[i] = Some(Err(e)),
            }
        }
        let steps = episode_of_lane
            .first()
            .map_or(0, |&i| worker.lane_trajectories[i].steps());
        let same_steps = episode_of_lane
            .iter()
            .all(|&i| worker.lane_trajectories[i].steps() == steps);
        if episode_of_lane.is_empty() || !same_steps {
            // Nothing to simulate, or references of different lengths (not from one DMP
            // configuration): `run` handles each episode alone.
            return self.finish_alone(worker, results, contexts, actions, all_terms);
        }
        let ReachWorker {
            batch,
            lane_trajectories,
            bodies,
            ..
        } = worker;
        let batch = batch.as_mut().expect("built by run_lanes");
        let lanes = episode_of_lane.len();
        let zeros = vec![0.0; self.chain.dof()];
        let q0: Vec<&[f64]> = starts.iter().map(Vec::as_slice).collect();
        let qd0 = vec![zeros.as_slice(); lanes];
        if batch.reset(&q0, &qd0).is_err() {
            return self.finish_alone(worker, results, contexts, actions, all_terms);
        }
        let obstacles = self.obstacles.as_ref().filter(|_| all_terms);
        let vias = &self.config.via_points;
        let mut tips = vec![vec![[f64::NAN; 2]; vias.len()]; lanes];
        let mut obstacle_sums = vec![0.0; lanes];
        let mut failed: Vec<Option<Error>> = (0..lanes).map(|_| None).collect();
        let mut references = Vec::with_capacity(lanes);
        for k in 0..steps {
            references.clear();
            for &i in &episode_of_lane {
                let t = &lane_trajectories[i];
                let (Some(q), Some(qd), Some(qdd)) =
                    (t.positions_at(k), t.velocities_at(k), t.accelerations_at(k))
                else {
                    // Cannot happen for k < steps; `run` reports it the same way.
                    let reason = format!("DMP reference has no row {k}");
                    return (0..m)
                        .map(|_| {
                            Err(Error::Simulation {
                                reason: reason.clone(),
                            })
                        })
                        .collect();
                };
                references.push(JointReference::new(q, qd, qdd));
            }
            let was_failed: Vec<bool> = failed.iter().map(Option::is_some).collect();
            if let Err(e) = batch.step_tracking(&references, &mut failed) {
                let reason = e.to_string();
                return (0..m)
                    .map(|_| {
                        Err(Error::Simulation {
                            reason: reason.clone(),
                        })
                    })
                    .collect();
            }
            let after = k + 1;
            for (l, &i) in episode_of_lane.iter().enumerate() {
                if was_failed[l] {
                    continue;
                }
                if let Some(e) = &failed[l] {
                    let t = &lane_trajectories[i];
                    results[i] = Some(Err(step_error(e, k, &contexts[i], &actions[i], t)));
                    continue;
                }
                if let Some(field) = obstacles {
                    match field.penalty_at(&self.chain, batch.q(l), bodies) {
                        Ok(p) => obstacle_sums[l] += p,
                        Err(e) => {
                            results[i] = Some(Err(e));
                            failed[l] = Some(stopped());
                            continue;
                        }
                    }
                }
                for (v, via) in vias.iter().enumerate() {
                    if via.step == after {
                        tips[l][v] = batch.tip_position(l);
                    }
                }
            }
        }
        for (l, &i) in episode_of_lane.iter().enumerate() {
            if results[i].is_none() {
                let t = &lane_trajectories[i];
                let sum = obstacles.map(|_| obstacle_sums[l]);
                results[i] = Some(self.finish(&tips[l], sum, t, all_terms));
            }
        }
        results
            .into_iter()
            .map(|r| r.expect("every episode has its result"))
            .collect()
    }

    /// `run`'s checks of one episode and its reference into the worker's lane trajectory `i`;
    /// the start pose.
    fn prepare(
        &self,
        worker: &mut ReachWorker,
        i: usize,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Vec<f64>> {
        let offset = checked_context(context)?;
        let q0 = self.start_pose(offset);
        worker.dmp.rollout_into(
            &q0,
            &self.start.goal,
            action.as_slice(),
            &mut worker.lane_trajectories[i],
        )?;
        Ok(q0)
    }

    /// The episodes without a result yet, each alone.
    fn finish_alone(
        &self,
        worker: &mut ReachWorker,
        results: Vec<Option<Result<Evaluation>>>,
        contexts: &[DVector<f64>],
        actions: &[DVector<f64>],
        all_terms: bool,
    ) -> Vec<Result<Evaluation>> {
        results
            .into_iter()
            .enumerate()
            .map(|(i, r)| {
                r.unwrap_or_else(|| {
                    self.run(worker, &contexts[i], &actions[i], all_terms, |_, _| {})
                })
            })
            .collect()
    }
}
