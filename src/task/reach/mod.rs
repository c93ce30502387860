//! The reaching task (thesis §5.2; defaults in docs/defaults.md): a planar arm swings from pointing left to
//! pointing right and must pass near one of several reaching points at given times.
//!
//! An action is the joint-major weight vector of a [`Dmp`]; the DMP's reference is tracked by a
//! simulated arm ([`ArmSimulator`]: the built-in rapier or analytic backend, or any simulator a
//! [`SimulatorFactory`] builds, see [`ReachTask::with_simulator`]) and the reward is
//!
//! R = −w_via · Σ_k min_{p∈P_k} ‖tip_k − p‖² − w_acc · Σ_t ‖q̈_ref,t‖² dt,
//!
//! where tip_k is the simulated tip position after step k (by default k ∈ {50, 100}); a task
//! with obstacles adds the term `obstacle_penalty` ([`obstacles`]). The task's keys can come
//! from a task file ([`ReachTaskConfig::from_file`]); [`ReachTask::check_feasible`] says whether
//! it can be learnt.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use serde::Serialize;

use super::{Evaluation, Metric, Task};
use crate::dmp::{Dmp, Trajectory};
use crate::policy::{LinearGaussian, MixedOptions};
use crate::robot::{
    ArmBatch, ArmSimulator, JointReference, PlanarChain, PlanarPose, SimulatorFactory,
};
use crate::{Error, Result};
use lanes::step_error;
use obstacles::ObstacleField;
use start::StartAndGoal;

mod config;
mod feasibility;
mod lanes;
pub mod obstacles;
mod start;
mod success;
mod task_file;
#[cfg(test)]
mod tests;

pub use config::{
    ReachTaskConfig, ViaPoint, DEFAULT_LINK_RADIUS, DEFAULT_OBSTACLE_CLEARANCE,
    DEFAULT_OBSTACLE_WEIGHT, MAX_BASIS_FUNCTIONS, MAX_DIVERSITY_SAMPLES, MAX_EPISODE_STEPS,
};
pub use feasibility::arm_reach;
pub use obstacles::Obstacle;
pub use success::SUCCESS_DISTANCE;
pub use task_file::{TaskFileFormat, MAX_TASK_FILE_BYTES};

/// The name of the via-point term for `step` (`via_point_reward_50`, …): a reward, ≤ 0.
fn term_name(step: usize) -> &'static str {
    match step {
        50 => "via_point_reward_50",
        100 => "via_point_reward_100",
        // Rare (non-default configs): one small leak per task construction.
        other => Box::leak(format!("via_point_reward_{other}").into_boxed_str()),
    }
}

/// The term name of the acceleration penalty.
pub const ACCELERATION_TERM: &str = "acceleration_penalty";

/// The term name of the obstacle penalty (present only when the task has obstacles).
pub const OBSTACLE_TERM: &str = "obstacle_penalty";

/// The reaching task on a URDF arm.
#[derive(Debug, Clone)]
pub struct ReachTask {
    config: ReachTaskConfig,
    chain: PlanarChain,
    start: StartAndGoal,
    obstacles: Option<ObstacleField>,
    term_names: Vec<&'static str>,
    warnings: Vec<String>,
    simulators: SimulatorFactory,
}

/// Per-thread state: the simulator, the DMP and a reusable reference buffer.
pub struct ReachWorker {
    /// The simulated arm.
    pub simulator: Box<dyn ArmSimulator>,
    /// The last rollout's reference trajectory.
    pub trajectory: Trajectory,
    /// The movement primitive.
    pub dmp: Dmp,
    /// Tip positions at the via-point steps, in `via_points` order.
    tips: Vec<[f64; 2]>,
    /// Body poses for the obstacle penalty (dof + 1).
    bodies: Vec<PlanarPose>,
    /// The batch episodes run in ([`Task::evaluate_batch`]), built at its first use.
    batch: Option<Box<dyn ArmBatch>>,
    /// One reference trajectory per lane of `batch`.
    lane_trajectories: Vec<Trajectory>,
}

impl std::fmt::Debug for ReachWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReachWorker")
            .field("simulator", &self.simulator.name())
            .field("dof", &self.simulator.dof())
            .finish_non_exhaustive()
    }
}

/// One episode in full, for plots: the tip and the joints at every step (including the start).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rollout {
    /// Tip position (x, y) at steps 0..=steps (row 0 is FK of q₀).
    pub tip: Vec<[f64; 2]>,
    /// Simulated joint positions at steps 0..=steps.
    pub joints: Vec<Vec<f64>>,
    /// The episode's reward and its terms.
    pub evaluation: Evaluation,
    /// With obstacles: the smallest signed distance between a link and an obstacle over steps
    /// 0..=steps (m; negative = the deepest penetration).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub smallest_obstacle_distance: Option<f64>,
}

/// The start-pose offset a reaching context holds: one finite value, else a typed error.
fn checked_context(context: &DVector<f64>) -> Result<f64> {
    if context.len() != 1 {
        return Err(Error::ShapeMismatch {
            what: "reaching task context",
            expected: "1".into(),
            found: context.len().to_string(),
        });
    }
    if !context[0].is_finite() {
        return Err(Error::NonFinite {
            what: "reaching task context",
        });
    }
    Ok(context[0])
}

impl ReachTask {
    /// Loads the URDF once and checks the configuration against the arm.
    ///
    /// With position limits enforced (`sim.enforce_position_limits`), every start pose
    /// q₀(s) ([`Self::start_pose`]) for s in the context range must lie within the joints'
    /// limits; a locked joint (lower = upper) starts at its lock angle. Locked joints and a goal
    /// beyond a limit are accepted and reported by [`Self::warnings`]; via-points beyond the
    /// arm's reach are accepted too. A damaged arm evaluated with a trained policy is exactly
    /// that case; training should first ask [`Self::check_feasible`], which refuses both.
    ///
    /// # Errors
    /// Any URDF error ([`Error::Urdf`] naming the path, …), [`Error::InvalidParameter`] for a bad
    /// setting, [`Error::StartOutsideLimits`] naming the joint whose start angle can leave its
    /// limits, or a simulator that cannot be built for the arm.
    pub fn new(config: ReachTaskConfig) -> Result<Self> {
        Self::with_simulator(config, SimulatorFactory::built_in())
    }

    /// As [`Self::new`], with the simulators built by `simulators` (one per worker thread, from
    /// the loaded chain and `config.sim`) instead of the built-in backend `config.sim.backend`.
    /// Records of a run should name the simulator: [`Self::simulator_name`].
    ///
    /// # Errors
    /// As [`Self::new`]; whatever the factory reports for the arm, or a simulator whose DoFs or
    /// step do not match the arm and `config.sim.dt`.
    pub fn with_simulator(config: ReachTaskConfig, simulators: SimulatorFactory) -> Result<Self> {
        config.validate()?;
        let mut chain = PlanarChain::from_urdf_file(&config.urdf)?;
        if let Some(tip) = &config.tip {
            chain.set_tip_frame(tip)?;
        }
        let start = StartAndGoal::new(&chain, &config)?;
        let warnings = if config.sim.enforce_position_limits {
            start.check(&chain, &config)?
        } else {
            Vec::new()
        };
        let term_names = config
            .via_points
            .iter()
            .map(|v| term_name(v.step))
            .collect();
        let obstacles = ObstacleField::new(
            &chain,
            &config.obstacles,
            config.link_radius,
            config.obstacle_clearance,
        );
        let task = Self {
            config,
            chain,
            start,
            obstacles,
            term_names,
            warnings,
            simulators,
        };
        // Build one worker now so that a simulator or DMP problem shows up here, not in a thread.
        task.worker()?;
        Ok(task)
    }

    /// The parameters.
    #[must_use]
    pub fn config(&self) -> &ReachTaskConfig {
        &self.config
    }

    /// The arm.
    #[must_use]
    pub fn chain(&self) -> &PlanarChain {
        &self.chain
    }

    /// The name of the simulator the workers run: `rapier`, `analytic` or the factory's name.
    #[must_use]
    pub fn simulator_name(&self) -> String {
        self.simulators.name(&self.config.sim)
    }

    /// The factory that builds the workers' simulators.
    #[must_use]
    pub fn simulators(&self) -> &SimulatorFactory {
        &self.simulators
    }

    /// The same arm and settings with other via points (no URDF reload).
    ///
    /// # Errors
    /// As [`ReachTaskConfig::validate`].
    pub fn with_via_points(&self, via_points: Vec<ViaPoint>) -> Result<Self> {
        let config = ReachTaskConfig {
            via_points,
            ..self.config.clone()
        };
        let mut config = config;
        config.diversity_via_point = config
            .diversity_via_point
            .min(config.via_points.len().saturating_sub(1));
        config.validate()?;
        let term_names = config
            .via_points
            .iter()
            .map(|v| term_name(v.step))
            .collect();
        Ok(Self {
            config,
            chain: self.chain.clone(),
            start: self.start.clone(),
            obstacles: self.obstacles.clone(),
            term_names,
            warnings: self.warnings.clone(),
            simulators: self.simulators.clone(),
        })
    }

    /// The same task with point `point` of via-point set `set` removed.
    ///
    /// # Errors
    /// As [`ReachTaskConfig::without_point`].
    pub fn without_point(&self, set: usize, point: usize) -> Result<Self> {
        let config = self.config.without_point(set, point)?;
        self.with_via_points(config.via_points)
    }

    /// What is legal but probably not meant, one sentence each: locked joints (lower = upper,
    /// which the task cannot move: with every joint locked the reward is constant) and a goal
    /// beyond a joint's limits. Empty for the shipped arms; the `reach` command prints them.
    #[must_use]
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The start pose q₀(s): `start_pose` (or (start_angle, 0, …)) with the context s added to
    /// joint 1; a locked joint at its lock angle (joint 1 locked: the context moves nothing).
    #[must_use]
    pub fn start_pose(&self, s: f64) -> Vec<f64> {
        self.start.at(s)
    }

    /// The DMP goal (`goal`, or zeros with each locked joint at its lock angle).
    #[must_use]
    pub fn goal(&self) -> &[f64] {
        &self.start.goal
    }

    /// Runs the episode, calling `visit` with the simulated state after each step (and with step
    /// 0 = the start), and returns the reward terms.
    fn run(
        &self,
        worker: &mut ReachWorker,
        context: &DVector<f64>,
        action: &DVector<f64>,
        all_terms: bool,
        mut visit: impl FnMut(usize, &dyn ArmSimulator),
    ) -> Result<Evaluation> {
        let offset = checked_context(context)?;
        // Length and finiteness of the weights are checked by the DMP (typed errors).
        let q0 = self.start_pose(offset);
        let ReachWorker {
            simulator,
            trajectory,
            dmp,
            tips,
            bodies,
            ..
        } = worker;
        let obstacles = self.obstacles.as_ref().filter(|_| all_terms);
        let mut obstacle_sum = 0.0;
        dmp.rollout_into(&q0, &self.start.goal, action.as_slice(), trajectory)?;
        let zeros = vec![0.0; q0.len()];
        simulator.reset(&q0, &zeros)?;
        visit(0, simulator.as_ref());
        let vias = &self.config.via_points;
        tips.clear();
        tips.resize(vias.len(), [f64::NAN; 2]);
        for k in 0..trajectory.steps() {
            let (Some(q), Some(qd), Some(qdd)) = (
                trajectory.positions_at(k),
                trajectory.velocities_at(k),
                trajectory.accelerations_at(k),
            ) else {
                return Err(Error::Simulation {
                    reason: format!("DMP reference has no row {k}"),
                });
            };
            simulator
                .step_tracking(&JointReference::new(q, qd, qdd))
                .map_err(|e| step_error(&e, k, context, action, trajectory))?;
            let after = k + 1;
            visit(after, simulator.as_ref());
            if let Some(field) = obstacles {
                obstacle_sum += field.penalty_at(&self.chain, simulator.q(), bodies)?;
            }
            for (i, via) in vias.iter().enumerate() {
                if via.step == after {
                    tips[i] = simulator.tip_position();
                }
            }
        }
        self.finish(tips, obstacles.map(|_| obstacle_sum), trajectory, all_terms)
    }

    /// One episode with the tip and joint trajectories, for plots.
    ///
    /// # Errors
    /// As [`Task::evaluate`].
    pub fn rollout(
        &self,
        worker: &mut ReachWorker,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Rollout> {
        let mut tip = Vec::with_capacity(self.config.dmp.steps + 1);
        let mut joints = Vec::with_capacity(self.config.dmp.steps + 1);
        let evaluation = self.run(worker, context, action, true, |_, sim| {
            tip.push(sim.tip_position());
            joints.push(sim.q().to_vec());
        })?;
        let smallest_obstacle_distance = self.smallest_obstacle_distance(&joints)?;
        Ok(Rollout {
            tip,
            joints,
            evaluation,
            smallest_obstacle_distance,
        })
    }

    /// The episode's via-point terms only (no obstacle or acceleration penalty), as the diversity
    /// evaluation of thesis Fig. 5.14 uses.
    ///
    /// # Errors
    /// As [`Task::evaluate`].
    pub fn evaluate_via_points(
        &self,
        worker: &mut ReachWorker,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Evaluation> {
        self.run(worker, context, action, false, |_, _| {})
    }

    /// Mean via-point-only evaluation of each live option over `diversity_samples` draws
    /// (contexts s ~ U, actions from the option): `(option, mean reward, mean terms)`.
    fn option_scores(
        &self,
        worker: &mut ReachWorker,
        policy: &MixedOptions,
        live: &[bool],
        rng: &mut dyn Rng,
    ) -> Result<Vec<(usize, f64, Vec<f64>)>> {
        let n = self.config.diversity_samples;
        let mut scores = Vec::new();
        for (o, option) in policy.options().iter().enumerate() {
            if !live.get(o).copied().unwrap_or(false) {
                continue;
            }
            let mut total = 0.0;
            let mut terms = vec![0.0; self.config.via_points.len()];
            // An episode draws nothing from `rng`: drawing them all first keeps the stream.
            let (mut contexts, mut actions) = (Vec::with_capacity(n), Vec::with_capacity(n));
            for _ in 0..n {
                let s = self.sample_context(rng);
                actions.push(option.sample(&policy.option_features().of(s.as_slice()), rng));
                contexts.push(s);
            }
            for e in self.run_lanes(worker, &contexts, &actions, false) {
                let e = e?;
                total += e.reward;
                for (t, term) in terms.iter_mut().zip(&e.terms) {
                    *t += term.value;
                }
            }
            terms.iter_mut().for_each(|t| *t /= n as f64);
            scores.push((o, total / n as f64, terms));
        }
        Ok(scores)
    }

    /// The leave-one-out diversity of thesis §5.2, Fig. 5.14: for each point of the
    /// diversity set in turn, remove it, evaluate every live option with `diversity_samples`
    /// samples without the acceleration penalty and take the best option's mean reward; the sum
    /// over the removed points, and each removal's value.
    ///
    /// # Errors
    /// As [`Task::evaluate`].
    pub fn leave_one_out_diversity(
        &self,
        worker: &mut ReachWorker,
        policy: &MixedOptions,
        live: &[bool],
        rng: &mut dyn Rng,
    ) -> Result<(f64, Vec<f64>)> {
        let set = self.config.diversity_via_point;
        let mut per_point = Vec::new();
        for point in 0..self.config.via_points[set].points.len() {
            let Ok(task) = self.without_point(set, point) else {
                continue; // a one-point set cannot lose its point
            };
            let best = task
                .option_scores(worker, policy, live, rng)?
                .into_iter()
                .map(|(_, r, _)| r)
                .fold(f64::NAN, f64::max);
            per_point.push(best);
        }
        Ok((per_point.iter().sum(), per_point))
    }
}

/// min_p ‖tip − p‖².
fn nearest_squared_distance(tip: [f64; 2], points: &[[f64; 2]]) -> f64 {
    points
        .iter()
        .map(|p| (tip[0] - p[0]).powi(2) + (tip[1] - p[1]).powi(2))
        .fold(f64::INFINITY, f64::min)
}

impl Task for ReachTask {
    type Worker = ReachWorker;

    fn name(&self) -> &'static str {
        "reach"
    }

    fn context_dim(&self) -> usize {
        1
    }

    fn action_dim(&self) -> usize {
        self.chain.dof() * self.config.dmp.basis_functions
    }

    fn worker(&self) -> Result<ReachWorker> {
        Ok(ReachWorker {
            simulator: self.simulators.build(&self.chain, &self.config.sim)?,
            trajectory: Trajectory::new(),
            dmp: Dmp::new(self.chain.dof(), self.config.dmp)?,
            tips: Vec::with_capacity(self.config.via_points.len()),
            bodies: vec![PlanarPose::IDENTITY; self.chain.dof() + 1],
            batch: None,
            lane_trajectories: Vec::new(),
        })
    }

    fn sample_context<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        let (lo, hi) = self.config.context_range;
        DVector::from_element(1, rng.random_range(lo..hi))
    }

    fn evaluate(
        &self,
        worker: &mut ReachWorker,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Evaluation> {
        self.run(worker, context, action, true, |_, _| {})
    }

    /// The episodes a batch at a time on the worker's [`ArmBatch`] (the same results as
    /// [`Self::evaluate`] on each in turn).
    fn evaluate_batch(
        &self,
        worker: &mut ReachWorker,
        contexts: &[DVector<f64>],
        actions: &[DVector<f64>],
    ) -> Vec<Result<Evaluation>> {
        self.run_lanes(worker, contexts, actions, true)
    }

    /// Every via-point within [`SUCCESS_DISTANCE`] (unknown with a via-point weight of 0).
    fn success(&self, evaluation: &Evaluation) -> Option<bool> {
        let weight = self.config.via_point_weight;
        success::via_points_within(&self.term_names, weight, evaluation, SUCCESS_DISTANCE)
    }

    fn initial_policy<R: Rng + ?Sized>(&self, options: usize, rng: &mut R) -> Result<MixedOptions> {
        let d = self.action_dim();
        let std = self.config.initial_std;
        let features = self.config.option_features.dim(1);
        let opts = (0..options)
            .map(|_| {
                let bias = DVector::from_fn(d, |_, _| {
                    std * rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, rng)
                });
                LinearGaussian::new(
                    bias,
                    DMatrix::zeros(d, features),
                    DMatrix::from_diagonal_element(d, d, std * std),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        MixedOptions::new(
            self.config.option_features,
            self.config.gating_features,
            opts,
            1,
        )
    }

    fn final_metrics(
        &self,
        worker: &mut ReachWorker,
        policy: &MixedOptions,
        live: &[bool],
        rng: &mut dyn rand::Rng,
    ) -> Result<Vec<Metric>> {
        let (total, per_point) = self.leave_one_out_diversity(worker, policy, live, rng)?;
        let mut metrics = vec![Metric::new("leave_one_out_diversity", total)];
        let set = self.config.diversity_via_point;
        let step = self.config.via_points[set].step;
        for (i, v) in per_point.iter().enumerate() {
            metrics.push(Metric::new(
                format!("leave_one_out_without_p{step}_{i}"),
                *v,
            ));
        }
        // The best option on the unaltered task, and its via-point rewards.
        let scores = self.option_scores(worker, policy, live, rng)?;
        if let Some((o, reward, terms)) = scores.into_iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
            metrics.push(Metric::index("best_option", o));
            metrics.push(Metric::new("best_option_via_point_reward", reward));
            for (name, t) in self.term_names.iter().zip(terms) {
                metrics.push(Metric::new(format!("best_option_{name}"), t));
            }
        }
        Ok(metrics)
    }
}
