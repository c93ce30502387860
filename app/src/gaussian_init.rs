//! The Gaussian Task's initial options as command-line flags (`versatile gaussian`,
//! `versatile reproduce`): `--init-std`, `--init-mean-low`, `--init-mean-high`.

use clap::Args;
use versatile::task::{GaussianTask, GaussianTaskConfig};
use versatile::{Error, Result};

/// The initial options of the Gaussian Task (defaults: docs/defaults.md).
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct GaussianInitArgs {
    /// Gaussian Task: standard deviation of every initial option [default: 0.5, calibrated
    /// against thesis fig. 5.10; docs/defaults.md]
    #[arg(long, allow_hyphen_values = true, value_name = "STD")]
    pub init_std: Option<f64>,
    /// Gaussian Task: initial option means are drawn from U(LOW, HIGH) [default: −10]
    #[arg(long, allow_hyphen_values = true, value_name = "LOW")]
    pub init_mean_low: Option<f64>,
    /// Gaussian Task: see --init-mean-low [default: 10]
    #[arg(long, allow_hyphen_values = true, value_name = "HIGH")]
    pub init_mean_high: Option<f64>,
}

impl GaussianInitArgs {
    /// Whether any of the flags was given.
    #[must_use]
    pub fn any(&self) -> bool {
        self.init_std.is_some() || self.init_mean_low.is_some() || self.init_mean_high.is_some()
    }

    /// `base` with the given flags applied, checked by [`GaussianTask::new`]; an error names the
    /// flag.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`--init-std`, `--init-mean-low`/`--init-mean-high`) when the
    /// task refuses the result.
    pub fn apply(&self, base: GaussianTaskConfig) -> Result<GaussianTaskConfig> {
        let mut config = base;
        if let Some(std) = self.init_std {
            config.initial_std = std;
        }
        if let Some(lo) = self.init_mean_low {
            config.initial_mean_range.0 = lo;
        }
        if let Some(hi) = self.init_mean_high {
            config.initial_mean_range.1 = hi;
        }
        match GaussianTask::new(config.clone()) {
            Ok(_) => Ok(config),
            Err(Error::InvalidParameter {
                name,
                value,
                reason,
            }) => Err(Error::InvalidParameter {
                name: match name {
                    "initial_std" => "--init-std",
                    "initial_mean_range" => "--init-mean-low/--init-mean-high",
                    other => other,
                },
                value,
                reason,
            }),
            Err(e) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_replace_the_defaults_and_bad_values_name_the_flag() {
        let none = GaussianInitArgs::default();
        assert!(!none.any());
        assert_eq!(
            none.apply(GaussianTaskConfig::default()).unwrap(),
            GaussianTaskConfig::default()
        );
        let set = GaussianInitArgs {
            init_std: Some(1.5),
            init_mean_low: Some(-5.0),
            init_mean_high: None,
        };
        let c = set.apply(GaussianTaskConfig::default()).unwrap();
        assert_eq!((c.initial_std, c.initial_mean_range), (1.5, (-5.0, 10.0)));
        for (args, flag) in [
            (
                GaussianInitArgs {
                    init_std: Some(0.0),
                    ..GaussianInitArgs::default()
                },
                "--init-std",
            ),
            (
                GaussianInitArgs {
                    init_mean_low: Some(20.0),
                    ..GaussianInitArgs::default()
                },
                "--init-mean-low/--init-mean-high",
            ),
        ] {
            match args.apply(GaussianTaskConfig::default()) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, flag),
                other => panic!("{other:?}"),
            }
        }
    }
}
