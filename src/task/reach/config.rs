//! The reaching task's configuration (defaults: docs/defaults.md).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::obstacles::{Obstacle, MAX_OBSTACLES, MAX_OBSTACLE_SIZE};
use crate::dmp::DmpConfig;
use crate::policy::Features;
use crate::robot::SimConfig;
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

/// The task's parameters. Defaults: docs/defaults.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachTaskConfig {
    /// The arm. Default `robots/planar_3link.urdf`; a relative path is taken from the working
    /// directory (a task file's from the file's own directory).
    pub urdf: PathBuf,
    /// The link whose frame is the tip the via-points measure; `None` = the arm's own tip (the
    /// deepest link fixed to the last body, or the far end of the last link's geometry when
    /// nothing is fixed to it, see [`PlanarChain::tip_frame`](crate::robot::PlanarChain::tip_frame)).
    /// Default `None`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tip: Option<String>,
    /// Context s ~ U(lo, hi). Default (−0.5, 0.5).
    pub context_range: (f64, f64),
    /// First joint's start angle before the context is added: q₀ = (start_angle + s, 0, …).
    /// Default π (pointing left). Used only while `start_pose` is empty.
    pub start_angle: f64,
    /// The full start pose, one entry per joint, to which the context is added on joint 1:
    /// q₀ = (start_pose₁ + s, start_pose₂, …). Empty = (start_angle, 0, …). A locked joint
    /// (lower = upper, with position limits enforced) starts at its lock angle whatever this
    /// says. Default empty.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub start_pose: Vec<f64>,
    /// DMP goal, one entry per joint; empty = all zeros (pointing right), a locked joint's at
    /// its lock angle. Default empty.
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
    /// Static obstacles (circles, boxes, capsules). With any, the reward gains the term
    /// `obstacle_penalty` (see [`super::obstacles`]); without, the terms are the via-points'
    /// and the acceleration penalty only. Default none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<Obstacle>,
    /// Radius of every link's capsule for the obstacle penalty (m); 0 = a segment. Default
    /// 0.03 (the shipped URDFs' visual cylinders).
    #[serde(skip_serializing_if = "is_default_link_radius")]
    pub link_radius: f64,
    /// w_obs, the weight of the obstacle penalty. Default 1e5.
    #[serde(skip_serializing_if = "is_default_obstacle_weight")]
    pub obstacle_weight: f64,
    /// The distance (m) below which a link is penalised for nearing an obstacle. Default 0.05.
    #[serde(skip_serializing_if = "is_default_obstacle_clearance")]
    pub obstacle_clearance: f64,
}

/// Default `link_radius` (m): the radius of the shipped URDFs' visual cylinders.
pub const DEFAULT_LINK_RADIUS: f64 = 0.03;
/// Default `obstacle_weight`: ten times `via_point_weight`, because a link swings through an
/// obstacle in about 0.1 s (10 steps), so that a penetration p held that long costs about as
/// much as missing a via-point by p (docs/defaults.md).
pub const DEFAULT_OBSTACLE_WEIGHT: f64 = 1e5;
/// Default `obstacle_clearance` (m): a margin a little under a link's diameter, so that the
/// penalty starts before contact and points away from the obstacle (docs/defaults.md).
pub const DEFAULT_OBSTACLE_CLEARANCE: f64 = 0.05;

// The obstacle settings are written to `run.json` only when they differ from their defaults,
// so that a run without obstacles records exactly what it did before they existed.
fn is_default_link_radius(v: &f64) -> bool {
    *v == DEFAULT_LINK_RADIUS
}
fn is_default_obstacle_weight(v: &f64) -> bool {
    *v == DEFAULT_OBSTACLE_WEIGHT
}
fn is_default_obstacle_clearance(v: &f64) -> bool {
    *v == DEFAULT_OBSTACLE_CLEARANCE
}

impl Default for ReachTaskConfig {
    fn default() -> Self {
        Self {
            urdf: PathBuf::from("robots/planar_3link.urdf"),
            tip: None,
            context_range: (-0.5, 0.5),
            start_angle: std::f64::consts::PI,
            start_pose: Vec::new(),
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
            obstacles: Vec::new(),
            link_radius: DEFAULT_LINK_RADIUS,
            obstacle_weight: DEFAULT_OBSTACLE_WEIGHT,
            obstacle_clearance: DEFAULT_OBSTACLE_CLEARANCE,
        }
    }
}

/// Most control steps of one episode: 100,000 (1000 s at the default dt). Our choice, because
/// that is 1000 times the thesis's 100 steps (§5.2), the DMP tabulates its forcing term per
/// step and joint, and a larger value is a typo that would allocate without bound (`u64::MAX`
/// steps overflowed a vector's capacity).
pub const MAX_EPISODE_STEPS: usize = 100_000;
/// Most DMP basis functions per joint: 100. Our choice, because the thesis uses 5 (§5.2) and
/// the policy's covariance is d × d with d = joints × basis functions.
pub const MAX_BASIS_FUNCTIONS: usize = 100;
/// Most samples per option in the diversity evaluation: 100,000. Our choice, because the
/// default 20 already resolve the metric and a larger value only makes the final evaluation of
/// a run take hours.
pub const MAX_DIVERSITY_SAMPLES: usize = 100_000;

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

    /// Checks every value that does not need the URDF (see [`ReachTask::new`](super::ReachTask::new) for the rest).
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
        if self.start_pose.iter().any(|q| !q.is_finite()) {
            return Err(Error::invalid(
                "start_pose",
                format!("{:?}", self.start_pose),
                "must be finite",
            ));
        }
        // Both set: one of them would be silently ignored.
        if !self.start_pose.is_empty() && self.start_angle != Self::default().start_angle {
            return Err(Error::invalid(
                "start_angle",
                self.start_angle,
                "is not used when start_pose is given: put the first joint's angle in start_pose",
            ));
        }
        if self.goal.iter().any(|g| !g.is_finite()) {
            return Err(Error::invalid(
                "goal",
                format!("{:?}", self.goal),
                "must be finite",
            ));
        }
        if self.dmp.steps > MAX_EPISODE_STEPS {
            return Err(Error::invalid(
                "dmp.steps",
                self.dmp.steps,
                format!("at most {MAX_EPISODE_STEPS} control steps per episode"),
            ));
        }
        if self.dmp.basis_functions > MAX_BASIS_FUNCTIONS {
            return Err(Error::invalid(
                "dmp.basis_functions",
                self.dmp.basis_functions,
                format!("at most {MAX_BASIS_FUNCTIONS} per joint"),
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
        // The options start with covariance σ²I: σ² must neither underflow to 0 (or a
        // subnormal) nor overflow.
        let variance = self.initial_std * self.initial_std;
        if !(self.initial_std > 0.0 && variance.is_normal()) {
            return Err(Error::invalid(
                "initial_std",
                self.initial_std,
                "must be > 0 with σ² a finite normal number (about 1.5e-154 ≤ σ ≤ 1.3e154)",
            ));
        }
        if self.diversity_samples == 0 || self.diversity_samples > MAX_DIVERSITY_SAMPLES {
            return Err(Error::invalid(
                "diversity_samples",
                self.diversity_samples,
                format!("between 1 and {MAX_DIVERSITY_SAMPLES}"),
            ));
        }
        if self.diversity_via_point >= self.via_points.len() {
            return Err(Error::invalid(
                "diversity_via_point",
                self.diversity_via_point,
                format!("only {} via-point sets", self.via_points.len()),
            ));
        }
        self.validate_obstacles()
    }

    /// The obstacles and their settings.
    fn validate_obstacles(&self) -> Result<()> {
        if self.obstacles.len() > MAX_OBSTACLES {
            return Err(Error::invalid(
                "obstacles",
                format!("{} obstacles", self.obstacles.len()),
                format!("at most {MAX_OBSTACLES}"),
            ));
        }
        for (i, obstacle) in self.obstacles.iter().enumerate() {
            obstacle.validate(i)?;
        }
        for (name, value) in [
            ("link_radius", self.link_radius),
            ("obstacle_clearance", self.obstacle_clearance),
        ] {
            if !(value.is_finite() && (0.0..=MAX_OBSTACLE_SIZE).contains(&value)) {
                return Err(Error::invalid(name, value, "must be between 0 and 1000 m"));
            }
        }
        if !(self.obstacle_weight.is_finite() && self.obstacle_weight >= 0.0) {
            return Err(Error::invalid(
                "obstacle_weight",
                self.obstacle_weight,
                "must be finite and ≥ 0",
            ));
        }
        Ok(())
    }
}
