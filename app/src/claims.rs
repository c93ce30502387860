//! The thesis's §5 claims checked on our results: [`evaluate`] reads one [`ClaimSpec`] of
//! [`GAUSSIAN_CLAIMS`] or [`REACH_CLAIMS`] and turns our results (mean ± std over trials) into
//! a row of the claims table with a verdict.

use std::fmt::Write as _;

use crate::claim_specs::{Above, At, Bound, Cmp, Level, Metric, Missing, Rule, Value};
pub use crate::claim_specs::{ClaimSpec, GAUSSIAN_CLAIMS, REACH_CLAIMS};
use crate::figures::{algo_name, curve, find, CellData};
use crate::verdict::{above, enough_for_spread, Check, Stat};
pub(super) use crate::verdict::{final_stat, pm};
pub use crate::verdict::{Verdict, MIN_TRIALS_FOR_SPREAD};
use versatile::experiment::records::MetricsRow;

/// One row of the claims table.
#[derive(Debug, Clone)]
pub struct Claim {
    /// The spec's id.
    pub id: &'static str,
    /// The thesis figure it is about.
    pub figure: &'static str,
    /// What the thesis says.
    pub thesis: &'static str,
    /// The criterion we check.
    pub criterion: &'static str,
    /// Our numbers.
    pub ours: String,
    /// The verdict.
    pub verdict: Verdict,
}

/// The run loop's `metrics.csv` columns a spec may name; any other column is the task's.
pub const LOOP_COLUMNS_READ: [&str; 3] =
    ["best_option_reward", "active_options", "effective_samples"];

/// A `metrics.csv` column's value in a row; NaN where the row has no such column.
fn column_value(row: &MetricsRow, name: &str) -> f64 {
    match name {
        "best_option_reward" => row.best_option_reward,
        "active_options" => row.active_options as f64,
        "effective_samples" => row.effective_samples as f64,
        _ => crate::results::task_value(row, name),
    }
}

/// The report's short name of a learner in a comparison.
fn short_name(algo: &str) -> &'static str {
    match algo {
        "lhireps-em" => "EM",
        "lhireps" => "non-EM",
        other => algo_name(other),
    }
}

/// The claims of a grid (`gaussian` or `reach`), in the table's order.
#[must_use]
pub fn claims(task: &str, cells: &[CellData]) -> Vec<Claim> {
    let specs = if task == "gaussian" {
        GAUSSIAN_CLAIMS
    } else {
        REACH_CLAIMS
    };
    specs.iter().map(|s| evaluate(s, task, cells)).collect()
}

/// The Gaussian Task claims (thesis §5.1).
#[must_use]
pub fn gaussian_claims(cells: &[CellData]) -> Vec<Claim> {
    claims("gaussian", cells)
}

/// The reaching claims (thesis §5.2).
#[must_use]
pub fn reach_claims(cells: &[CellData]) -> Vec<Claim> {
    claims("reach", cells)
}

/// One claim on the configurations of `task` in `cells`.
#[must_use]
pub fn evaluate(spec: &ClaimSpec, task: &str, cells: &[CellData]) -> Claim {
    let on = On { spec, task, cells };
    let mut ours = String::new();
    let verdict = match spec.rule {
        Rule::Bounds {
            bounds,
            missing,
            unchecked,
        } => on.bounds(&mut ours, bounds, missing, unchecked),
        Rule::FirstToReach {
            level,
            earlier,
            later,
        } => on.first_to_reach(&mut ours, level, earlier, later),
        Rule::EveryTrialAtLeast {
            mean,
            every_trial,
            below,
        } => on.every_trial_at_least(&mut ours, mean, every_trial, below),
        Rule::FoundOften {
            found,
            often_from,
            often_below,
            never,
        } => on.found_often(&mut ours, found, often_from..often_below, never),
        Rule::Compare { value, groups } => on.compare(&mut ours, value, groups),
        Rule::PeakThenFalls { before, drop } => on.peak_then_falls(&mut ours, before, drop),
        Rule::HoldsPeakAbove { fraction } => on.holds_peak_above(&mut ours, fraction),
        Rule::PeakNear { targets, tolerance } => on.peak_near(&mut ours, targets, tolerance),
        Rule::OptionsTrend {
            flat,
            above_flat_from,
        } => on.options_trend(&mut ours, flat, above_flat_from),
    };
    ours.truncate(ours.trim_end_matches("; ").len());
    Claim {
        id: spec.id,
        figure: spec.figure,
        thesis: spec.thesis,
        criterion: spec.criterion,
        ours,
        verdict,
    }
}

/// A spec evaluated on a grid's results.
struct On<'a> {
    spec: &'a ClaimSpec,
    task: &'a str,
    cells: &'a [CellData],
}

const NO_VALUE: Stat = Stat {
    mean: f64::NAN,
    std: f64::NAN,
    n: 0,
};

/// A value without a per-trial spread: only a tie is within noise.
fn exact(mean: f64) -> Stat {
    Stat {
        mean,
        std: 0.0,
        n: 0,
    }
}

impl On<'_> {
    fn cell(&self, algo: &str, k: usize) -> Option<&CellData> {
        find(self.cells, self.task, algo, k)
    }

    /// Every learner's configuration at the spec's first K, or `None` if one is missing.
    fn all_learners(&self) -> Option<Vec<(&'static str, &CellData)>> {
        let k = *self.spec.options.first()?;
        self.spec
            .learners
            .iter()
            .map(|a| self.cell(a, k).map(|c| (*a, c)))
            .collect()
    }

    /// Per-trial finite values of the metric at `at` (empty for a final metric of the summary).
    fn values(&self, c: &CellData, at: At) -> Vec<f64> {
        let Metric::Column(name) = self.spec.metric else {
            return Vec::new();
        };
        let it = match at {
            At::Final => c.config.iterations.saturating_sub(1),
            At::Iteration(it) => it,
        };
        c.rows
            .iter()
            .filter(|r| r.iteration == it)
            .map(|r| column_value(r, name))
            .filter(|v| v.is_finite())
            .collect()
    }

    /// Mean ± std over trials at `at`; `None` where the summary has no such final metric.
    fn stat(&self, c: &CellData, at: At) -> Option<Stat> {
        match (self.spec.metric, at) {
            (Metric::Column(_), _) => Some(Stat::of(&self.values(c, at))),
            (Metric::Final(name), At::Final) => final_stat(c, name),
            (Metric::Final(_), At::Iteration(_)) => None,
        }
    }

    /// The mean over trials per iteration (empty for a final metric of the summary).
    fn mean_curve(&self, c: &CellData) -> Vec<f64> {
        match self.spec.metric {
            Metric::Column(name) => curve(&c.rows, |r| column_value(r, name)).0,
            Metric::Final(_) => Vec::new(),
        }
    }

    fn peak(&self, c: &CellData) -> f64 {
        argmax(&self.mean_curve(c)).map_or(f64::NAN, |p| p.1)
    }

    fn bounds(
        &self,
        ours: &mut String,
        bounds: &[Bound],
        missing: Missing,
        unchecked: &[usize],
    ) -> Verdict {
        let (learners, options) = (self.spec.learners, self.spec.options);
        let one_cell = learners.len() == 1 && options.len() == 1;
        let per_sample = |b: &Bound| matches!(b.level, Level::PerSample { .. });
        let (mut checks, mut not_run) = (Vec::new(), false);
        for algo in learners {
            for &k in options {
                let Some(c) = self.cell(algo, k) else {
                    continue;
                };
                let n = samples_per_update(c);
                if one_cell && bounds.iter().any(per_sample) {
                    let _ = write!(ours, "N = {n:.0}; ");
                }
                let name = match (learners.len() > 1, options.len() > 1) {
                    (true, true) => format!("{} K={k}", algo_name(algo)),
                    (true, false) => algo_name(algo).to_string(),
                    (false, true) => format!("K={k}"),
                    (false, false) => String::new(),
                };
                for b in bounds {
                    let s = self.stat(c, b.at).unwrap_or(NO_VALUE);
                    if missing == Missing::Skip && !s.mean.is_finite() {
                        continue;
                    }
                    let level = match b.level {
                        Level::Value(v) => v,
                        Level::PerOption(times) => times * k as f64,
                        Level::PerSample { times, minus } => times * n - minus,
                    };
                    let label = format!("{name} {}", b.label);
                    let _ = write!(ours, "{}: {}", label.trim(), pm(s));
                    if let (false, Level::PerSample { times, .. }) = (one_cell, b.level) {
                        let _ = write!(ours, " ({times}N = {level:.0})");
                    }
                    ours.push_str("; ");
                    if unchecked.contains(&k) {
                        continue;
                    }
                    not_run |= missing == Missing::NotRun && s.mean.is_nan();
                    checks.push(Check::from(match b.cmp {
                        Cmp::AtLeast => s.mean >= level,
                        Cmp::AtMost => s.mean <= level,
                        Cmp::Below => s.mean < level,
                    }));
                }
            }
        }
        if not_run {
            Verdict::NotRun
        } else {
            Verdict::of(&checks)
        }
    }

    fn first_to_reach(
        &self,
        ours: &mut String,
        level: f64,
        earlier: &[&str],
        later: &str,
    ) -> Verdict {
        let Some(cells) = self.all_learners() else {
            return Verdict::NotRun;
        };
        let first = |algo: &str| {
            let (_, c) = cells.iter().find(|(a, _)| *a == algo)?;
            self.mean_curve(c).iter().position(|m| *m >= level)
        };
        let show = |i: Option<usize>| i.map_or("never".into(), |i| i.to_string());
        *ours = cells
            .iter()
            .map(|(a, _)| format!("{} {}", short_name(a), show(first(a))))
            .collect::<Vec<_>>()
            .join(", ");
        let last = first(later);
        let before = |a: Option<usize>| match (a, last) {
            (Some(a), Some(n)) => a < n,
            (Some(_), None) => true,
            _ => false,
        };
        let checks: Vec<Check> = earlier.iter().map(|a| before(first(a)).into()).collect();
        Verdict::of(&checks)
    }

    fn every_trial_at_least(
        &self,
        ours: &mut String,
        mean: f64,
        every_trial: f64,
        below: &str,
    ) -> Verdict {
        let Some(cells) = self.all_learners() else {
            return Verdict::NotRun;
        };
        let finals: Vec<(&str, Vec<f64>)> = cells
            .iter()
            .map(|(a, c)| (*a, self.values(c, At::Final)))
            .collect();
        let low = finals
            .iter()
            .find(|(a, _)| *a == below)
            .map_or(NO_VALUE, |(_, v)| Stat::of(v));
        let mut pieces = Vec::new();
        let (mut checks, mut above_low) = (Vec::new(), Vec::new());
        for (a, v) in &finals {
            let s = Stat::of(v);
            if *a == below {
                pieces.push(format!("{} {}", short_name(a), pm(s)));
                continue;
            }
            let min = v.iter().copied().fold(f64::NAN, f64::min);
            pieces.push(format!("{} {} (min {min:.3})", short_name(a), pm(s)));
            checks.push((s.mean >= mean && v.iter().all(|x| *x >= every_trial)).into());
            above_low.push(above(s, low, 0.0));
        }
        *ours = pieces.join("; ");
        checks.push(Check::all(&above_low));
        Verdict::of(&checks)
    }

    fn found_often(
        &self,
        ours: &mut String,
        found: f64,
        often: std::ops::Range<f64>,
        never: &str,
    ) -> Verdict {
        let Some(cells) = self.all_learners() else {
            return Verdict::NotRun;
        };
        let finals: Vec<(&str, Vec<f64>)> = cells
            .iter()
            .map(|(a, c)| (*a, self.values(c, At::Final)))
            .collect();
        let share = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().filter(|x| **x >= found).count() as f64 / v.len() as f64
            }
        };
        let shown: Vec<String> = finals
            .iter()
            .map(|(a, v)| format!("{} {:.0}%", short_name(a), 100.0 * share(v)))
            .collect();
        *ours = format!("found in: {} of trials", shown.join(", "));
        // "Often but not always" is a frequency over trials.
        let stats: Vec<Stat> = finals.iter().map(|(_, v)| Stat::of(v)).collect();
        let spread = enough_for_spread(&stats);
        let checks: Vec<Check> = finals
            .iter()
            .map(|(a, v)| {
                if *a == never {
                    (share(v) == 0.0).into()
                } else {
                    spread.unwrap_or_else(|| often.contains(&share(v)).into())
                }
            })
            .collect();
        Verdict::of(&checks)
    }

    fn compare(&self, ours: &mut String, value: Value, groups: &[&[Above]]) -> Verdict {
        let (learners, options) = (self.spec.learners, self.spec.options);
        let value_of = |a: &str, k: usize| {
            let c = self.cell(a, k)?;
            match value {
                Value::FinalMean | Value::FinalSpread => self.stat(c, At::Final),
                Value::CurveAverage => {
                    let finite: Vec<f64> = self
                        .mean_curve(c)
                        .into_iter()
                        .filter(|x| x.is_finite())
                        .collect();
                    Some(exact(Stat::of(&finite).mean))
                }
            }
        };
        let show = |s: Stat| match value {
            Value::FinalMean => pm(s),
            Value::CurveAverage => format!("{:.0}", s.mean),
            Value::FinalSpread => format!("{:.0}", s.std),
        };
        let spread = if value == Value::FinalSpread {
            "std "
        } else {
            ""
        };
        // One row per K when both learners and K vary, else a single row; a row is shown (and
        // compared) only when every configuration in it has a value.
        let by_k = learners.len() > 1 && options.len() > 1;
        let rows: Vec<Vec<(&str, usize)>> = if by_k {
            let row = |k: usize| learners.iter().map(|a| (*a, k)).collect();
            options.iter().map(|k| row(*k)).collect()
        } else {
            let all = learners
                .iter()
                .flat_map(|a| options.iter().map(move |k| (*a, *k)));
            vec![all.collect()]
        };
        let mut shown: Vec<((&str, usize), Stat)> = Vec::new();
        for row in rows {
            let Some(values) = row
                .iter()
                .map(|(a, k)| value_of(a, *k))
                .collect::<Option<Vec<Stat>>>()
            else {
                continue;
            };
            let piece = |((a, k), s): (&(&str, usize), &Stat)| match (by_k, learners.len() > 1) {
                (false, false) => format!("K={k}: {}", show(*s)),
                _ => format!("{} {}", short_name(a), show(*s)),
            };
            let pieces: Vec<String> = row.iter().zip(&values).map(piece).collect();
            if by_k {
                let _ = write!(ours, "K={}: {spread}{}; ", row[0].1, pieces.join(", "));
            } else if learners.len() > 1 {
                let _ = write!(ours, "{spread}{}", pieces.join(", "));
            } else {
                let _ = write!(ours, "{spread}{}", pieces.join("; "));
            }
            shown.extend(row.into_iter().zip(values));
        }
        let get = |cell: (&str, usize)| shown.iter().find(|(c, _)| *c == cell).map(|(_, s)| *s);
        let mut checks = Vec::new();
        for group in groups {
            let Some(pairs) = group
                .iter()
                .map(|c| Some((get(c.a)?, get(c.b)?, c.margin)))
                .collect::<Option<Vec<_>>>()
            else {
                continue;
            };
            let stats: Vec<Stat> = pairs.iter().flat_map(|(a, b, _)| [*a, *b]).collect();
            checks.push(match value {
                Value::FinalSpread => enough_for_spread(&stats).unwrap_or_else(|| {
                    let parts: Vec<Check> = pairs
                        .iter()
                        .map(|(a, b, m)| above(exact(a.std), exact(b.std), *m))
                        .collect();
                    Check::all(&parts)
                }),
                _ => {
                    let parts: Vec<Check> =
                        pairs.iter().map(|(a, b, m)| above(*a, *b, *m)).collect();
                    Check::all(&parts)
                }
            });
        }
        Verdict::of(&checks)
    }

    fn peak_then_falls(&self, ours: &mut String, before: usize, drop: f64) -> Verdict {
        let Some(algo) = self.spec.learners.first() else {
            return Verdict::NotRun;
        };
        let mut checks = Vec::new();
        for &k in self.spec.options {
            let Some(c) = self.cell(algo, k) else {
                continue;
            };
            let m = self.mean_curve(c);
            if let Some((peak_it, peak)) = argmax(&m) {
                let last = m.last().copied().unwrap_or(f64::NAN);
                let _ = write!(
                    ours,
                    "K={k}: peak {peak:.3} at {peak_it}, final {last:.3}; "
                );
                checks.push((peak_it < before && last < peak - drop).into());
            }
        }
        Verdict::of(&checks)
    }

    fn holds_peak_above(&self, ours: &mut String, fraction: f64) -> Verdict {
        let [holder, other] = self.spec.learners[..] else {
            return Verdict::NotRun;
        };
        let mut checks = Vec::new();
        for &k in self.spec.options {
            let (Some(h), Some(o)) = (self.cell(holder, k), self.cell(other, k)) else {
                continue;
            };
            let peak = self.peak(h);
            let (sh, so) = (
                Stat::of(&self.values(h, At::Final)),
                Stat::of(&self.values(o, At::Final)),
            );
            let _ = write!(
                ours,
                "K={k}: {} {} (peak {peak:.3}), {} {}; ",
                short_name(holder),
                pm(sh),
                short_name(other),
                pm(so)
            );
            checks.push(Check::all(&[
                (sh.mean >= fraction * peak).into(),
                above(sh, so, 0.0),
            ]));
        }
        Verdict::of(&checks)
    }

    fn peak_near(&self, ours: &mut String, targets: &[(&str, f64)], tolerance: f64) -> Verdict {
        let Some(cells) = self.all_learners() else {
            return Verdict::NotRun;
        };
        let peak = |algo: &str| {
            cells
                .iter()
                .find(|(a, _)| *a == algo)
                .map_or(f64::NAN, |(_, c)| self.peak(c))
        };
        let shown: Vec<String> = targets
            .iter()
            .map(|(a, _)| format!("{} peak {:.3}", short_name(a), peak(a)))
            .collect();
        *ours = shown.join(", ");
        let checks: Vec<Check> = targets
            .iter()
            .map(|(a, t)| ((peak(a) - t).abs() <= tolerance).into())
            .collect();
        Verdict::of(&checks)
    }

    fn options_trend(&self, ours: &mut String, flat: &str, above_flat_from: &[usize]) -> Verdict {
        let (learners, options) = (self.spec.learners, self.spec.options);
        let value = |a: &str, k: usize| self.stat(self.cell(a, k)?, At::Final);
        let mut checks = Vec::new();
        for a in learners {
            let Some(v) = options
                .iter()
                .map(|k| value(a, *k))
                .collect::<Option<Vec<Stat>>>()
            else {
                continue;
            };
            let shown: Vec<String> = v.iter().map(|s| pm(*s)).collect();
            let _ = write!(ours, "{}: {}; ", algo_name(a), shown.join(" / "));
            let (first, last) = (v[0], v[v.len() - 1]);
            checks.push(if *a == flat {
                // "Does not benefit": within one std of the fewest options, a criterion on the
                // spread.
                enough_for_spread(&[first, last])
                    .unwrap_or_else(|| (last.mean <= first.mean + first.std).into())
            } else {
                let rises: Vec<Check> = v.windows(2).map(|w| above(w[1], w[0], 0.0)).collect();
                Check::all(&rises)
            });
        }
        for &k in above_flat_from {
            let Some(low) = value(flat, k) else {
                continue;
            };
            let others: Option<Vec<Check>> = learners
                .iter()
                .filter(|a| **a != flat)
                .map(|a| Some(above(value(a, k)?, low, 0.0)))
                .collect();
            if let Some(others) = others {
                checks.push(Check::all(&others));
            }
        }
        if !checks.is_empty() {
            let ks: Vec<String> = options.iter().map(usize::to_string).collect();
            let _ = write!(ours, "(K = {})", ks.join(" / "));
        }
        Verdict::of(&checks)
    }
}

fn argmax(v: &[f64]) -> Option<(usize, f64)> {
    v.iter()
        .copied()
        .enumerate()
        .filter(|(_, x)| x.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// Samples an update weighs: the new ones plus the reused previous ones (thesis 500 + 500). The
/// thesis's effective-sample counts are for 1000; a reduced run's criteria scale with it.
fn samples_per_update(c: &CellData) -> f64 {
    (c.config.samples * if c.config.reuse_previous { 2 } else { 1 }) as f64
}
