//! Planar robot arms: a URDF loader, kinematics, dynamics and two simulators.
//!
//! - [`PlanarChain`] (model, loaded by [`PlanarChain::from_urdf_file`]) is the plain description
//!   every other part reads; forward kinematics are methods on it.
//! - [`ChainDynamics`] is recursive Newton–Euler inverse dynamics, the mass matrix and a forward
//!   integrator in f64.
//! - [`ArmPhysics`] is what a simulator must provide (reset, step with torques, state);
//!   [`ArmSimulator`] adds PD + feedforward tracking, written once in [`Tracker`] and put on any
//!   physics by [`TrackedArm`]. The built-in backends are [`RapierArm`] (rapier2d multibody, the
//!   reference) and [`AnalyticArm`] (the fast analytic integrator); [`SimulatorFactory`] plugs
//!   any simulator into the reaching task.
//! - [`damage`] turns a URDF into a damaged one (a stuck or offset joint, a longer link, a
//!   weaker motor, a payload), as URDF text again.
//! - [`report`] renders a chain for people (check_urdf style), FK as JSON and passive
//!   simulations as CSV.

pub mod damage;
mod damage_links;
pub mod fk;
pub mod model;
pub mod report;
pub mod urdf;
mod urdf_chain;
pub mod urdf_checks;
mod urdf_geometry;

pub use damage::{damage_urdf, Damage, DamagedUrdf};
pub use fk::NamedPose;
pub use model::{
    JointKind, JointLimits, PlanarBody, PlanarChain, PlanarFrame, PlanarInertia, PlanarJoint,
    PlanarPose, Plane,
};
pub mod analytic;
mod analytic_lanes;
pub mod batch;
pub mod controller;
pub mod dynamics;
mod lanes_step;
pub mod sim;
mod sim_arm;
mod sim_batch;
pub mod simulator;
mod trig;

pub use analytic::AnalyticArm;
pub use analytic_lanes::{AnalyticLanes, GROUP};
pub use batch::{make_batch, ArmBatch, ArmLoop, DEFAULT_ANALYTIC_LANES, MAX_LANES};
pub use controller::{JointReference, Tracker, TrackingGains};
pub use dynamics::ChainDynamics;
pub use report::{describe, fk_json, simulate_csv, write_simulation_csv, MAX_SIMULATION_STEPS};
pub use sim::RapierArm;
pub use sim_batch::{RapierBatch, DEFAULT_RAPIER_LANES};
pub use simulator::{
    make_simulator, ArmPhysics, ArmSimulator, Backend, BuildSimulator, SimConfig, SimulatorFactory,
    TrackedArm, MAX_SUBSTEPS,
};
