//! The interface both simulation backends implement, and how to pick one.

use serde::{Deserialize, Serialize};

use super::analytic::AnalyticArm;
use super::controller::{JointReference, TrackingGains};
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
#[serde(default)]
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
        self.gains.validate()
    }
}

/// A simulated planar arm: state in URDF joint coordinates, one control step at a time.
pub trait ArmSimulator: Send {
    /// Which backend this is.
    fn backend(&self) -> Backend;
    /// The chain being simulated.
    fn chain(&self) -> &PlanarChain;
    /// Number of degrees of freedom.
    fn dof(&self) -> usize {
        self.chain().dof()
    }
    /// The step (s).
    fn dt(&self) -> f64;
    /// The tracking gains in use.
    fn gains(&self) -> TrackingGains;
    /// Changes the tracking gains (takes effect at the next step).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for negative or non-finite gains.
    fn set_gains(&mut self, gains: TrackingGains) -> Result<()>;
    /// Starts an episode at `(q0, q̇0)`, time 0.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] unless both have one entry per DoF.
    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()>;
    /// One step tracking `reference` (taken at the start of the step) with PD + feedforward.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a reference of the wrong size; [`Error::Simulation`]
    /// if the dynamics cannot be solved.
    fn step_tracking(&mut self, reference: &JointReference<'_>) -> Result<()>;
    /// One step with given joint torques held over the step (clamped to the effort limits).
    ///
    /// # Errors
    /// As [`ArmSimulator::step_tracking`].
    fn step_torque(&mut self, tau: &[f64]) -> Result<()>;
    /// One step with zero torque: the arm swings under gravity and URDF damping.
    ///
    /// # Errors
    /// [`Error::Simulation`] if the dynamics cannot be solved.
    fn step_passive(&mut self) -> Result<()>;
    /// Joint positions (rad).
    fn q(&self) -> &[f64];
    /// Joint velocities (rad/s).
    fn qd(&self) -> &[f64];
    /// Joint torques of the last step: feedforward plus the PD law on the new state (N·m).
    fn applied_torque(&self) -> &[f64];
    /// Simulated time since the last reset (s).
    fn time(&self) -> f64;
    /// Tip position in plane coordinates.
    fn tip_position(&self) -> [f64; 2] {
        self.chain()
            .tip_position(self.q())
            .unwrap_or([f64::NAN, f64::NAN])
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
