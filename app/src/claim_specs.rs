//! The thesis's §5 claims as data: one [`ClaimSpec`] per claim (what the thesis says, which
//! metric of which learners and K it is about, the criterion and its thresholds), interpreted by
//! [`crate::claims::evaluate`]. The thresholds are ours: each criterion's text says what it
//! checks, and a reduced run's sample-count criteria scale with its samples ([`Level`]).

/// One claim of the thesis and how we check it.
#[derive(Debug, Clone, Copy)]
pub struct ClaimSpec {
    /// A stable name for the claim (tests and tools refer to it).
    pub id: &'static str,
    /// The thesis section the claim is from.
    pub section: &'static str,
    /// The thesis figure it is about.
    pub figure: &'static str,
    /// What the thesis says.
    pub thesis: &'static str,
    /// The criterion in words (the report's column).
    pub criterion: &'static str,
    /// The metric the criterion reads.
    pub metric: Metric,
    /// The learners it is about, in the order the report shows them.
    pub learners: &'static [&'static str],
    /// The K it is about, in the order the report shows them.
    pub options: &'static [usize],
    /// The criterion.
    pub rule: Rule,
}

/// Where a claim's metric comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// A per-iteration column of `metrics.csv` (the run loop's or the task's).
    Column(&'static str),
    /// A final metric of `summary.json` (mean and std over the configuration's trials).
    Final(&'static str),
}

/// An iteration of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum At {
    /// The run's last iteration.
    Final,
    /// This iteration (a run that does not reach it has no value there).
    Iteration(usize),
}

/// How a mean compares with a [`Level`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cmp {
    /// `≥`
    AtLeast,
    /// `≤`
    AtMost,
    /// `<`
    Below,
}

/// A threshold, possibly scaled with the configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Level {
    /// A fixed value.
    Value(f64),
    /// `times × K`.
    PerOption(f64),
    /// `times × N − minus`, N the samples an update weighs (new + reused; thesis 500 + 500):
    /// the thesis's sample counts are for N = 1000 and a reduced run's criteria scale with it.
    PerSample { times: f64, minus: f64 },
}

/// One bound of [`Rule::Bounds`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    /// How the report names the iteration (empty: the configuration's name is enough).
    pub label: &'static str,
    /// The iteration.
    pub at: At,
    /// The comparison.
    pub cmp: Cmp,
    /// The threshold.
    pub level: Level,
}

/// What a bound does with a configuration that has no value (an iteration the run lacks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missing {
    /// The bound fails (a missing final value is a broken run).
    Fails,
    /// The whole claim is not run (a run too short for the iteration the thesis names).
    NotRun,
    /// The configuration is left out of the claim.
    Skip,
}

/// A comparison of two configurations' values: `a` above `b` by more than `margin` and more
/// than the noise (the verdict module's noise rule).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Above {
    /// Learner and K of the higher one.
    pub a: (&'static str, usize),
    /// Learner and K of the lower one.
    pub b: (&'static str, usize),
    /// The margin.
    pub margin: f64,
}

/// The value of a configuration that [`Rule::Compare`] compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Value {
    /// The final mean ± std over trials.
    FinalMean,
    /// The mean curve averaged over all iterations (no per-trial spread: only a tie is noise).
    CurveAverage,
    /// The final std over trials (a criterion on the spread: needs enough trials).
    FinalSpread,
}

/// A criterion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// Every learner × K's mean at each bound's iteration against the bound's level, one check
    /// each; K in `unchecked` are shown but not judged.
    Bounds {
        bounds: &'static [Bound],
        missing: Missing,
        unchecked: &'static [usize],
    },
    /// At the spec's one K: the mean curves of `earlier` reach `level` at an earlier iteration
    /// than the one of `later` (one that never reaches it is last).
    FirstToReach {
        level: f64,
        earlier: &'static [&'static str],
        later: &'static str,
    },
    /// Final values: every learner but `below` has a mean ≥ `mean` and every trial ≥
    /// `every_trial`; the mean of `below` is under each of theirs.
    EveryTrialAtLeast {
        mean: f64,
        every_trial: f64,
        below: &'static str,
    },
    /// Final values ≥ `found` count as found: every learner but `never` finds it in a share of
    /// trials in [`often_from`, `often_below`), `never` in none.
    FoundOften {
        found: f64,
        often_from: f64,
        often_below: f64,
        never: &'static str,
    },
    /// Groups of comparisons of [`Value`]s, one check per group (all of it must hold).
    Compare {
        value: Value,
        groups: &'static [&'static [Above]],
    },
    /// Each K: the first learner's mean curve peaks before iteration `before` and ends more
    /// than `drop` below its peak.
    PeakThenFalls { before: usize, drop: f64 },
    /// Each K: the first learner's final mean is ≥ `fraction` × the peak of its mean curve and
    /// above the second learner's final mean.
    HoldsPeakAbove { fraction: f64 },
    /// The peak of each learner's mean curve within `tolerance` of its target.
    PeakNear {
        targets: &'static [(&'static str, f64)],
        tolerance: f64,
    },
    /// Over the spec's K: `flat` ends no more than one std above its first K (a criterion on
    /// the spread), every other learner rises with K, and from each K of `above_flat_from` on
    /// every other learner is above `flat`.
    OptionsTrend {
        flat: &'static str,
        above_flat_from: &'static [usize],
    },
}

const HIREPS: &str = "hireps";
const EM: &str = "lhireps-em";
const NON_EM: &str = "lhireps";
const ALL: &[&str] = &[HIREPS, EM, NON_EM];
const LHIREPS: &[&str] = &[EM, NON_EM];
const BEST: Metric = Metric::Column("best_option_reward");
const DIVERSITY: Metric = Metric::Column("diversity");
const WITHOUT_TWO_BEST: Metric = Metric::Column("best_option_reward_without_two_best_modes");
const EFFECTIVE: Metric = Metric::Column("effective_samples");
const LOO_DIVERSITY: Metric = Metric::Final("leave_one_out_diversity");

const fn above(a: (&'static str, usize), b: (&'static str, usize), margin: f64) -> Above {
    Above { a, b, margin }
}

/// The Gaussian Task claims (thesis §5.1).
pub static GAUSSIAN_CLAIMS: &[ClaimSpec] = &[
    ClaimSpec {
        id: "gaussian-all-find-best",
        section: "5.1",
        figure: "5.4",
        thesis: "“All three algorithms find the best reward.”",
        criterion: "final best-option normalised reward ≥ 0.95 for each learner, K=10",
        metric: BEST,
        learners: ALL,
        options: &[10],
        rule: Rule::Bounds {
            bounds: &[Bound { label: "", at: At::Final, cmp: Cmp::AtLeast, level: Level::Value(0.95) }],
            missing: Missing::Fails,
            unchecked: &[],
        },
    },
    ClaimSpec {
        id: "gaussian-em-converges-faster",
        section: "5.1",
        figure: "5.4",
        thesis: "“HiREPS and the EM variant converge much faster to the maximum reward than the non-EM variant.”",
        criterion: "first iteration where the mean best-option reward ≥ 0.95, K=10: HiREPS and EM before non-EM",
        metric: BEST,
        learners: ALL,
        options: &[10],
        rule: Rule::FirstToReach { level: 0.95, earlier: &[HIREPS, EM], later: NON_EM },
    },
    ClaimSpec {
        id: "gaussian-hireps-options-die",
        section: "5.1",
        figure: "5.2",
        thesis: "“After less than ten iterations many of the options [of HiREPS] have zero probability”; “generally all options except one have zero probability.”",
        criterion: "HiREPS K=10: mean active options at iteration 10 ≤ 5, and at the end ≤ 1.5",
        metric: Metric::Column("active_options"),
        learners: &[HIREPS],
        options: &[10],
        rule: Rule::Bounds {
            bounds: &[
                Bound { label: "iteration 10", at: At::Iteration(10), cmp: Cmp::AtMost, level: Level::Value(5.0) },
                Bound { label: "final", at: At::Final, cmp: Cmp::AtMost, level: Level::Value(1.5) },
            ],
            missing: Missing::NotRun,
            unchecked: &[],
        },
    },
    ClaimSpec {
        id: "gaussian-without-best-mode",
        section: "5.1",
        figure: "5.6",
        thesis: "Without the highest mode “the best option of our new approach in both variants always converged to the maximum, whereas the best option of HiREPS does not”.",
        criterion: "K=10, final: both LHiREPS ≥ 0.95 in mean and every trial ≥ 0.9; HiREPS mean below both",
        metric: Metric::Column("best_option_reward_without_best_mode"),
        learners: ALL,
        options: &[10],
        rule: Rule::EveryTrialAtLeast { mean: 0.95, every_trial: 0.9, below: HIREPS },
    },
    ClaimSpec {
        id: "gaussian-third-mode-found-often",
        section: "5.1",
        figure: "5.8",
        thesis: "Without the two highest modes “both LHiREPS variants find the third-best mode often but not always … HiREPS never finds the third-best mode”.",
        criterion: "K=10, final reward ≥ 0.9 counts as found: LHiREPS in ≥ 50% and < 100% of trials, HiREPS in none",
        metric: WITHOUT_TWO_BEST,
        learners: ALL,
        options: &[10],
        rule: Rule::FoundOften { found: 0.9, often_from: 0.5, often_below: 1.0, never: HIREPS },
    },
    ClaimSpec {
        id: "gaussian-non-em-more-diverse",
        section: "5.1",
        figure: "5.8",
        thesis: "“On average the non-EM variant is slightly more diverse than the EM variant.”",
        criterion: "K=10, final reward without the two highest modes: non-EM mean > EM mean + 0.005",
        metric: WITHOUT_TWO_BEST,
        learners: LHIREPS,
        options: &[10],
        rule: Rule::Compare {
            value: Value::FinalMean,
            groups: &[&[above((NON_EM, 10), (EM, 10), 0.005)]],
        },
    },
    ClaimSpec {
        id: "gaussian-em-diversity-falls",
        section: "5.1",
        figure: "5.10",
        thesis: "“The diversity of the EM variant rises fast, but always decreases again between the 10th and 20th iteration.”",
        criterion: "EM, each K: the mean diversity curve peaks before iteration 20 and ends below its peak",
        metric: DIVERSITY,
        learners: &[EM],
        options: &[5, 10, 20],
        rule: Rule::PeakThenFalls { before: 20, drop: 0.005 },
    },
    ClaimSpec {
        id: "gaussian-non-em-keeps-diversity",
        section: "5.1",
        figure: "5.9",
        thesis: "“The non-EM variant does not decrease again generally and also finds more modes on average [than EM].”",
        criterion: "each K: non-EM final diversity ≥ 0.95 × its peak, and > EM final diversity",
        metric: DIVERSITY,
        learners: &[NON_EM, EM],
        options: &[5, 10, 20],
        rule: Rule::HoldsPeakAbove { fraction: 0.95 },
    },
    ClaimSpec {
        id: "gaussian-diversity-peaks",
        section: "5.1",
        figure: "5.9/5.10",
        thesis: "“For 10 options … the non-EM variant reaches up to 85% and the EM variant only reaches a bit above 75%.”",
        criterion: "K=10, peak of the mean diversity curve within ±0.05 of 0.85 (non-EM) and 0.77 (EM)",
        metric: DIVERSITY,
        learners: &[NON_EM, EM],
        options: &[10],
        rule: Rule::PeakNear { targets: &[(NON_EM, 0.85), (EM, 0.77)], tolerance: 0.05 },
    },
    ClaimSpec {
        id: "gaussian-hireps-20-most-diverse",
        section: "5.1",
        figure: "5.9",
        thesis: "HiREPS with 20 options were “the most diverse HiREPS trials”.",
        criterion: "final HiREPS diversity: K=20 above K=5 and above K=10 (a tie is no support)",
        metric: DIVERSITY,
        learners: &[HIREPS],
        options: &[5, 10, 20],
        rule: Rule::Compare {
            value: Value::FinalMean,
            groups: &[&[above((HIREPS, 20), (HIREPS, 5), 0.0), above((HIREPS, 20), (HIREPS, 10), 0.0)]],
        },
    },
];

/// The reaching claims (thesis §5.2).
pub static REACH_CLAIMS: &[ClaimSpec] = &[
    ClaimSpec {
        id: "reach-em-vs-non-em",
        section: "5.2",
        figure: "5.13",
        thesis: "“The difference between our EM and our non-EM variant is very small … for two options the EM variant is slightly better, but for five and ten options the non-EM variant is slightly better.”",
        criterion: "final best-option reward: EM > non-EM for K=2, non-EM > EM for K=5, 10",
        metric: BEST,
        learners: LHIREPS,
        options: &[2, 5, 10],
        rule: Rule::Compare {
            value: Value::FinalMean,
            groups: &[
                &[above((EM, 2), (NON_EM, 2), 0.0)],
                &[above((NON_EM, 5), (EM, 5), 0.0)],
                &[above((NON_EM, 10), (EM, 10), 0.0)],
            ],
        },
    },
    ClaimSpec {
        id: "reach-hireps-best-at-10",
        section: "5.2",
        figure: "5.13",
        thesis: "“For 10 options HiREPS is slightly better than our two variants.”",
        criterion: "K=10 final best-option reward: HiREPS > EM and > non-EM",
        metric: BEST,
        learners: ALL,
        options: &[10],
        rule: Rule::Compare {
            value: Value::FinalMean,
            groups: &[&[above((HIREPS, 10), (EM, 10), 0.0)], &[above((HIREPS, 10), (NON_EM, 10), 0.0)]],
        },
    },
    ClaimSpec {
        id: "reach-more-options-faster",
        section: "5.2",
        figure: "5.13",
        thesis: "“Using more options improves the learning speed of our algorithm.”",
        criterion: "non-EM: mean best-option reward averaged over all iterations increases with K",
        metric: BEST,
        learners: &[NON_EM],
        options: &[2, 5, 10],
        rule: Rule::Compare {
            value: Value::CurveAverage,
            groups: &[&[above((NON_EM, 5), (NON_EM, 2), 0.0)], &[above((NON_EM, 10), (NON_EM, 5), 0.0)]],
        },
    },
    ClaimSpec {
        id: "reach-diversity-with-options",
        section: "5.2",
        figure: "5.14",
        thesis: "“HiREPS does not benefit from using more options … our EM and non-EM improve in diversity the more options are used. For 5 and 10 options our variants are better than HiREPS.”",
        criterion: "leave-one-out diversity: HiREPS K=10 ≤ K=2 + its std; EM and non-EM increase with K; both above HiREPS for K=5, 10",
        metric: LOO_DIVERSITY,
        learners: ALL,
        options: &[2, 5, 10],
        rule: Rule::OptionsTrend { flat: HIREPS, above_flat_from: &[5, 10] },
    },
    ClaimSpec {
        id: "reach-non-em-spread",
        section: "5.2",
        figure: "5.14",
        thesis: "“The non-EM variant has much higher standard deviation than the EM variant.”",
        criterion: "leave-one-out diversity std: non-EM > EM for K=5 and 10",
        metric: LOO_DIVERSITY,
        learners: LHIREPS,
        options: &[5, 10],
        rule: Rule::Compare {
            value: Value::FinalSpread,
            groups: &[&[above((NON_EM, 5), (EM, 5), 0.0)], &[above((NON_EM, 10), (EM, 10), 0.0)]],
        },
    },
    ClaimSpec {
        id: "reach-hireps-options-die",
        section: "5.2",
        figure: "5.15",
        thesis: "For HiREPS on the reaching task “most options end with zero probability”.",
        criterion: "HiREPS final active options < K/2 for K=5 and 10",
        metric: Metric::Column("active_options"),
        learners: &[HIREPS],
        options: &[2, 5, 10],
        rule: Rule::Bounds {
            bounds: &[Bound { label: "", at: At::Final, cmp: Cmp::Below, level: Level::PerOption(0.5) }],
            missing: Missing::Fails,
            // K/2 = 1 and one option is always active: the bound cannot hold for K=2.
            unchecked: &[2],
        },
    },
    ClaimSpec {
        id: "reach-effective-samples-k2",
        section: "5.2",
        figure: "5.16",
        thesis: "K=2: “In the beginning both options can use effectively 1000 samples, but after 50 iterations option 1 has only about 700 effective samples and option 2 has only about 300.”",
        criterion: "non-EM K=2, N samples per update (new + reused; thesis 1000): summed effective samples = 2N at iteration 0 and ≤ 1.3 N at iteration 50",
        metric: EFFECTIVE,
        learners: &[NON_EM],
        options: &[2],
        rule: Rule::Bounds {
            bounds: &[
                // Our choice: one sample of slack, so one sample whose weight falls under the
                // count's cut does not decide the claim.
                Bound { label: "sum at 0", at: At::Iteration(0), cmp: Cmp::AtLeast, level: Level::PerSample { times: 2.0, minus: 1.0 } },
                Bound { label: "at 50", at: At::Iteration(50), cmp: Cmp::AtMost, level: Level::PerSample { times: 1.3, minus: 0.0 } },
            ],
            missing: Missing::NotRun,
            unchecked: &[],
        },
    },
    ClaimSpec {
        id: "reach-effective-samples-40",
        section: "5.2",
        figure: "5.17",
        thesis: "“For all algorithms the sum is below 2000 at the 40th iteration.”",
        criterion: "summed effective samples at iteration 40 < 2N for every learner and K (N samples per update, new + reused; thesis 1000)",
        metric: EFFECTIVE,
        learners: ALL,
        options: &[2, 5, 10],
        rule: Rule::Bounds {
            bounds: &[Bound { label: "", at: At::Iteration(40), cmp: Cmp::Below, level: Level::PerSample { times: 2.0, minus: 0.0 } }],
            missing: Missing::Skip,
            unchecked: &[],
        },
    },
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::claims::LOOP_COLUMNS_READ;
    use crate::grid::{ALGOS, GAUSSIAN_OPTIONS, REACH_OPTIONS};
    use crate::results::task_columns;

    /// The task's final metrics in `summary.json` that a spec may name (beyond the run loop's
    /// columns, which the summary holds too): the reaching task's, by the name it writes.
    const TASK_FINAL_METRICS: [(&str, &str); 2] = [
        ("reach", "leave_one_out_diversity"),
        ("reach", "best_option_via_point_reward"),
    ];

    /// What is wrong with a spec of `task`'s grid, if anything.
    fn problems(spec: &ClaimSpec, task: &str, options: &[usize]) -> Vec<String> {
        let mut out = Vec::new();
        let known = match spec.metric {
            Metric::Column(c) => LOOP_COLUMNS_READ.contains(&c) || task_columns(task).contains(&c),
            Metric::Final(m) => TASK_FINAL_METRICS.contains(&(task, m)),
        };
        if !known {
            out.push(format!(
                "metric {:?} is not in the {task} results",
                spec.metric
            ));
        }
        let mut named: Vec<&str> = spec.learners.to_vec();
        let mut ks: Vec<usize> = spec.options.to_vec();
        match spec.rule {
            Rule::Bounds { unchecked, .. } => ks.extend(unchecked),
            Rule::FirstToReach { earlier, later, .. } => {
                named.extend(earlier.iter().chain([&later]))
            }
            Rule::EveryTrialAtLeast { below, .. } => named.push(below),
            Rule::FoundOften { never, .. } => named.push(never),
            Rule::Compare { groups, .. } => {
                for c in groups.iter().flat_map(|g| g.iter()) {
                    named.extend([c.a.0, c.b.0]);
                    ks.extend([c.a.1, c.b.1]);
                }
            }
            Rule::PeakNear { targets, .. } => named.extend(targets.iter().map(|t| t.0)),
            Rule::OptionsTrend {
                flat,
                above_flat_from,
            } => {
                named.push(flat);
                ks.extend(above_flat_from);
            }
            Rule::PeakThenFalls { .. } | Rule::HoldsPeakAbove { .. } => {}
        }
        for a in named {
            if !ALGOS.contains(&a) || !spec.learners.contains(&a) {
                out.push(format!(
                    "learner `{a}` is not one of the spec's learners of the grid"
                ));
            }
        }
        for k in ks {
            if !options.contains(&k) || !spec.options.contains(&k) {
                out.push(format!("K={k} is not one of the spec's K of the grid"));
            }
        }
        let single_k = matches!(
            spec.rule,
            Rule::FirstToReach { .. }
                | Rule::EveryTrialAtLeast { .. }
                | Rule::FoundOften { .. }
                | Rule::PeakNear { .. }
        );
        if single_k && spec.options.len() != 1 {
            out.push("the rule reads one K".into());
        }
        if matches!(spec.rule, Rule::HoldsPeakAbove { .. }) && spec.learners.len() != 2 {
            out.push("the rule compares two learners".into());
        }
        let curve_of_summary = matches!(
            spec.rule,
            Rule::FirstToReach { .. }
                | Rule::PeakThenFalls { .. }
                | Rule::HoldsPeakAbove { .. }
                | Rule::PeakNear { .. }
                | Rule::Compare {
                    value: Value::CurveAverage,
                    ..
                }
        );
        if curve_of_summary && matches!(spec.metric, Metric::Final(_)) {
            out.push("a final metric of the summary has no curve".into());
        }
        if let Rule::Bounds { bounds, .. } = spec.rule {
            if bounds.iter().any(|b| b.at != At::Final) && matches!(spec.metric, Metric::Final(_)) {
                out.push("a final metric of the summary has no value at an iteration".into());
            }
        }
        out
    }

    #[test]
    fn every_spec_names_a_metric_of_the_results_and_learners_and_k_of_its_grid() {
        for (task, specs, options) in [
            ("gaussian", GAUSSIAN_CLAIMS, GAUSSIAN_OPTIONS),
            ("reach", REACH_CLAIMS, REACH_OPTIONS),
        ] {
            for spec in specs {
                let p = problems(spec, task, &options);
                assert!(p.is_empty(), "{task} claim {}: {p:?}", spec.id);
            }
        }
        let mut ids: Vec<&str> = GAUSSIAN_CLAIMS
            .iter()
            .chain(REACH_CLAIMS)
            .map(|s| s.id)
            .collect();
        ids.sort_unstable();
        let n = ids.len();
        ids.dedup();
        assert_eq!(ids.len(), n, "claim ids are unique");
    }

    #[test]
    fn a_typo_in_a_spec_is_named() {
        let spec = GAUSSIAN_CLAIMS[0];
        let typo = ClaimSpec {
            metric: Metric::Column("best_option_rewrd"),
            ..spec
        };
        assert_eq!(problems(&typo, "gaussian", &GAUSSIAN_OPTIONS).len(), 1);
        let learner = ClaimSpec {
            learners: &["hireps", "lhireps_em"],
            ..spec
        };
        assert_eq!(problems(&learner, "gaussian", &GAUSSIAN_OPTIONS).len(), 1);
        let k = ClaimSpec {
            options: &[2],
            ..spec
        };
        assert_eq!(problems(&k, "gaussian", &GAUSSIAN_OPTIONS).len(), 1);
        // A reaching metric is not in the Gaussian results.
        let other_task = REACH_CLAIMS
            .iter()
            .find(|s| matches!(s.metric, Metric::Final(_)))
            .expect("a reach spec on a summary metric");
        assert!(!problems(other_task, "gaussian", &GAUSSIAN_OPTIONS).is_empty());
    }
}
