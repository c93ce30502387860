//! Success of a reaching episode: the tip passes every via-point within [`SUCCESS_DISTANCE`].

use crate::task::Evaluation;

/// The largest distance (m) between the tip and the nearest point of a via-point at its step
/// for a reaching episode to count as a success: 5 cm.
///
/// Our choice, in the style of the reaching experiments of Cully et al. (2015, Intelligent
/// Trial and Error), which count a reach within a fixed tolerance: the thesis (§5.2) reports
/// rewards, not a success radius. A trained REPS movement passes its points within about 2 cm
/// (tests/reach_reps.rs), so 5 cm accepts a trained movement and refuses one that misses a
/// point by more than twice that.
pub const SUCCESS_DISTANCE: f64 = 0.05;

/// Whether every via-point of `evaluation` was passed within `distance`, read from its
/// via-point terms: the first `term_names.len()` terms, each −w·d² with d the distance to the
/// nearest point, so d² = −term / w. `None` when the weight w is 0 (the terms hold no
/// distance) or the terms are not the task's via-point terms.
pub(super) fn via_points_within(
    term_names: &[&'static str],
    via_point_weight: f64,
    evaluation: &Evaluation,
    distance: f64,
) -> Option<bool> {
    if via_point_weight == 0.0 || !via_point_weight.is_finite() {
        return None;
    }
    let terms = evaluation.terms.get(..term_names.len())?;
    if terms
        .iter()
        .zip(term_names)
        .any(|(t, name)| t.name != *name)
    {
        return None;
    }
    Some(
        terms
            .iter()
            .all(|t| -t.value / via_point_weight <= distance * distance),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::RewardTerm;

    fn evaluation(distances: &[f64], weight: f64) -> Evaluation {
        let names = ["via_point_reward_50", "via_point_reward_100"];
        let mut terms: Vec<RewardTerm> = distances
            .iter()
            .zip(names)
            .map(|(d, name)| RewardTerm {
                name,
                value: -weight * d * d,
            })
            .collect();
        terms.push(RewardTerm {
            name: "acceleration_penalty",
            value: -1e6,
        });
        Evaluation::from_terms(terms)
    }

    const NAMES: [&str; 2] = ["via_point_reward_50", "via_point_reward_100"];

    #[test]
    fn every_via_point_must_be_within_the_distance() {
        let ok = evaluation(&[0.049, 0.01], 1e4);
        assert_eq!(via_points_within(&NAMES, 1e4, &ok, 0.05), Some(true));
        let one_missed = evaluation(&[0.049, 0.051], 1e4);
        assert_eq!(
            via_points_within(&NAMES, 1e4, &one_missed, 0.05),
            Some(false)
        );
        // The acceleration penalty does not count.
        assert_eq!(via_points_within(&NAMES, 1e4, &ok, 0.05), Some(true));
    }

    #[test]
    fn without_a_via_point_weight_or_the_terms_success_is_unknown() {
        let e = evaluation(&[0.0, 0.0], 0.0);
        assert_eq!(via_points_within(&NAMES, 0.0, &e, 0.05), None);
        let short = Evaluation::from_terms(vec![]);
        assert_eq!(via_points_within(&NAMES, 1e4, &short, 0.05), None);
        let renamed = evaluation(&[0.0, 0.0], 1e4);
        let other = ["via_point_reward_50", "via_point_reward_90"];
        assert_eq!(via_points_within(&other, 1e4, &renamed, 0.05), None);
    }
}
