#![doc = include_str!("../README.md")]
#![deny(unsafe_code)]

pub mod dmp;
pub mod error;
pub mod experiment;
pub mod learner;
pub mod math;
pub mod policy;
pub mod robot;
pub mod task;

pub use error::{DualFailure, Error, Infeasibility, Result};

/// The types most programs need.
pub mod prelude {
    pub use crate::error::{Error, Result};
    pub use crate::experiment::{
        adapt, evaluate_options, run_experiment, run_trial, run_trial_from, AdaptConfig,
        AdaptReport, EvalConfig, FineTune, NoObserver, Observer, Observers, OptionsReport, Output,
        RunConfig,
    };
    pub use crate::learner::{
        Algorithm, Batch, HiRepsConfig, LHiRepsConfig, LHiRepsVariant, Learner, RepsConfig,
        RunShape, Update,
    };
    pub use crate::policy::{Features, LinearGaussian, MixedOptions, SoftmaxGating};
    pub use crate::robot::{ArmPhysics, ArmSimulator, SimulatorFactory, TrackedArm};
    pub use crate::task::{
        Evaluation, GaussianTask, GaussianTaskConfig, Metric, ReachTask, ReachTaskConfig,
        RewardTerm, Task,
    };
}
