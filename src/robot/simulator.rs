//! The simulator interfaces and how to pick a built-in backend.
//!
//! [`ArmPhysics`] is the physics alone (reset, step with torques, state); [`ArmSimulator`] adds
//! reference tracking. The tracking law is written once, in [`Tracker`]; [`TrackedArm`] puts it
//! on any [`ArmPhysics`]. The built-in backends fuse the same law into their step instead (see
//! [`super::RapierArm`] and [`super::AnalyticArm`] for why), [`make_simulator`] builds them, and
//! [`SimulatorFactory`] tells the reaching task how to build one simulator per worker, and
//! ([`SimulatorFactory::build_batch`]) one batch of simulators per worker: the reaching task
//! evaluates its episodes many at a time on an [`super::ArmBatch`] (see [`super::batch`]),
//! with the same bits as one at a time.

use serde::{Deserialize, Serialize};

use super::analytic::AnalyticArm;
use super::controller::{check_same_dt, JointReference, Tracker, TrackingGains};
use super::model::PlanarChain;
use super::sim::RapierArm;
use crate::{Error, Result};

/// Which simulator runs the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// rapier2d multibody with force-based joint motors (the reference backend).
    #[default]
    Rapier,
    /// The analytic planar dynamics with the same control law (≈ 18× faster on the 3-link arm).
    Analytic,
}

impl std::str::FromStr for Backend {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "rapier" => Ok(Self::Rapier),
            "analytic" => Ok(Self::Analytic),
            _ => Err(Error::InvalidParameter {
                name: "backend",
                value: s.to_owned(),
                reason: "expected `rapier` or `analytic`".into(),
            }),
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Rapier => "rapier",
            Self::Analytic => "analytic",
        })
    }
}

/// Most rapier substeps per step: 1000. Our choice, because each substep is a full rapier
/// solve, so 1000 already make an episode ~1000 times slower than the default 1, and a larger
/// value (a typo, `u64::MAX`) would hang the first step.
pub const MAX_SUBSTEPS: usize = 1000;

/// Simulation settings shared by both backends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Which simulator.
    pub backend: Backend,
    /// Control and integration step (s); default 0.01 (docs/defaults.md).
    pub dt: f64,
    /// Gravity in the URDF root frame (m/s²); projected into the plane. Default: none (docs/defaults.md).
    pub gravity_world: [f64; 3],
    /// Rapier substeps per step (`IntegrationParameters::num_solver_iterations`); default 1.
    /// The analytic backend always takes one step.
    pub substeps: usize,
    /// Tracking gains.
    pub gains: TrackingGains,
    /// Enforce the URDF position limits (rapier joint limits; an inelastic stop analytically).
    pub enforce_position_limits: bool,
    /// Enforce the URDF effort limits (see [`super::controller`] for the split).
    pub enforce_effort_limits: bool,
    /// Episodes a worker simulates at once ([`super::ArmBatch`]), 1..=[`super::MAX_LANES`].
    /// Default `None`: the backend's own, [`super::DEFAULT_RAPIER_LANES`] or
    /// [`super::DEFAULT_ANALYTIC_LANES`] (1 for a user-written simulator). Results are the same
    /// bits whatever the value; only the speed changes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lanes: Option<usize>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            backend: Backend::Rapier,
            dt: 0.01,
            gravity_world: [0.0; 3],
            substeps: 1,
            gains: TrackingGains::default(),
            enforce_position_limits: true,
            enforce_effort_limits: true,
            lanes: None,
        }
    }
}

impl SimConfig {
    /// With another backend.
    #[must_use]
    pub fn with_backend(mut self, backend: Backend) -> Self {
        self.backend = backend;
        self
    }

    /// With another step.
    #[must_use]
    pub fn with_dt(mut self, dt: f64) -> Self {
        self.dt = dt;
        self
    }

    /// With gravity (root frame).
    #[must_use]
    pub fn with_gravity(mut self, gravity_world: [f64; 3]) -> Self {
        self.gravity_world = gravity_world;
        self
    }

    /// With another number of rapier substeps.
    #[must_use]
    pub fn with_substeps(mut self, substeps: usize) -> Self {
        self.substeps = substeps;
        self
    }

    /// With other gains.
    #[must_use]
    pub fn with_gains(mut self, gains: TrackingGains) -> Self {
        self.gains = gains;
        self
    }

    /// With or without position limits.
    #[must_use]
    pub fn with_position_limits(mut self, enforce: bool) -> Self {
        self.enforce_position_limits = enforce;
        self
    }

    /// With or without effort limits.
    #[must_use]
    pub fn with_effort_limits(mut self, enforce: bool) -> Self {
        self.enforce_effort_limits = enforce;
        self
    }

    /// With another number of episodes per batch.
    #[must_use]
    pub fn with_lanes(mut self, lanes: usize) -> Self {
        self.lanes = Some(lanes);
        self
    }

    /// Checks the values.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the bad value.
    pub fn validate(&self) -> Result<()> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(Error::InvalidParameter {
                name: "dt",
                value: self.dt.to_string(),
                reason: "must be finite and positive".into(),
            });
        }
        if self.substeps == 0 || self.substeps > MAX_SUBSTEPS {
            return Err(Error::InvalidParameter {
                name: "substeps",
                value: self.substeps.to_string(),
                reason: format!("between 1 and {MAX_SUBSTEPS}"),
            });
        }
        // Our choice: 1e6 m/s² (10⁵ g) is far beyond any experiment, and 1e300 overflowed
        // the first step's torques to inf.
        if self
            .gravity_world
            .iter()
            .any(|g| !(g.is_finite() && g.abs() <= 1e6))
        {
            return Err(Error::InvalidParameter {
                name: "gravity_world",
                value: format!("{:?}", self.gravity_world),
                reason: "must be finite, each component at most 1e6 m/s² in magnitude".into(),
            });
        }
        if let Some(lanes) = self.lanes {
            super::batch::check_lanes(lanes)?;
        }
        self.gains.validate()
    }
}

/// The physics of a simulated planar arm, in URDF joint coordinates: the part a backend must
/// write. Implement these seven methods for your own simulator and wrap it in [`TrackedArm`] to
/// get PD + feedforward tracking ([`Tracker`]) and a simulator [`crate::task::ReachTask`] can
/// drive; see `tests/user_simulator.rs` for one in about 30 lines.
pub trait ArmPhysics: Send {
    /// The chain being simulated (it fixes the DoFs, the joint order and the URDF model the
    /// tracker's feedforward uses).
    fn chain(&self) -> &PlanarChain;
    /// The step (s).
    fn dt(&self) -> f64;
    /// Starts an episode at `(q0, q̇0)`, time 0.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] unless both have one entry per DoF.
    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()>;
    /// One step with joint torques `tau` (N·m) held over the step. [`Tracker`] keeps its torques
    /// within the URDF effort limits; the built-in backends also clamp torques given here.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a `tau` of the wrong size; [`Error::Simulation`] if the
    /// dynamics cannot be solved or the state is no longer finite.
    fn step_torque(&mut self, tau: &[f64]) -> Result<()>;
    /// Joint positions (rad).
    fn q(&self) -> &[f64];
    /// Joint velocities (rad/s).
    fn qd(&self) -> &[f64];
    /// Simulated time since the last reset (s).
    fn time(&self) -> f64;

    /// A short name for messages and records (`rapier`, `analytic`); by default the type's name.
    fn name(&self) -> &str {
        std::any::type_name::<Self>()
    }
    /// Number of degrees of freedom.
    fn dof(&self) -> usize {
        self.chain().dof()
    }
    /// One step with zero torque: the arm swings under gravity and URDF damping. The default
    /// allocates the zero torques; the built-in backends do not.
    ///
    /// # Errors
    /// As [`ArmPhysics::step_torque`].
    fn step_passive(&mut self) -> Result<()> {
        let zeros = vec![0.0; self.dof()];
        self.step_torque(&zeros)
    }
    /// Tip position in plane coordinates.
    fn tip_position(&self) -> [f64; 2] {
        self.chain()
            .tip_position(self.q())
            .unwrap_or([f64::NAN, f64::NAN])
    }
}

/// A simulated arm that tracks joint references with PD + feedforward: what the reaching task
/// drives. [`TrackedArm`] gives it to any [`ArmPhysics`] through the shared [`Tracker`]; a
/// backend with a native servo implements it directly (as [`super::RapierArm`] does).
pub trait ArmSimulator: ArmPhysics {
    /// The tracking gains in use.
    fn gains(&self) -> TrackingGains;
    /// Changes the tracking gains (takes effect at the next step).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for negative or non-finite gains.
    fn set_gains(&mut self, gains: TrackingGains) -> Result<()>;
    /// One step tracking `reference` (taken at the start of the step) with PD + feedforward.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a reference of the wrong size; [`Error::Simulation`]
    /// if the dynamics cannot be solved.
    fn step_tracking(&mut self, reference: &JointReference<'_>) -> Result<()>;
    /// Joint torques of the last step (N·m): for tracking, feedforward plus PD.
    fn applied_torque(&self) -> &[f64];
}

/// Any [`ArmPhysics`] with the shared PD + feedforward [`Tracker`]: a full [`ArmSimulator`].
#[derive(Debug, Clone)]
pub struct TrackedArm<P> {
    physics: P,
    tracker: Tracker,
    /// The torques of the last step, whichever kind it was.
    applied: Vec<f64>,
}

impl<P: ArmPhysics> TrackedArm<P> {
    /// `physics` tracking with the gains, gravity and effort limits of `config` (whose
    /// `backend` is ignored).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad config or a `config.dt` that is not the simulator's.
    pub fn new(physics: P, config: &SimConfig) -> Result<Self> {
        let tracker = Tracker::new(physics.chain(), config)?;
        check_same_dt(physics.dt(), tracker.dt())?;
        let applied = vec![0.0; physics.dof()];
        Ok(Self {
            physics,
            tracker,
            applied,
        })
    }

    /// The wrapped simulator.
    #[must_use]
    pub fn physics(&self) -> &P {
        &self.physics
    }

    /// The wrapped simulator, mutably (for settings of your own; the tracker does not notice).
    pub fn physics_mut(&mut self) -> &mut P {
        &mut self.physics
    }

    /// The tracker.
    #[must_use]
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }
}

impl<P: ArmPhysics> ArmPhysics for TrackedArm<P> {
    fn chain(&self) -> &PlanarChain {
        self.physics.chain()
    }

    fn dt(&self) -> f64 {
        self.physics.dt()
    }

    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()> {
        self.physics.reset(q0, qd0)?;
        self.tracker.clear();
        self.applied.iter_mut().for_each(|t| *t = 0.0);
        Ok(())
    }

    fn step_torque(&mut self, tau: &[f64]) -> Result<()> {
        self.physics.step_torque(tau)?;
        if tau.len() == self.applied.len() {
            self.applied.copy_from_slice(tau);
        }
        Ok(())
    }

    fn q(&self) -> &[f64] {
        self.physics.q()
    }

    fn qd(&self) -> &[f64] {
        self.physics.qd()
    }

    fn time(&self) -> f64 {
        self.physics.time()
    }

    fn name(&self) -> &str {
        self.physics.name()
    }

    fn dof(&self) -> usize {
        self.physics.dof()
    }

    fn step_passive(&mut self) -> Result<()> {
        self.physics.step_passive()?;
        self.applied.iter_mut().for_each(|t| *t = 0.0);
        Ok(())
    }

    fn tip_position(&self) -> [f64; 2] {
        self.physics.tip_position()
    }
}

impl<P: ArmPhysics> ArmSimulator for TrackedArm<P> {
    fn gains(&self) -> TrackingGains {
        self.tracker.gains()
    }

    fn set_gains(&mut self, gains: TrackingGains) -> Result<()> {
        self.tracker.set_gains(gains)
    }

    fn step_tracking(&mut self, reference: &JointReference<'_>) -> Result<()> {
        self.tracker.step(&mut self.physics, reference)?;
        self.applied.copy_from_slice(self.tracker.applied_torque());
        Ok(())
    }

    fn applied_torque(&self) -> &[f64] {
        &self.applied
    }
}

/// `Ok` when every joint coordinate and velocity is finite, else the error both backends report.
/// The sum is one pass: a NaN or an infinity anywhere makes it non-finite (inf − inf is NaN).
pub(crate) fn check_finite_state(q: &[f64], qd: &[f64], time: f64) -> Result<()> {
    let sum: f64 = q.iter().sum::<f64>() + qd.iter().sum::<f64>();
    if sum.is_finite() {
        Ok(())
    } else {
        Err(Error::Simulation {
            reason: format!("state is not finite at t = {time}"),
        })
    }
}

/// A simulator of `chain` for `config`.
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad config; [`Error::Simulation`] if rapier refuses the chain.
pub fn make_simulator(chain: &PlanarChain, config: &SimConfig) -> Result<Box<dyn ArmSimulator>> {
    Ok(match config.backend {
        Backend::Rapier => Box::new(RapierArm::new(chain, config)?),
        Backend::Analytic => Box::new(AnalyticArm::new(chain, config)?),
    })
}

/// How to build a simulator for a chain and settings: the reaching task calls it once per
/// worker thread (so the closure must be `Send + Sync`). [`SimulatorFactory::built_in`] is
/// [`make_simulator`], which picks the backend from [`SimConfig::backend`]; plug a backend of your
/// own in with [`SimulatorFactory::new`].
#[derive(Clone)]
pub struct SimulatorFactory {
    /// `None` for the built-in backends (named by the config's `backend`).
    name: Option<String>,
    build: std::sync::Arc<BuildSimulator>,
}

/// The closure behind a [`SimulatorFactory`].
pub type BuildSimulator =
    dyn Fn(&PlanarChain, &SimConfig) -> Result<Box<dyn ArmSimulator>> + Send + Sync;

impl SimulatorFactory {
    /// A factory of user simulators called `name` (for messages and records).
    pub fn new(
        name: impl Into<String>,
        build: impl Fn(&PlanarChain, &SimConfig) -> Result<Box<dyn ArmSimulator>>
            + Send
            + Sync
            + 'static,
    ) -> Self {
        Self {
            name: Some(name.into()),
            build: std::sync::Arc::new(build),
        }
    }

    /// The built-in backends: [`make_simulator`].
    #[must_use]
    pub fn built_in() -> Self {
        Self {
            name: None,
            build: std::sync::Arc::new(make_simulator),
        }
    }

    /// The simulator's name for `config`: the user's name, or the built-in backend's.
    #[must_use]
    pub fn name(&self, config: &SimConfig) -> String {
        self.name
            .clone()
            .unwrap_or_else(|| config.backend.to_string())
    }

    /// A batch of simulators of `chain` for `config` for one worker: the built-in backends'
    /// own ([`super::make_batch`]); for a user-written simulator an [`super::ArmLoop`] of
    /// `config.lanes` (default 1) simulators from [`Self::build`].
    ///
    /// # Errors
    /// As [`Self::build`].
    pub fn build_batch(
        &self,
        chain: &PlanarChain,
        config: &SimConfig,
    ) -> Result<Box<dyn super::ArmBatch>> {
        if self.is_built_in() {
            return super::batch::make_batch(chain, config);
        }
        let arms = (0..config.lanes.unwrap_or(1))
            .map(|_| self.build(chain, config))
            .collect::<Result<Vec<_>>>()?;
        Ok(Box::new(super::ArmLoop::new(arms)?))
    }

    /// Whether this is [`SimulatorFactory::built_in`].
    #[must_use]
    pub fn is_built_in(&self) -> bool {
        self.name.is_none()
    }

    /// A simulator of `chain` for `config`, checked to simulate that chain's DoFs at `config.dt`.
    ///
    /// # Errors
    /// Whatever the closure reports; [`Error::ShapeMismatch`] or [`Error::InvalidParameter`]
    /// (`dt`) if the simulator it built does not match `chain` and `config`.
    pub fn build(&self, chain: &PlanarChain, config: &SimConfig) -> Result<Box<dyn ArmSimulator>> {
        let sim = (self.build)(chain, config)?;
        if sim.dof() != chain.dof() {
            return Err(Error::length(
                "simulator degrees of freedom",
                chain.dof(),
                sim.dof(),
            ));
        }
        check_same_dt(sim.dt(), config.dt)?;
        Ok(sim)
    }
}

impl Default for SimulatorFactory {
    fn default() -> Self {
        Self::built_in()
    }
}

impl std::fmt::Debug for SimulatorFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimulatorFactory")
            .field("name", &self.name.as_deref().unwrap_or("built-in"))
            .finish_non_exhaustive()
    }
}
