//! Dynamic Movement Primitives (Ijspeert et al. 2013 form): the trajectory generator of the reaching task.
//!
//! A learner's action is a DMP weight vector; [`Dmp::rollout`] turns it into the joint-space
//! reference [`Trajectory`] (q_ref, q̇_ref, q̈_ref per control step) that the tracking controller follows.

mod basis;
mod canonical;
mod config;
// The file is named after the type it defines, as the other modules are.
#[allow(clippy::module_inception)]
mod dmp;
mod trajectory;

pub use basis::{BasisFunctions, WIDTH_FACTOR};
pub use canonical::{CanonicalSystem, PHASE_DECAY};
pub use config::DmpConfig;
pub use dmp::Dmp;
pub use trajectory::Trajectory;
