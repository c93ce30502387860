//! The "mixed options" policy: a softmax gating π(o|s) over linear-Gaussian options π(a|s,o).
use nalgebra::DVector;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{Features, LinearGaussian, SoftmaxGating, LOG_PROBABILITY_FLOOR};
use crate::math::log_sum_exp;
use crate::{Error, Result};

/// π(o, a | s) = π(o|s) π(a|s,o).
///
/// Deserialisation checks the same shapes as [`MixedOptions::new`] (see
/// [`MixedOptions::check`]), so a hand-edited `policy.json` is a typed error, not a panic later.
/// The fields are private: [`MixedOptions::set_option`] and [`MixedOptions::set_gating`] are
/// the only changes, and they keep those shapes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "MixedOptionsData")]
pub struct MixedOptions {
    /// φ₁: the options' features (the bias b is separate).
    option_features: Features,
    /// φ₂: the gating's features (also the learners' baseline features).
    gating_features: Features,
    /// The gating π(o|s).
    gating: SoftmaxGating,
    /// The options π(a|s,o).
    options: Vec<LinearGaussian>,
}

/// The serialised form, checked by [`MixedOptions::check`] on the way in.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MixedOptionsData {
    option_features: Features,
    gating_features: Features,
    gating: SoftmaxGating,
    options: Vec<LinearGaussian>,
}

impl TryFrom<MixedOptionsData> for MixedOptions {
    type Error = Error;

    fn try_from(d: MixedOptionsData) -> Result<Self> {
        let policy = Self {
            option_features: d.option_features,
            gating_features: d.gating_features,
            gating: d.gating,
            options: d.options,
        };
        policy.check()?;
        Ok(policy)
    }
}

/// The context dimension that makes `features` produce `dim` entries: `Some(c)`, or `None` when
/// the features do not depend on the context (`None`, `Bias`).
fn feature_context(features: Features, dim: usize, what: &'static str) -> Result<Option<usize>> {
    let context = match features {
        Features::None | Features::Bias => {
            return if features.dim(0) == dim {
                Ok(None)
            } else {
                Err(Error::ShapeMismatch {
                    what,
                    expected: format!("{} entries for {features:?}", features.dim(0)),
                    found: format!("{dim}"),
                })
            };
        }
        Features::Linear => Some(dim),
        Features::Affine => dim.checked_sub(1),
        Features::Quadratic => dim.checked_sub(1).filter(|d| d % 2 == 0).map(|d| d / 2),
    };
    match context {
        Some(c) if features.dim(c) == dim => Ok(Some(c)),
        _ => Err(Error::ShapeMismatch {
            what,
            expected: format!("a number of entries that {features:?} features can have"),
            found: format!("{dim}"),
        }),
    }
}

impl MixedOptions {
    /// Checks what [`MixedOptions::new`] guarantees: at least one option; every option with the
    /// same action and feature dimensions; feature dimensions that the feature maps can produce
    /// from one context dimension; one finite gating row per option.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] or [`Error::NonFinite`] naming the part that is wrong.
    pub fn check(&self) -> Result<()> {
        let Some(first) = self.options.first() else {
            return Err(Error::invalid(
                "options",
                0,
                "at least one option is needed",
            ));
        };
        let (da, df) = (first.action_dim(), first.feature_dim());
        if let Some((o, bad)) = self
            .options
            .iter()
            .enumerate()
            .find(|(_, o)| o.action_dim() != da || o.feature_dim() != df)
        {
            return Err(Error::ShapeMismatch {
                what: "mixed-options policy",
                expected: format!("every option with {da} actions and {df} features"),
                found: format!(
                    "option {o} with {} actions and {} features",
                    bad.action_dim(),
                    bad.feature_dim()
                ),
            });
        }
        let (k, dg) = (self.options.len(), self.gating.parameters().ncols());
        if self.gating.parameters().nrows() != k {
            return Err(Error::ShapeMismatch {
                what: "mixed-options gating",
                expected: format!("one row per option ({k})"),
                found: format!("{} rows", self.gating.parameters().nrows()),
            });
        }
        let option_context = feature_context(self.option_features, df, "option features")?;
        let gating_context = feature_context(self.gating_features, dg, "gating features")?;
        if let (Some(a), Some(b)) = (option_context, gating_context) {
            if a != b {
                return Err(Error::ShapeMismatch {
                    what: "mixed-options policy",
                    expected: format!(
                        "option and gating features of one context dimension (the options' imply {a})"
                    ),
                    found: format!("gating features that imply {b}"),
                });
            }
        }
        if !crate::math::simd::all_finite(self.gating.parameters().as_slice()) {
            return Err(Error::NonFinite {
                what: "gating parameters",
            });
        }
        Ok(())
    }

    /// φ₁: the options' features (the bias b is separate).
    #[must_use]
    pub fn option_features(&self) -> Features {
        self.option_features
    }

    /// φ₂: the gating's features (also the learners' baseline features).
    #[must_use]
    pub fn gating_features(&self) -> Features {
        self.gating_features
    }

    /// The gating π(o|s).
    #[must_use]
    pub fn gating(&self) -> &SoftmaxGating {
        &self.gating
    }

    /// The options π(a|s,o).
    #[must_use]
    pub fn options(&self) -> &[LinearGaussian] {
        &self.options
    }

    /// Replaces option `o` by one of the same action and feature dimensions.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an option index past K; [`Error::ShapeMismatch`] for an
    /// option of other dimensions. The policy is unchanged on error.
    pub fn set_option(&mut self, o: usize, option: LinearGaussian) -> Result<()> {
        let k = self.options.len();
        let Some(old) = self.options.get(o) else {
            return Err(Error::invalid(
                "option",
                o,
                format!("the policy has {k} options"),
            ));
        };
        let (da, df) = (old.action_dim(), old.feature_dim());
        if option.action_dim() != da || option.feature_dim() != df {
            return Err(Error::ShapeMismatch {
                what: "mixed-options policy",
                expected: format!("option {o} with {da} actions and {df} features"),
                found: format!(
                    "{} actions and {} features",
                    option.action_dim(),
                    option.feature_dim()
                ),
            });
        }
        self.options[o] = option;
        Ok(())
    }

    /// Replaces the gating by one of the same shape (K rows, one column per gating feature)
    /// with finite parameters.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for another shape; [`Error::NonFinite`] for a NaN or infinite
    /// parameter. The policy is unchanged on error.
    pub fn set_gating(&mut self, gating: SoftmaxGating) -> Result<()> {
        let (old, new) = (
            self.gating.parameters().shape(),
            gating.parameters().shape(),
        );
        if old != new {
            return Err(Error::ShapeMismatch {
                what: "mixed-options gating",
                expected: format!("{} options × {} gating features", old.0, old.1),
                found: format!("{} × {}", new.0, new.1),
            });
        }
        if !crate::math::simd::all_finite(gating.parameters().as_slice()) {
            return Err(Error::NonFinite {
                what: "gating parameters",
            });
        }
        self.gating = gating;
        Ok(())
    }

    /// A mixed-options policy with a uniform gating. Errors when the options disagree in shape.
    pub fn new(
        option_features: Features,
        gating_features: Features,
        options: Vec<LinearGaussian>,
        context_dim: usize,
    ) -> Result<Self> {
        let Some(first) = options.first() else {
            return Err(Error::invalid(
                "options",
                0,
                "at least one option is needed",
            ));
        };
        let (da, df) = (first.action_dim(), option_features.dim(context_dim));
        if let Some(bad) = options
            .iter()
            .find(|o| o.action_dim() != da || o.feature_dim() != df)
        {
            return Err(Error::ShapeMismatch {
                what: "mixed-options policy",
                expected: format!("every option with {da} actions and {df} features"),
                found: format!(
                    "{} actions and {} features",
                    bad.action_dim(),
                    bad.feature_dim()
                ),
            });
        }
        let gating = SoftmaxGating::uniform(options.len(), gating_features.dim(context_dim));
        Ok(Self {
            option_features,
            gating_features,
            gating,
            options,
        })
    }

    /// Number of options K.
    #[must_use]
    pub fn len(&self) -> usize {
        self.options.len()
    }

    /// Whether there are no options (never true for a constructed policy).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.options.is_empty()
    }

    /// Action dimension.
    #[must_use]
    pub fn action_dim(&self) -> usize {
        self.options[0].action_dim()
    }

    /// Draws an option and an action for context `s`.
    pub fn sample<R: Rng + ?Sized>(&self, context: &[f64], rng: &mut R) -> (usize, DVector<f64>) {
        let logp = self
            .gating
            .log_probabilities(&self.gating_features.of(context));
        let u: f64 = rand::RngExt::random(rng);
        let mut acc = 0.0;
        let mut option = logp.len() - 1;
        for (o, l) in logp.iter().enumerate() {
            acc += l.exp();
            if u < acc {
                option = o;
                break;
            }
        }
        let action = self.options[option].sample(&self.option_features.of(context), rng);
        (option, action)
    }

    /// log q(o | s, a) for every option: the responsibilities, computed in log space.
    #[must_use]
    pub fn log_responsibilities(&self, context: &[f64], action: &[f64]) -> Vec<f64> {
        let phi1 = self.option_features.of(context);
        let mut joint = self
            .gating
            .log_probabilities(&self.gating_features.of(context));
        for (l, option) in joint.iter_mut().zip(&self.options) {
            *l += option.log_density(&phi1, action);
        }
        let lse = log_sum_exp(&joint);
        joint
            .iter_mut()
            .for_each(|l| *l = (*l - lse).max(LOG_PROBABILITY_FLOOR));
        joint
    }

    /// p(o) = mean over `contexts` of π(o|s).
    #[must_use]
    pub fn option_probabilities<'a>(
        &self,
        contexts: impl IntoIterator<Item = &'a [f64]>,
    ) -> Vec<f64> {
        let mut total = vec![0.0; self.len()];
        let mut n = 0usize;
        // A run of one context (every context of a policy without contexts) asks the same
        // softmax: keep its probabilities while the context's bits stay the same.
        let mut last: Option<&[f64]> = None;
        let mut probabilities = Vec::with_capacity(self.len());
        for s in contexts {
            let same = last.is_some_and(|l| super::sampler::same_bits(l, s));
            if !same {
                self.gating
                    .log_probabilities_into(&self.gating_features.of(s), &mut probabilities);
                probabilities.iter_mut().for_each(|l| *l = l.exp());
                last = Some(s);
            }
            for (t, p) in total.iter_mut().zip(&probabilities) {
                *t += p;
            }
            n += 1;
        }
        total.iter_mut().for_each(|t| *t /= n.max(1) as f64);
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn two_options() -> MixedOptions {
        let o = |m: f64| LinearGaussian::isotropic(DVector::from_vec(vec![m]), 1.0, 0).unwrap();
        MixedOptions::new(Features::None, Features::Bias, vec![o(-3.0), o(3.0)], 0).unwrap()
    }

    #[test]
    fn responsibilities_follow_bayes_rule() {
        let p = two_options();
        let r = p.log_responsibilities(&[], &[0.0]);
        assert!((r[0].exp() - 0.5).abs() < 1e-12);
        let r = p.log_responsibilities(&[], &[3.0]);
        // N(3|3,1)/ (N(3|3,1) + N(3|-3,1)) = 1/(1+e^{-18})
        assert!((r[1].exp() - 1.0 / (1.0 + (-18f64).exp())).abs() < 1e-12);
        assert!((r[0] - (-18.0 - (1.0 + (-18f64).exp()).ln())).abs() < 1e-9);
    }

    #[test]
    fn deserialisation_checks_the_shapes() {
        let good = serde_json::to_value(two_options()).unwrap();
        let back: MixedOptions = serde_json::from_value(good.clone()).unwrap();
        assert_eq!(back.len(), 2);
        // One gating row too few.
        let mut bad = good.clone();
        bad["gating"] = serde_json::to_value(SoftmaxGating::uniform(1, 1)).unwrap();
        let err = serde_json::from_value::<MixedOptions>(bad).unwrap_err();
        assert!(err.to_string().contains("one row per option"), "{err}");
        // Options of different sizes.
        let mut bad = good.clone();
        let wide = LinearGaussian::isotropic(DVector::from_vec(vec![0.0, 1.0]), 1.0, 0).unwrap();
        bad["options"][1] = serde_json::to_value(wide).unwrap();
        let err = serde_json::from_value::<MixedOptions>(bad).unwrap_err();
        assert!(err.to_string().contains("option 1 with 2 actions"), "{err}");
        // Gating features whose width no context gives.
        let mut bad = good.clone();
        bad["gating_features"] = serde_json::json!("quadratic");
        bad["gating"] = serde_json::to_value(SoftmaxGating::uniform(2, 2)).unwrap();
        let err = serde_json::from_value::<MixedOptions>(bad).unwrap_err();
        assert!(err.to_string().contains("gating features"), "{err}");
        // No option at all.
        let mut bad = good;
        bad["options"] = serde_json::json!([]);
        assert!(serde_json::from_value::<MixedOptions>(bad).is_err());
    }

    /// A hand-edited `policy.json`: each damage is an error that names the part, not a panic.
    #[test]
    fn hand_edited_policies_are_typed_errors_naming_the_field() {
        let good = serde_json::to_value(two_options()).unwrap();
        let reason = |json: serde_json::Value| {
            serde_json::from_value::<MixedOptions>(json)
                .unwrap_err()
                .to_string()
        };
        // A gating with a column the bias features do not have.
        let mut bad = good.clone();
        bad["gating"] = serde_json::to_value(SoftmaxGating::uniform(2, 2)).unwrap();
        assert!(reason(bad).contains("gating features"));
        // A third option for a gating of two rows.
        let mut bad = good.clone();
        let extra = bad["options"][0].clone();
        bad["options"].as_array_mut().unwrap().push(extra);
        let r = reason(bad);
        assert!(
            r.contains("gating") && r.contains("one row per option (3)"),
            "{r}"
        );
        // JSON has no NaN (serde_json writes it as null): null or an overflowing number in the
        // gating are errors on the way in.
        for damage in [serde_json::Value::Null, serde_json::json!("NaN")] {
            let mut bad = good.clone();
            bad["gating"]["parameters"][0][0] = damage;
            assert!(serde_json::from_value::<MixedOptions>(bad).is_err());
        }
        let text = serde_json::to_string(&good).unwrap().replacen(
            "\"parameters\":[[0.0",
            "\"parameters\":[[1e999",
            1,
        );
        assert!(text.contains("1e999"), "{text}");
        assert!(serde_json::from_str::<MixedOptions>(&text).is_err());
        // An unknown field in the gating.
        let mut bad = good;
        bad["gating"]["scores"] = serde_json::json!([]);
        assert!(reason(bad).contains("scores"));
    }

    #[test]
    fn a_gating_with_a_nan_score_or_no_option_is_refused() {
        let nan = nalgebra::DMatrix::from_element(2, 1, f64::NAN);
        let err = SoftmaxGating::from_parameters(nan).unwrap_err();
        assert!(
            matches!(
                err,
                Error::NonFinite {
                    what: "gating parameters"
                }
            ),
            "{err}"
        );
        let none = nalgebra::DMatrix::zeros(0, 1);
        assert!(matches!(
            SoftmaxGating::from_parameters(none),
            Err(Error::InvalidParameter {
                name: "options",
                ..
            })
        ));
    }

    #[test]
    fn changes_that_break_the_shapes_are_refused_and_leave_the_policy() {
        let mut p = two_options();
        let before = serde_json::to_string(&p).unwrap();
        // A gating of another shape, and one with a NaN that only an internal builder can make.
        let err = p.set_gating(SoftmaxGating::uniform(3, 1)).unwrap_err();
        assert!(matches!(err, Error::ShapeMismatch { .. }), "{err}");
        let nan = nalgebra::DMatrix::from_element(2, 1, f64::NAN);
        let err = p
            .set_gating(SoftmaxGating::from_parameters_unchecked(nan))
            .unwrap_err();
        assert!(matches!(err, Error::NonFinite { .. }), "{err}");
        // An option of another action dimension, and an option index past K.
        let wide = LinearGaussian::isotropic(DVector::from_vec(vec![0.0, 1.0]), 1.0, 0).unwrap();
        let err = p.set_option(1, wide.clone()).unwrap_err();
        assert!(err.to_string().contains("option 1 with 1 actions"), "{err}");
        let err = p.set_option(2, wide).unwrap_err();
        assert!(
            matches!(err, Error::InvalidParameter { name: "option", .. }),
            "{err}"
        );
        assert_eq!(serde_json::to_string(&p).unwrap(), before);
        // A change that keeps the shapes is taken.
        let moved = LinearGaussian::isotropic(DVector::from_vec(vec![5.0]), 1.0, 0).unwrap();
        p.set_option(0, moved).unwrap();
        assert_eq!(p.options()[0].bias()[0], 5.0);
    }

    #[test]
    fn option_and_gating_features_must_agree_on_the_context() {
        let o = LinearGaussian::new(
            DVector::from_vec(vec![0.0]),
            nalgebra::DMatrix::zeros(1, 2),
            nalgebra::DMatrix::identity(1, 1),
        )
        .unwrap();
        let policy = MixedOptions::new(Features::Linear, Features::Quadratic, vec![o], 2).unwrap();
        policy.check().unwrap();
        let mut json = serde_json::to_value(&policy).unwrap();
        json["gating"] = serde_json::to_value(SoftmaxGating::uniform(1, 3)).unwrap();
        let err = serde_json::from_value::<MixedOptions>(json).unwrap_err();
        assert!(err.to_string().contains("context dimension"), "{err}");
    }

    #[test]
    fn sampling_uses_the_gating() {
        let mut p = two_options();
        let gating = nalgebra::DMatrix::from_column_slice(2, 1, &[LOG_PROBABILITY_FLOOR, 0.0]);
        p.set_gating(SoftmaxGating::from_parameters(gating).unwrap())
            .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        assert!((0..100).all(|_| p.sample(&[], &mut rng).0 == 1));
    }
}
