//! What a run records: one row per trial × iteration, one per trial × iteration × option, and
//! the summary; written atomically so an interrupted run leaves only whole files.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// One trial × iteration (`metrics.csv`). The first eleven columns are the documented interface.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MetricsRow {
    /// Learner label.
    pub algo: String,
    /// K.
    pub options: usize,
    /// Trial index.
    pub trial: usize,
    /// Iteration index (0 = the initial policy's samples).
    pub iteration: usize,
    /// Normalised mean reward of the best option (highest mean reward in the last iteration),
    /// traced back over all iterations; NaN in an iteration where that option drew no samples
    /// (a HiREPS option that died and later came back).
    pub best_option_reward: f64,
    /// Options with p(o) > 1e-10, p(o) averaged over the batch's states.
    pub active_options: usize,
    /// The task's diversity score (NaN when the task has none).
    pub diversity: f64,
    /// Σ_o samples with q(o|s,a) > 1e-10.
    pub effective_samples: usize,
    /// Mean (normalised) reward of the iteration's new samples.
    pub mean_reward: f64,
    /// KL realised by the sample weights.
    pub kl_weights: f64,
    /// KL between the new and the old parametric policy.
    pub kl_policy: f64,
    /// The best live option's normalised reward without the best mode (Gaussian Task).
    pub best_option_reward_without_best_mode: f64,
    /// … without the two best modes (Gaussian Task).
    pub best_option_reward_without_two_best_modes: f64,
    /// κ used by the update.
    pub kappa: f64,
    /// Mean η over live options (reward units).
    pub eta: f64,
    /// Mean ξ over live options (reward units).
    pub xi: f64,
    /// Gating η (LHiREPS).
    pub gating_eta: f64,
    /// Gating β (LHiREPS).
    pub gating_beta: f64,
    /// E_s KL of the gating step.
    pub gating_kl: f64,
    /// E_s entropy of the gating after the step.
    pub gating_entropy: f64,
    /// Options that kept their parameters for lack of weight.
    pub dead_options: usize,
    /// Multipliers at a bound, `;`-separated.
    pub at_bound: String,
    /// Number of warnings the update raised.
    pub warnings: usize,
}

/// One trial × iteration × option (`options.csv`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct OptionRow {
    /// Learner label.
    pub algo: String,
    /// K.
    pub options: usize,
    /// Trial.
    pub trial: usize,
    /// Iteration.
    pub iteration: usize,
    /// Option index.
    pub option: usize,
    /// Normalised mean reward of the option's new samples (NaN when it drew none).
    pub mean_reward: f64,
    /// p(o) averaged over the batch's states.
    pub gating_probability: f64,
    /// Samples with q(o|s,a) > 1e-10.
    pub effective_samples: usize,
    /// η of the option's step (reward units).
    pub eta: f64,
    /// ξ of the option's step.
    pub xi: f64,
    /// κ of the option's step.
    pub kappa: f64,
    /// KL realised by the option's weights.
    pub kl_weights: f64,
    /// Whether it kept its parameters.
    pub dead: bool,
}

/// Writes `contents` to `path` through a temporary file and a rename, so that readers (and a
/// resumed run) never see a half-written file.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, contents).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Rows as CSV text (with a header).
pub fn to_csv<T: Serialize>(rows: &[T]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).map_err(|e| Error::Serialization {
            what: "csv row".into(),
            reason: e.to_string(),
        })?;
    }
    w.into_inner().map_err(|e| Error::Serialization {
        what: "csv".into(),
        reason: e.to_string(),
    })
}

/// A value as pretty JSON bytes.
pub fn to_json<T: Serialize + ?Sized>(value: &T, what: &str) -> Result<Vec<u8>> {
    serde_json::to_vec_pretty(value).map_err(|e| Error::Serialization {
        what: what.into(),
        reason: e.to_string(),
    })
}
