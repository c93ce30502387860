//! The damage study's records and results directory: what is written per trained policy and
//! per oracle, and the guard that keeps a directory to one set of settings.

use std::path::Path;

use serde::{Deserialize, Serialize};
use versatile::experiment::records::{to_json, write_atomic};
use versatile::{Error, Result};

use super::StudyConfig;

/// What happened to one trained policy on one change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChangeRecord {
    /// The change's name.
    pub change: String,
    /// The variant (the index of the healthy best option's step-50 point); 0 for damages.
    pub variant: usize,
    /// The selected option's healthy mean reward.
    pub reward_healthy: f64,
    /// The healthy best option on the changed task (no adaptation).
    pub reward_before: f64,
    /// The selected option on the changed task (fresh episodes).
    pub reward_selected: f64,
    /// After fine-tuning (the fine-tuned policy's best option).
    pub reward_finetuned: Option<f64>,
    /// Success rates (every via-point within 5 cm) of the same three.
    pub success_before: Option<f64>,
    /// As above, the selected option.
    pub success_selected: Option<f64>,
    /// As above, after fine-tuning.
    pub success_finetuned: Option<f64>,
    /// Selection episodes spent (≤ budget).
    pub episodes_used: usize,
    /// The option the selection chose.
    pub selected_option: usize,
    /// (episodes used so far, best observed mean reward so far) after each selection episode.
    pub selection_curve: Vec<(usize, f64)>,
    /// (episodes so far, selection's included; the best option's mean reward) after each
    /// fine-tuning iteration.
    pub finetune_curve: Vec<(usize, f64)>,
}

/// One trained policy's results: its healthy evaluation and every change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// `lhireps-em-k10`, …
    pub learner: String,
    /// Trial index.
    pub trial: usize,
    /// The healthy best option's mean reward on the healthy task.
    pub healthy_reward: f64,
    /// The healthy best option.
    pub healthy_best_option: usize,
    /// The index of the step-50 point the healthy best option passes nearest.
    pub variant: usize,
    /// Live options of the trained policy.
    pub live_options: usize,
    /// One record per change, in [`super::changes::changes`] order.
    pub changes: Vec<ChangeRecord>,
}

/// The oracle of one changed task: REPS from scratch with the full budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OracleRecord {
    /// `<change>` or `<change>-p<variant>`.
    pub name: String,
    /// Each oracle trial's evaluated mean reward.
    pub rewards: Vec<f64>,
    /// Their best: the reference of every relative reward.
    pub best: f64,
    /// Their median (a typical single retraining).
    pub median: f64,
}

/// What [`run_study`](super::run_study) produced.
#[derive(Debug, Clone)]
pub struct StudyResults {
    /// One record per (learner, trial).
    pub trials: Vec<TrialRecord>,
    /// One record per changed task (and variant).
    pub oracles: Vec<OracleRecord>,
}

impl StudyResults {
    /// The reference reward of the oracle called `name` (its best run); NaN when there is none.
    #[must_use]
    pub fn oracle_reward(&self, name: &str) -> f64 {
        self.oracles
            .iter()
            .find(|o| o.name == name)
            .map_or(f64::NAN, |o| o.best)
    }
}

/// Refuses a directory that holds a study of other settings; writes `study.json` otherwise.
pub(super) fn claim_dir(dir: &Path, config: &StudyConfig, resume: bool) -> Result<()> {
    let path = dir.join("study.json");
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let old: StudyConfig = serde_json::from_str(&text).map_err(|e| Error::ResultsFile {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        if !resume {
            return Err(Error::ResultsFile {
                path: path.display().to_string(),
                reason:
                    "a study is already there: continue it with --resume, or choose another --out"
                        .into(),
            });
        }
        if &old != config {
            return Err(Error::ResultsFile {
                path: path.display().to_string(),
                reason: format!(
                    "made with other settings ({}); choose another --out",
                    first_difference(&old, config)
                ),
            });
        }
        return Ok(());
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    write_atomic(&path, &to_json(config, "study.json")?)
}

fn first_difference(old: &StudyConfig, new: &StudyConfig) -> String {
    let (a, b) = (
        serde_json::to_value(old).unwrap_or_default(),
        serde_json::to_value(new).unwrap_or_default(),
    );
    if let (Some(a), Some(b)) = (a.as_object(), b.as_object()) {
        for (k, v) in a {
            if b.get(k) != Some(v) {
                return format!(
                    "`{k}` was {v}, now {}",
                    b.get(k).unwrap_or(&serde_json::Value::Null)
                );
            }
        }
    }
    "the settings differ".into()
}

pub(super) fn json_value<T: Serialize>(value: &T) -> Result<serde_json::Value> {
    serde_json::to_value(value).map_err(|e| Error::Serialization {
        what: "task config".into(),
        reason: e.to_string(),
    })
}

pub(super) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::ResultsFile {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}
