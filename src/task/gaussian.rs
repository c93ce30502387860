//! The Gaussian Task (thesis §5.1; defaults in docs/defaults.md): a context-free 1-D reward with six modes.

use nalgebra::DVector;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::{Evaluation, Metric, RewardTerm, Task};
use crate::policy::{Features, LinearGaussian, MixedOptions};
use crate::{Error, Result};

/// The task's parameters. Defaults: docs/defaults.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaussianTaskConfig {
    /// Mode centres μₖ. Default (−7.5, −4.5, −1.5, 1.5, 4.5, 7.5).
    pub means: Vec<f64>,
    /// Mode heights hₖ. Default (0.6, 0.8, 0.5, 1.0, 0.4, 0.7).
    pub heights: Vec<f64>,
    /// Initial option means are drawn from U(lo, hi). Default (−10, 10).
    pub initial_mean_range: (f64, f64),
    /// Initial option standard deviation. Default 0.5: calibrated against the thesis's EM
    /// diversity curve (fig. 5.10: a bit above 75 % for K = 10); the sensitivity to it is in
    /// docs/defaults.md.
    pub initial_std: f64,
}

impl Default for GaussianTaskConfig {
    fn default() -> Self {
        Self {
            means: vec![-7.5, -4.5, -1.5, 1.5, 4.5, 7.5],
            heights: vec![0.6, 0.8, 0.5, 1.0, 0.4, 0.7],
            initial_mean_range: (-10.0, 10.0),
            initial_std: 0.5,
        }
    }
}

/// R(a) = Σₖ hₖ exp(−(a − μₖ)²/2), with some modes optionally removed (the altered tasks).
#[derive(Debug, Clone)]
pub struct GaussianTask {
    config: GaussianTaskConfig,
    /// Indices of the modes still present.
    present: Vec<usize>,
    maximum: f64,
}

impl GaussianTask {
    /// The task with every mode. Errors on mismatched or non-finite parameters.
    pub fn new(config: GaussianTaskConfig) -> Result<Self> {
        if config.means.len() != config.heights.len() || config.means.is_empty() {
            return Err(Error::invalid(
                "heights",
                format!(
                    "{} heights for {} means",
                    config.heights.len(),
                    config.means.len()
                ),
                "one height per mode, at least one mode",
            ));
        }
        if config
            .means
            .iter()
            .chain(&config.heights)
            .any(|v| !v.is_finite())
            || config.heights.iter().any(|h| *h <= 0.0)
        {
            return Err(Error::invalid(
                "heights",
                format!("{:?}", config.heights),
                "finite means and positive heights",
            ));
        }
        let (lo, hi) = config.initial_mean_range;
        // hi − lo must be finite as well: the uniform draw scales by it.
        if !(lo < hi && (hi - lo).is_finite()) {
            return Err(Error::invalid(
                "initial_mean_range",
                format!("({lo}, {hi})"),
                "finite with lo < hi and a finite width hi − lo",
            ));
        }
        // The variance must be a normal f64 too: a std of 1e-200 squares to 0.
        if !(config.initial_std > 0.0 && config.initial_std.powi(2).is_normal()) {
            return Err(Error::invalid(
                "initial_std",
                config.initial_std,
                "must be finite and > 0, with a normal f64 square",
            ));
        }
        let present = (0..config.means.len()).collect();
        let mut task = Self {
            config,
            present,
            maximum: 0.0,
        };
        task.maximum = task.find_maximum();
        Ok(task)
    }

    /// The task with the modes of `removed` (indices into `means`) taken out.
    pub fn without_modes(&self, removed: &[usize]) -> Result<Self> {
        let present: Vec<usize> = (0..self.config.means.len())
            .filter(|m| !removed.contains(m))
            .collect();
        if present.is_empty() {
            return Err(Error::invalid(
                "removed modes",
                format!("{removed:?}"),
                "at least one mode must remain",
            ));
        }
        let mut task = Self {
            config: self.config.clone(),
            present,
            maximum: 0.0,
        };
        task.maximum = task.find_maximum();
        Ok(task)
    }

    /// Mode indices ordered from the highest local maximum down.
    #[must_use]
    pub fn modes_by_height(&self) -> Vec<usize> {
        let mut modes = self.present.clone();
        let value = |m: usize| self.local_maximum_near(self.config.means[m]);
        modes.sort_by(|a, b| value(*b).total_cmp(&value(*a)));
        modes
    }

    /// The task's parameters.
    #[must_use]
    pub fn config(&self) -> &GaussianTaskConfig {
        &self.config
    }

    /// R(a).
    #[must_use]
    pub fn reward(&self, a: f64) -> f64 {
        self.present
            .iter()
            .map(|&k| self.config.heights[k] * (-(a - self.config.means[k]).powi(2) / 2.0).exp())
            .sum()
    }

    fn reward_derivatives(&self, a: f64) -> (f64, f64) {
        self.present.iter().fold((0.0, 0.0), |(d1, d2), &k| {
            let x = a - self.config.means[k];
            let g = self.config.heights[k] * (-x * x / 2.0).exp();
            (d1 - x * g, d2 + (x * x - 1.0) * g)
        })
    }

    /// Newton ascent from `a` to the nearby local maximum's value.
    fn local_maximum_near(&self, mut a: f64) -> f64 {
        for _ in 0..100 {
            let (d1, d2) = self.reward_derivatives(a);
            let step = if d2 < 0.0 {
                -d1 / d2
            } else {
                d1.signum() * 0.01
            };
            a += step.clamp(-0.5, 0.5);
            if step.abs() < 1e-14 {
                break;
            }
        }
        self.reward(a)
    }

    fn find_maximum(&self) -> f64 {
        self.present
            .iter()
            .map(|&k| self.local_maximum_near(self.config.means[k]))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// max_a R(a).
    #[must_use]
    pub fn maximum(&self) -> f64 {
        self.maximum
    }

    /// E_{a∼N(m, v)}[R(a)] in closed form: Σₖ hₖ (1+v)^(−½) exp(−(m − μₖ)²/(2(1+v))).
    #[must_use]
    pub fn expected_reward(&self, mean: f64, variance: f64) -> f64 {
        self.present
            .iter()
            .map(|&k| self.config.heights[k] * mode_overlap(mean, variance, self.config.means[k]))
            .sum()
    }

    /// The best live option's normalised expected reward on this task.
    #[must_use]
    pub fn best_option_reward(&self, policy: &MixedOptions, live: &[bool]) -> f64 {
        live_options(policy, live)
            .map(|(m, v)| self.expected_reward(m, v) / self.maximum)
            .fold(f64::NAN, f64::max)
    }

    /// Diversity (our score, docs/defaults.md): (1/M) Σₖ max over live options of E[exp(−(a − μₖ)²/2)], over all
    /// M modes of the unaltered task.
    #[must_use]
    pub fn diversity(&self, policy: &MixedOptions, live: &[bool]) -> f64 {
        let means = &self.config.means;
        means
            .iter()
            .map(|mu| {
                live_options(policy, live)
                    .map(|(m, v)| mode_overlap(m, v, *mu))
                    .fold(0.0, f64::max)
            })
            .sum::<f64>()
            / means.len() as f64
    }
}

/// E_{a∼N(m, v)}[exp(−(a − μ)²/2)] = (1+v)^(−½) exp(−(m − μ)²/(2(1+v))).
#[must_use]
pub fn mode_overlap(mean: f64, variance: f64, mode: f64) -> f64 {
    (1.0 + variance).powf(-0.5) * (-(mean - mode).powi(2) / (2.0 * (1.0 + variance))).exp()
}

fn live_options<'a>(
    policy: &'a MixedOptions,
    live: &'a [bool],
) -> impl Iterator<Item = (f64, f64)> + 'a {
    policy
        .options()
        .iter()
        .zip(live)
        .filter(|(_, l)| **l)
        .map(|(o, _)| (o.bias()[0], o.covariance()[(0, 0)]))
}

impl Task for GaussianTask {
    type Worker = ();

    fn name(&self) -> &'static str {
        "gaussian"
    }

    fn context_dim(&self) -> usize {
        0
    }

    fn action_dim(&self) -> usize {
        1
    }

    fn worker(&self) -> Result<()> {
        Ok(())
    }

    fn sample_context<R: Rng + ?Sized>(&self, _rng: &mut R) -> DVector<f64> {
        DVector::zeros(0)
    }

    fn evaluate(
        &self,
        _worker: &mut (),
        _context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Evaluation> {
        if action.len() != 1 {
            return Err(Error::ShapeMismatch {
                what: "Gaussian Task action",
                expected: "1".into(),
                found: action.len().to_string(),
            });
        }
        Ok(Evaluation::from_terms(vec![RewardTerm {
            name: "mixture",
            value: self.reward(action[0]),
        }]))
    }

    fn initial_policy<R: Rng + ?Sized>(&self, options: usize, rng: &mut R) -> Result<MixedOptions> {
        let (lo, hi) = self.config.initial_mean_range;
        let variance = self.config.initial_std.powi(2);
        let opts = (0..options)
            .map(|_| {
                LinearGaussian::isotropic(
                    DVector::from_element(1, rng.random_range(lo..hi)),
                    variance,
                    0,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        MixedOptions::new(Features::None, Features::Bias, opts, 0)
    }

    fn reward_normaliser(&self) -> Option<f64> {
        Some(self.maximum)
    }

    fn policy_metrics(&self, policy: &MixedOptions, live: &[bool]) -> Vec<Metric> {
        let order = self.modes_by_height();
        let mut metrics = vec![Metric::new("diversity", self.diversity(policy, live))];
        if let Ok(t) = self.without_modes(&order[..1]) {
            metrics.push(Metric::new(
                "best_option_reward_without_best_mode",
                t.best_option_reward(policy, live),
            ));
        }
        if let Ok(t) = self.without_modes(&order[..2.min(order.len() - 1)]) {
            metrics.push(Metric::new(
                "best_option_reward_without_two_best_modes",
                t.best_option_reward(policy, live),
            ));
        }
        metrics
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_maxima_are_ordered_as_in_the_spec() {
        let t = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
        // 1.5 > −4.5 > 7.5 > −7.5 > −1.5 > 4.5
        assert_eq!(t.modes_by_height(), vec![3, 1, 5, 0, 2, 4]);
        assert!((t.maximum() - 1.01).abs() < 0.01, "{}", t.maximum());
        let without = t.without_modes(&[3]).unwrap();
        assert!(
            (without.maximum() - 0.8).abs() < 0.02,
            "{}",
            without.maximum()
        );
    }

    #[test]
    fn expected_reward_matches_quadrature() {
        let t = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
        let (m, v) = (1.2, 0.7_f64);
        let n = 20_000;
        let (lo, hi) = (m - 12.0 * v.sqrt(), m + 12.0 * v.sqrt());
        let h = (hi - lo) / n as f64;
        let quad: f64 = (0..n)
            .map(|i| {
                let a = lo + (i as f64 + 0.5) * h;
                t.reward(a) * (-(a - m).powi(2) / (2.0 * v)).exp()
                    / (2.0 * std::f64::consts::PI * v).sqrt()
                    * h
            })
            .sum();
        assert!((quad - t.expected_reward(m, v)).abs() < 1e-9);
    }

    #[test]
    fn diversity_extremes() {
        let t = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
        let make = |means: &[f64]| {
            let opts = means
                .iter()
                .map(|m| LinearGaussian::isotropic(DVector::from_element(1, *m), 1e-8, 0).unwrap())
                .collect();
            MixedOptions::new(Features::None, Features::Bias, opts, 0).unwrap()
        };
        let all = make(&t.config().means.clone());
        assert!((t.diversity(&all, &[true; 6]) - 1.0).abs() < 1e-6);
        let one = make(&[1.5, 1.5]);
        let d = t.diversity(&one, &[true; 2]);
        assert!(d > 1.0 / 6.0 && d < 0.2, "{d}");
    }

    #[test]
    fn rejects_bad_configs() {
        let bad = GaussianTaskConfig {
            heights: vec![1.0],
            ..GaussianTaskConfig::default()
        };
        assert!(matches!(
            GaussianTask::new(bad),
            Err(Error::InvalidParameter {
                name: "heights",
                ..
            })
        ));
        for std in [0.0, -0.5, 1e-200, f64::NAN, f64::INFINITY] {
            let bad = GaussianTaskConfig {
                initial_std: std,
                ..GaussianTaskConfig::default()
            };
            assert!(
                matches!(
                    GaussianTask::new(bad),
                    Err(Error::InvalidParameter {
                        name: "initial_std",
                        ..
                    })
                ),
                "{std}"
            );
        }
        for range in [
            (1.0, 1.0),
            (2.0, -2.0),
            (f64::NEG_INFINITY, 0.0),
            (0.0, f64::NAN),
            (-f64::MAX, f64::MAX),
        ] {
            let bad = GaussianTaskConfig {
                initial_mean_range: range,
                ..GaussianTaskConfig::default()
            };
            assert!(
                matches!(
                    GaussianTask::new(bad),
                    Err(Error::InvalidParameter {
                        name: "initial_mean_range",
                        ..
                    })
                ),
                "{range:?}"
            );
        }
    }
}
