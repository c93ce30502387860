//! LHiREPS-plus's hyperparameters ([`super::plus`] documents the rule they set).

use serde::{Deserialize, Serialize};

use super::{check_positive, LHiRepsConfig, LHiRepsVariant};
use crate::{Error, Result};

/// LHiREPS-plus hyperparameters: LHiREPS's, and the birth–death step's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LHiRepsPlusConfig {
    /// The LHiREPS step. Default: [`LHiRepsConfig::default`] with the EM option step (our choice:
    /// EM is the faster step and, on the Gaussian Task, the better of the two before any
    /// birth–death).
    pub lhireps: LHiRepsConfig,
    /// Two options are redundant when their symmetric KL under floored covariances is below this
    /// times the action dimension. Default 1 (our choice: with equal floored covariances, means
    /// less than one initial standard deviation apart per dimension).
    pub redundancy_threshold: f64,
    /// An option explains a sample within this many floored standard deviations per dimension
    /// (Mahalanobis² ≤ r²·d). Default 4 (our choice, measured on the Gaussian Task with initial
    /// std 0.5, K = 10, 20 trials: r = 2, 3, 4, 5 held all six modes in 80, 75, 95, 85 % of the
    /// trials; with r = 4 a sample half-way between two held modes 3 apart is explained, so
    /// re-initialised options are not spent on the flanks of strong modes).
    pub explained_radius: f64,
    /// Standard deviation of a re-initialised option (isotropic); `None` (default) = the
    /// covariance the option had in the first policy of the trial.
    pub respawn_std: Option<f64>,
    /// How many unexplained samples the learner keeps between updates. Default 64 (our choice:
    /// more than enough for K ≤ 20 respawns per update, cheap to test against K options).
    pub archive_size: usize,
    /// With behaviours in the batch: the floor of every behaviour fit's covariance, as a
    /// fraction of each behaviour coordinate's standard deviation over the trial's first batch.
    /// Default 0.1 (our choice, docs/lhireps-plus.md "Behaviour").
    pub behaviour_floor: f64,
    /// With behaviours: two options are redundant when the symmetric KL of their floored
    /// behaviour fits is below this times the behaviour dimension. Default 1 (our choice: with
    /// both fits at the floor, means less than one floor standard deviation apart per
    /// coordinate).
    pub behaviour_redundancy: f64,
    /// With behaviours: an option explains a sample whose behaviour lies within this many floored
    /// standard deviations per coordinate of the option's fit (Mahalanobis² ≤ r²·d_b).
    /// Default 3 (our choice, docs/lhireps-plus.md "Behaviour").
    pub behaviour_radius: f64,
    /// On batches of costs (every reward ≤ 0): a live, non-redundant option whose mean cost is
    /// more than this many times the best option's for `dominated_updates` updates in a row is
    /// surplus (it sits in a poor local optimum: on the arm, between via-points). `None` turns
    /// the test off. Default 5 (our choice, docs/lhireps-plus.md "Dominated options").
    pub dominated_ratio: Option<f64>,
    /// How many updates in a row an option must be dominated before it is surplus; a
    /// re-initialised option starts counting again. Default 10 (our choice: a tenth of the
    /// reaching runs' 100 updates, time for a re-initialised option to descend before it is
    /// judged).
    pub dominated_updates: u32,
    /// A dominated option is re-initialised with its respawn covariance (`respawn_std`) scaled
    /// by this squared: standard deviations this fraction of the respawn's. Default 0.1 (our
    /// choice, docs/lhireps-plus.md "Dominated options").
    pub dominated_respawn_scale: f64,
    /// With behaviours: when true, the archive keeps, from the best sample down, only the
    /// samples that no better archived sample explains (behaviour within `behaviour_radius`
    /// floor standard deviations per coordinate of it), so that near copies of one good episode
    /// cannot crowd out the other places the batches have seen; when false, the best
    /// unexplained samples, near copies included. Default false (our choice: measured on three
    /// seeds, 60 paired trials per K, it left fewer surplus options without a place but did not
    /// end more diverse; docs/lhireps-plus.md "A diverse archive").
    pub diverse_archive: bool,
}

impl Default for LHiRepsPlusConfig {
    fn default() -> Self {
        Self {
            lhireps: LHiRepsConfig {
                variant: LHiRepsVariant::Em,
                ..LHiRepsConfig::default()
            },
            redundancy_threshold: 1.0,
            explained_radius: 4.0,
            respawn_std: None,
            archive_size: 64,
            behaviour_floor: 0.1,
            behaviour_redundancy: 1.0,
            behaviour_radius: 3.0,
            dominated_ratio: Some(5.0),
            dominated_updates: 10,
            dominated_respawn_scale: 0.1,
            diverse_archive: false,
        }
    }
}

impl LHiRepsPlusConfig {
    /// Checks every hyperparameter (α against K is checked at update, as for LHiREPS).
    pub fn validate(&self) -> Result<()> {
        self.lhireps.validate()?;
        check_positive("redundancy_threshold", self.redundancy_threshold)?;
        check_positive("explained_radius", self.explained_radius)?;
        if let Some(s) = self.respawn_std {
            check_positive("respawn_std", s)?;
        }
        check_positive("behaviour_floor", self.behaviour_floor)?;
        check_positive("behaviour_redundancy", self.behaviour_redundancy)?;
        check_positive("behaviour_radius", self.behaviour_radius)?;
        if let Some(r) = self.dominated_ratio {
            if !(r.is_finite() && r > 1.0) {
                return Err(Error::invalid(
                    "dominated_ratio",
                    r,
                    "a finite ratio above 1 (or none)",
                ));
            }
        }
        check_positive("dominated_respawn_scale", self.dominated_respawn_scale)?;
        if self.dominated_updates == 0 {
            return Err(Error::invalid("dominated_updates", 0, "at least 1 update"));
        }
        if self.archive_size == 0 {
            return Err(Error::invalid(
                "archive_size",
                0,
                "at least 1 archived sample",
            ));
        }
        Ok(())
    }
}
