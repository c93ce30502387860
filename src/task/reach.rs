//! The reaching task (thesis §5.2, SPEC.md §3): a planar arm swings from pointing left to
//! pointing right and must pass near one of several reaching points at given times.
//!
//! An action is the joint-major weight vector of a [`Dmp`]; the DMP's reference is tracked by a
//! simulated arm ([`ArmSimulator`], rapier or analytic) and the reward is
//!
//! R = −w_via · Σ_k min_{p∈P_k} ‖tip_k − p‖² − w_acc · Σ_t ‖q̈_ref,t‖² dt,
//!
//! where tip_k is the simulated tip position after step k (SPEC: k ∈ {50, 100}).

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::{Evaluation, Metric, RewardTerm, Task};
use crate::dmp::{Dmp, DmpConfig, Trajectory};
use crate::policy::{Features, LinearGaussian, MixedOptions};
use crate::robot::{make_simulator, ArmSimulator, JointReference, PlanarChain, SimConfig};
use crate::{Error, Result};

/// The reaching points that must be passed after one control step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViaPoint {
    /// The tip is measured after this many control steps (1 ..= DMP steps).
    pub step: usize,
    /// Candidate positions (plane coordinates, m); the cost uses the nearest one.
    pub points: Vec<[f64; 2]>,
}

/// The task's parameters. Defaults: SPEC.md §3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachTaskConfig {
    /// The arm. Default `robots/planar_3link.urdf`; a relative path that does not exist from the
    /// working directory is also looked up in the crate's source directory.
    pub urdf: PathBuf,
    /// Context s ~ U(lo, hi). Default (−0.5, 0.5).
    pub context_range: (f64, f64),
    /// First joint's start angle before the context is added: q₀ = (start_angle + s, 0, …).
    /// Default π (pointing left).
    pub start_angle: f64,
    /// DMP goal, one entry per joint; empty = all zeros (pointing right). Default empty.
    pub goal: Vec<f64>,
    /// The movement primitive. Default: 100 steps of 0.01 s, 5 basis functions per joint.
    pub dmp: DmpConfig,
    /// Via points. Default P50 = {(−1, 2), (0, 2.5), (1, 2)}, P100 = {(2.5, 1), (2.5, −1)}.
    pub via_points: Vec<ViaPoint>,
    /// Weight of the squared via-point distances. Default 1e4.
    pub via_point_weight: f64,
    /// Weight of Σ_t ‖q̈_ref‖² dt. Default 1.
    pub acceleration_weight: f64,
    /// Simulator (backend, gravity, gains). Default rapier, no gravity, Kp 200, Kd 20, dt 0.01.
    pub sim: SimConfig,
    /// Initial option standard deviation: b ~ N(0, σ²I), Σ = σ²I, A = 0. Default 250.
    pub initial_std: f64,
    /// Option features φ₁(s). Default s.
    pub option_features: Features,
    /// Gating / baseline features φ₂(s). Default (1, s, s²).
    pub gating_features: Features,
    /// Samples per option in the leave-one-out diversity evaluation. Default 20.
    pub diversity_samples: usize,
    /// Index into `via_points` of the set whose points the diversity metric removes in turn.
    /// Default 0 (the time-50 points).
    pub diversity_via_point: usize,
}

impl Default for ReachTaskConfig {
    fn default() -> Self {
        Self {
            urdf: PathBuf::from("robots/planar_3link.urdf"),
            context_range: (-0.5, 0.5),
            start_angle: std::f64::consts::PI,
            goal: Vec::new(),
            dmp: DmpConfig::default(),
            via_points: vec![
                ViaPoint {
                    step: 50,
                    points: vec![[-1.0, 2.0], [0.0, 2.5], [1.0, 2.0]],
                },
                ViaPoint {
                    step: 100,
                    points: vec![[2.5, 1.0], [2.5, -1.0]],
                },
            ],
            via_point_weight: 1e4,
            acceleration_weight: 1.0,
            sim: SimConfig::default(),
            initial_std: 250.0,
            option_features: Features::Linear,
            gating_features: Features::Quadratic,
            diversity_samples: 20,
            diversity_via_point: 0,
        }
    }
}

impl ReachTaskConfig {
    /// The same task with point `point` of via-point set `set` removed (a damage scenario).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if the set or the point does not exist, or if it is the set's
    /// last point.
    pub fn without_point(&self, set: usize, point: usize) -> Result<Self> {
        let mut config = self.clone();
        let Some(via) = config.via_points.get_mut(set) else {
            return Err(Error::invalid(
                "via_points",
                set,
                format!("only {} via-point sets", self.via_points.len()),
            ));
        };
        if point >= via.points.len() {
            return Err(Error::invalid(
                "via_points.points",
                point,
                format!("set {set} has {} points", via.points.len()),
            ));
        }
        if via.points.len() == 1 {
            return Err(Error::invalid(
                "via_points.points",
                point,
                "cannot remove a set's last point",
            ));
        }
        via.points.remove(point);
        Ok(config)
    }

    /// Checks every value that does not need the URDF (see [`ReachTask::new`] for the rest).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad setting.
    pub fn validate(&self) -> Result<()> {
        let (lo, hi) = self.context_range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(Error::invalid(
                "context_range",
                format!("({lo}, {hi})"),
                "finite with lo < hi",
            ));
        }
        if !self.start_angle.is_finite() {
            return Err(Error::invalid(
                "start_angle",
                self.start_angle,
                "must be finite",
            ));
        }
        if self.goal.iter().any(|g| !g.is_finite()) {
            return Err(Error::invalid(
                "goal",
                format!("{:?}", self.goal),
                "must be finite",
            ));
        }
        self.dmp.validate()?;
        self.sim.validate()?;
        if (self.sim.dt - self.dmp.dt).abs() > 1e-12 * self.dmp.dt {
            return Err(Error::invalid(
                "sim.dt",
                self.sim.dt,
                format!("must equal the DMP's dt = {}", self.dmp.dt),
            ));
        }
        if self.via_points.is_empty() {
            return Err(Error::invalid("via_points", "[]", "at least one via point"));
        }
        for via in &self.via_points {
            if via.step == 0 || via.step > self.dmp.steps {
                return Err(Error::invalid(
                    "via_points.step",
                    via.step,
                    format!("must be in 1..={} (the DMP's steps)", self.dmp.steps),
                ));
            }
            if via.points.is_empty() {
                return Err(Error::invalid(
                    "via_points.points",
                    format!("step {}: []", via.step),
                    "at least one point per via point",
                ));
            }
            if via.points.iter().flatten().any(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    "via_points.points",
                    format!("{:?}", via.points),
                    "must be finite",
                ));
            }
        }
        if !(self.via_point_weight.is_finite() && self.via_point_weight >= 0.0) {
            return Err(Error::invalid(
                "via_point_weight",
                self.via_point_weight,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.acceleration_weight.is_finite() && self.acceleration_weight >= 0.0) {
            return Err(Error::invalid(
                "acceleration_weight",
                self.acceleration_weight,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.initial_std.is_finite() && self.initial_std > 0.0) {
            return Err(Error::invalid(
                "initial_std",
                self.initial_std,
                "must be finite and > 0",
            ));
        }
        if self.diversity_samples == 0 {
            return Err(Error::invalid(
                "diversity_samples",
                0,
                "at least one sample",
            ));
        }
        if self.diversity_via_point >= self.via_points.len() {
            return Err(Error::invalid(
                "diversity_via_point",
                self.diversity_via_point,
                format!("only {} via-point sets", self.via_points.len()),
            ));
        }
        Ok(())
    }
}

/// Resolves the URDF path: as given, or relative to the crate's source directory.
fn resolve_urdf(path: &Path) -> PathBuf {
    if path.is_relative() && !path.exists() {
        let in_crate = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
        if in_crate.exists() {
            return in_crate;
        }
    }
    path.to_path_buf()
}

/// The name of the via-point term for `step` (`via_point_cost_50`, …).
fn term_name(step: usize) -> &'static str {
    match step {
        50 => "via_point_cost_50",
        100 => "via_point_cost_100",
        // Rare (non-default configs): one small leak per task construction.
        other => Box::leak(format!("via_point_cost_{other}").into_boxed_str()),
    }
}

/// The term name of the acceleration penalty.
pub const ACCELERATION_TERM: &str = "acceleration_penalty";

/// The reaching task on a URDF arm.
#[derive(Debug, Clone)]
pub struct ReachTask {
    config: ReachTaskConfig,
    chain: PlanarChain,
    goal: Vec<f64>,
    term_names: Vec<&'static str>,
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
}

impl std::fmt::Debug for ReachWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReachWorker")
            .field("backend", &self.simulator.backend())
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
}

impl ReachTask {
    /// Loads the URDF once and checks the configuration against the arm.
    ///
    /// # Errors
    /// Any URDF error ([`Error::Urdf`] naming the path, …), [`Error::InvalidParameter`] for a bad
    /// setting, or a simulator that cannot be built for the arm.
    pub fn new(config: ReachTaskConfig) -> Result<Self> {
        config.validate()?;
        let chain = PlanarChain::from_urdf_file(resolve_urdf(&config.urdf))?;
        let dof = chain.dof();
        let goal = if config.goal.is_empty() {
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
        let term_names = config
            .via_points
            .iter()
            .map(|v| term_name(v.step))
            .collect();
        let task = Self {
            config,
            chain,
            goal,
            term_names,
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
            goal: self.goal.clone(),
            term_names,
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

    /// The start pose q₀(s) = (start_angle + s, 0, …).
    #[must_use]
    pub fn start_pose(&self, s: f64) -> Vec<f64> {
        let mut q = vec![0.0; self.chain.dof()];
        q[0] = self.config.start_angle + s;
        q
    }

    /// The DMP goal.
    #[must_use]
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// Runs the episode, calling `visit` with the simulated state after each step (and with step
    /// 0 = the start), and returns the reward terms.
    fn run(
        &self,
        worker: &mut ReachWorker,
        context: &DVector<f64>,
        action: &DVector<f64>,
        with_acceleration: bool,
        mut visit: impl FnMut(usize, &dyn ArmSimulator),
    ) -> Result<Evaluation> {
        if context.len() != 1 {
            return Err(Error::ShapeMismatch {
                what: "reaching task context",
                expected: "1".into(),
                got: context.len().to_string(),
            });
        }
        if !context[0].is_finite() {
            return Err(Error::NonFinite {
                what: "reaching task context",
            });
        }
        // Length and finiteness of the weights are checked by the DMP (typed errors).
        let q0 = self.start_pose(context[0]);
        let ReachWorker {
            simulator,
            trajectory,
            dmp,
            tips,
        } = worker;
        dmp.rollout_into(&q0, &self.goal, action.as_slice(), trajectory)?;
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
            simulator.step_tracking(&JointReference::new(q, qd, qdd))?;
            let after = k + 1;
            visit(after, simulator.as_ref());
            for (i, via) in vias.iter().enumerate() {
                if via.step == after {
                    tips[i] = simulator.tip_position();
                }
            }
        }
        let mut terms: Vec<RewardTerm> = vias
            .iter()
            .zip(tips.iter())
            .zip(&self.term_names)
            .map(|((via, tip), name)| RewardTerm {
                name,
                value: -self.config.via_point_weight * nearest_squared_distance(*tip, &via.points),
            })
            .collect();
        if with_acceleration {
            terms.push(RewardTerm {
                name: ACCELERATION_TERM,
                value: -self.config.acceleration_weight * trajectory.acceleration_penalty(),
            });
        }
        let evaluation = Evaluation::from_terms(terms);
        if !evaluation.reward.is_finite() {
            return Err(Error::Simulation {
                reason: format!("non-finite reward {} (tips {:?})", evaluation.reward, tips),
            });
        }
        Ok(evaluation)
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
        Ok(Rollout {
            tip,
            joints,
            evaluation,
        })
    }

    /// The episode's via-point terms only (no acceleration penalty), as the diversity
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
        for (o, option) in policy.options.iter().enumerate() {
            if !live.get(o).copied().unwrap_or(false) {
                continue;
            }
            let mut total = 0.0;
            let mut terms = vec![0.0; self.config.via_points.len()];
            for _ in 0..n {
                let s = self.sample_context(rng);
                let a = option.sample(&policy.option_features.of(s.as_slice()), rng);
                let e = self.evaluate_via_points(worker, &s, &a)?;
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

    /// The leave-one-out diversity of SPEC.md §3 / thesis Fig. 5.14: for each point of the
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
            simulator: make_simulator(&self.chain, &self.config.sim)?,
            trajectory: Trajectory::new(),
            dmp: Dmp::new(self.chain.dof(), self.config.dmp)?,
            tips: Vec::with_capacity(self.config.via_points.len()),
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
        let mut metrics = vec![Metric {
            name: "leave_one_out_diversity".into(),
            value: total,
        }];
        let set = self.config.diversity_via_point;
        let step = self.config.via_points[set].step;
        for (i, v) in per_point.iter().enumerate() {
            metrics.push(Metric {
                name: format!("leave_one_out_without_p{step}_{i}").into(),
                value: *v,
            });
        }
        // The best option on the unaltered task, and its via-point costs.
        let scores = self.option_scores(worker, policy, live, rng)?;
        if let Some((o, reward, terms)) = scores.into_iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
            metrics.push(Metric {
                name: "best_option".into(),
                value: o as f64,
            });
            metrics.push(Metric {
                name: "best_option_via_point_reward".into(),
                value: reward,
            });
            for (name, t) in self.term_names.iter().zip(terms) {
                metrics.push(Metric {
                    name: format!("best_option_{name}").into(),
                    value: t,
                });
            }
        }
        Ok(metrics)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Backend;

    fn task(backend: Backend) -> ReachTask {
        ReachTask::new(ReachTaskConfig {
            sim: SimConfig::default().with_backend(backend),
            ..ReachTaskConfig::default()
        })
        .unwrap()
    }

    fn name_of(config: ReachTaskConfig) -> &'static str {
        match config.validate() {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("expected an invalid parameter, got {other:?}"),
        }
    }

    #[test]
    fn zero_weights_give_a_finite_reward_that_sums_its_terms() {
        let t = task(Backend::Analytic);
        let mut w = t.worker().unwrap();
        let s = DVector::from_element(1, 0.1);
        let a = DVector::zeros(t.action_dim());
        let e = t.evaluate(&mut w, &s, &a).unwrap();
        assert!(e.reward.is_finite() && e.reward < 0.0, "{e:?}");
        let names: Vec<_> = e.terms.iter().map(|t| t.name).collect();
        assert_eq!(
            names,
            [
                "via_point_cost_50",
                "via_point_cost_100",
                "acceleration_penalty"
            ]
        );
        assert!(e.terms.iter().all(|t| t.value <= 0.0));
        let sum: f64 = e.terms.iter().map(|t| t.value).sum();
        assert!((sum - e.reward).abs() <= 1e-9 * e.reward.abs());
        // Without forcing the DMP goes straight to the goal through the joint space: at the end
        // the arm points right, (3, 0), 1 m from both P100 points at most.
        let r = t.rollout(&mut w, &s, &a).unwrap();
        let end = r.tip.last().unwrap();
        assert!((end[0] - 3.0).abs() < 0.2 && end[1].abs() < 0.2, "{end:?}");
        assert_eq!(r.evaluation, e);
    }

    #[test]
    fn rollout_starts_at_fk_of_q0() {
        let t = task(Backend::Rapier);
        let mut w = t.worker().unwrap();
        let s = 0.3;
        let a = DVector::from_fn(t.action_dim(), |i, _| (i as f64 - 7.0) * 20.0);
        let r = t.rollout(&mut w, &DVector::from_element(1, s), &a).unwrap();
        assert_eq!(r.tip.len(), 101);
        assert_eq!(r.joints.len(), 101);
        let fk = t.chain().tip_position(&t.start_pose(s)).unwrap();
        // rapier keeps its state in f32.
        assert!(
            (r.tip[0][0] - fk[0]).abs() < 1e-5 && (r.tip[0][1] - fk[1]).abs() < 1e-5,
            "{:?} vs {fk:?}",
            r.tip[0]
        );
        // q0 = (π + s, 0, 0): the arm points left, 3 m long.
        assert!((fk[0] - 3.0 * (std::f64::consts::PI + s).cos()).abs() < 1e-9);
        assert!((r.joints[0][0] - (std::f64::consts::PI + s)).abs() < 1e-5);
    }

    #[test]
    fn backends_agree_on_the_reward() {
        let (ta, tr) = (task(Backend::Analytic), task(Backend::Rapier));
        let (mut wa, mut wr) = (ta.worker().unwrap(), tr.worker().unwrap());
        let s = DVector::from_element(1, -0.2);
        let a = DVector::from_fn(15, |i, _| ((i * 7 % 11) as f64 - 5.0) * 40.0);
        let ra = ta.rollout(&mut wa, &s, &a).unwrap();
        let rr = tr.rollout(&mut wr, &s, &a).unwrap();
        let (ea, er) = (&ra.evaluation, &rr.evaluation);
        let gap = ra
            .tip
            .iter()
            .zip(&rr.tip)
            .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
            .fold(0.0, f64::max);
        eprintln!(
            "analytic {} rapier {} max tip gap {gap:.4} m",
            ea.reward, er.reward
        );
        // Same reference, so the acceleration terms are identical; the via-point terms differ by
        // the backends' integration error (rapier: first order, f32).
        assert_eq!(ea.terms[2], er.terms[2]);
        assert!(
            (ea.reward - er.reward).abs() < 0.03 * ea.reward.abs(),
            "analytic {ea:?} rapier {er:?}"
        );
        // Measured: 1.6 % apart in reward, 5.9 cm at most between the tips (fast swing, 1 substep).
        assert!(gap < 0.1, "{gap}");
    }

    #[test]
    fn non_finite_and_misshaped_actions_are_typed_errors() {
        let t = task(Backend::Analytic);
        let mut w = t.worker().unwrap();
        let s = DVector::from_element(1, 0.0);
        let mut a = DVector::zeros(15);
        a[4] = f64::NAN;
        assert!(matches!(
            t.evaluate(&mut w, &s, &a),
            Err(Error::DmpNonFinite { .. })
        ));
        assert!(matches!(
            t.evaluate(&mut w, &s, &DVector::zeros(14)),
            Err(Error::DmpWeightCount { .. })
        ));
        assert!(matches!(
            t.evaluate(&mut w, &DVector::zeros(2), &DVector::zeros(15)),
            Err(Error::ShapeMismatch { .. })
        ));
    }

    #[test]
    fn initial_policy_follows_the_spec() {
        let t = task(Backend::Analytic);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let p = t.initial_policy(10, &mut rng).unwrap();
        assert_eq!(p.len(), 10);
        assert_eq!(p.option_features, Features::Linear);
        assert_eq!(p.gating_features, Features::Quadratic);
        let o = &p.options[0];
        assert_eq!((o.gain().nrows(), o.gain().ncols()), (15, 1));
        assert!(o.gain().iter().all(|g| *g == 0.0));
        assert!((o.covariance()[(3, 3)] - 62_500.0).abs() < 1e-9);
        let all: Vec<f64> = p
            .options
            .iter()
            .flat_map(|o| o.bias().iter().copied())
            .collect();
        let var = all.iter().map(|b| b * b).sum::<f64>() / all.len() as f64;
        assert!(var.sqrt() > 180.0 && var.sqrt() < 320.0, "{}", var.sqrt());
    }

    use rand::SeedableRng;

    #[test]
    fn leave_one_out_diversity_sums_three_removals() {
        let t = task(Backend::Analytic);
        let mut w = t.worker().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let p = t.initial_policy(2, &mut rng).unwrap();
        let m = t
            .final_metrics(&mut w, &p, &[true, true], &mut rng)
            .unwrap();
        let get = |n: &str| m.iter().find(|x| x.name == n).unwrap().value;
        let total = get("leave_one_out_diversity");
        let parts: f64 = (0..3)
            .map(|i| get(&format!("leave_one_out_without_p50_{i}")))
            .sum();
        assert!(total.is_finite() && total < 0.0);
        assert!((total - parts).abs() < 1e-9 * total.abs());
        assert!(get("best_option_via_point_cost_50") <= 0.0);
        assert!(get("best_option_via_point_cost_100") <= 0.0);
    }

    #[test]
    fn without_point_removes_one_point() {
        let c = ReachTaskConfig::default().without_point(0, 1).unwrap();
        assert_eq!(c.via_points[0].points, vec![[-1.0, 2.0], [1.0, 2.0]]);
        assert!(ReachTaskConfig::default().without_point(2, 0).is_err());
        assert!(ReachTaskConfig::default().without_point(1, 2).is_err());
        let one = c.without_point(0, 0).unwrap();
        assert!(one.without_point(0, 0).is_err());
    }

    #[test]
    fn default_config_is_valid() {
        ReachTaskConfig::default().validate().unwrap();
    }

    #[test]
    fn rejects_bad_context_range() {
        let c = ReachTaskConfig {
            context_range: (0.5, -0.5),
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "context_range");
    }

    #[test]
    fn rejects_non_finite_start_angle() {
        let c = ReachTaskConfig {
            start_angle: f64::NAN,
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "start_angle");
    }

    #[test]
    fn rejects_non_finite_goal() {
        let c = ReachTaskConfig {
            goal: vec![0.0, f64::INFINITY, 0.0],
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "goal");
    }

    #[test]
    fn rejects_goal_of_wrong_length() {
        let c = ReachTaskConfig {
            goal: vec![0.0, 0.0],
            ..ReachTaskConfig::default()
        };
        assert!(matches!(
            ReachTask::new(c),
            Err(Error::InvalidParameter { name: "goal", .. })
        ));
    }

    #[test]
    fn rejects_bad_dmp() {
        let c = ReachTaskConfig {
            dmp: DmpConfig {
                basis_functions: 0,
                ..DmpConfig::default()
            },
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "basis_functions");
    }

    #[test]
    fn rejects_mismatched_dt() {
        let c = ReachTaskConfig {
            sim: SimConfig::default().with_dt(0.005),
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "sim.dt");
    }

    #[test]
    fn rejects_bad_sim() {
        let c = ReachTaskConfig {
            sim: SimConfig::default().with_substeps(0),
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "substeps");
    }

    #[test]
    fn rejects_no_via_points() {
        let c = ReachTaskConfig {
            via_points: Vec::new(),
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "via_points");
    }

    #[test]
    fn rejects_via_point_step_out_of_range() {
        for step in [0, 101] {
            let mut c = ReachTaskConfig::default();
            c.via_points[1].step = step;
            assert_eq!(name_of(c), "via_points.step");
        }
    }

    #[test]
    fn rejects_empty_or_non_finite_points() {
        let mut c = ReachTaskConfig::default();
        c.via_points[0].points.clear();
        assert_eq!(name_of(c), "via_points.points");
        let mut c = ReachTaskConfig::default();
        c.via_points[0].points[0][1] = f64::NAN;
        assert_eq!(name_of(c), "via_points.points");
    }

    #[test]
    fn rejects_negative_via_point_weight() {
        let c = ReachTaskConfig {
            via_point_weight: -1.0,
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "via_point_weight");
    }

    #[test]
    fn rejects_non_finite_acceleration_weight() {
        let c = ReachTaskConfig {
            acceleration_weight: f64::NAN,
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "acceleration_weight");
    }

    #[test]
    fn rejects_non_positive_initial_std() {
        let c = ReachTaskConfig {
            initial_std: 0.0,
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "initial_std");
    }

    #[test]
    fn rejects_zero_diversity_samples() {
        let c = ReachTaskConfig {
            diversity_samples: 0,
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "diversity_samples");
    }

    #[test]
    fn rejects_diversity_set_out_of_range() {
        let c = ReachTaskConfig {
            diversity_via_point: 2,
            ..ReachTaskConfig::default()
        };
        assert_eq!(name_of(c), "diversity_via_point");
    }

    #[test]
    fn missing_urdf_names_the_path() {
        let c = ReachTaskConfig {
            urdf: PathBuf::from("/nonexistent/arm.urdf"),
            ..ReachTaskConfig::default()
        };
        match ReachTask::new(c) {
            Err(Error::Urdf { path, .. }) => assert!(path.contains("/nonexistent/arm.urdf")),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn five_link_arm_has_25_weights() {
        let t = ReachTask::new(ReachTaskConfig {
            urdf: PathBuf::from("robots/planar_5link.urdf"),
            sim: SimConfig::default().with_backend(Backend::Analytic),
            ..ReachTaskConfig::default()
        })
        .unwrap();
        assert_eq!(t.action_dim(), 25);
        let mut w = t.worker().unwrap();
        let e = t
            .evaluate(&mut w, &DVector::from_element(1, 0.0), &DVector::zeros(25))
            .unwrap();
        assert!(e.reward.is_finite());
    }
}
