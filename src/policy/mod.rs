//! Policies: linear-Gaussian options, the softmax gating and the mixed-options policy.

mod features;
mod gating;
mod linear_gaussian;
mod mixed;
mod sampler;

pub use features::Features;
pub use gating::{SoftmaxGating, LOG_PROBABILITY_FLOOR};
pub use linear_gaussian::{KlTerms, LinearGaussian};
pub use mixed::MixedOptions;
pub use sampler::Sampler;
