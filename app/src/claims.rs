//! The thesis's §5 claims as checks: each turns a statement of the thesis into a criterion on
//! our results (mean ± std over trials) and a verdict.

use std::fmt::Write as _;

use crate::figures::{algo_name, curve, find, CellData};
use crate::grid::ALGOS;
use crate::results::task_value;
use crate::verdict::{above, enough_for_spread, Check, Stat};
pub use crate::verdict::{Verdict, MIN_TRIALS_FOR_SPREAD};
use versatile::experiment::records::MetricsRow;

/// One row of the claims table.
#[derive(Debug, Clone)]
pub struct Claim {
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

/// Per-trial values of a column at one iteration (`None` = last).
fn at(c: &CellData, it: Option<usize>, column: fn(&MetricsRow) -> f64) -> Vec<f64> {
    let it = it.unwrap_or(c.config.iterations.saturating_sub(1));
    c.rows
        .iter()
        .filter(|r| r.iteration == it)
        .map(column)
        .filter(|v| v.is_finite())
        .collect()
}

fn ms(values: &[f64]) -> Stat {
    Stat::of(values)
}

/// `mean ± std`, or `—` when there is no value.
pub(super) fn pm(s: Stat) -> String {
    let (m, s) = (s.mean, s.std);
    if !m.is_finite() {
        "—".into()
    } else if m.abs() >= 100.0 {
        format!("{m:.0} ± {s:.0}")
    } else {
        format!("{m:.3} ± {s:.3}")
    }
}

/// A final metric of `summary.json` (over the configuration's trials).
pub(super) fn final_stat(c: &CellData, name: &str) -> Option<Stat> {
    c.summary.final_metrics.get(name).map(|s| Stat {
        mean: s.mean,
        std: s.std,
        n: c.summary.trials,
    })
}

fn best(r: &MetricsRow) -> f64 {
    r.best_option_reward
}
fn without1(r: &MetricsRow) -> f64 {
    task_value(r, "best_option_reward_without_best_mode")
}
fn without2(r: &MetricsRow) -> f64 {
    task_value(r, "best_option_reward_without_two_best_modes")
}
fn diversity(r: &MetricsRow) -> f64 {
    task_value(r, "diversity")
}
fn active(r: &MetricsRow) -> f64 {
    r.active_options as f64
}
fn effective(r: &MetricsRow) -> f64 {
    r.effective_samples as f64
}

/// First iteration at which the mean curve reaches `level`.
fn reaches(c: &CellData, column: fn(&MetricsRow) -> f64, level: f64) -> Option<usize> {
    curve(&c.rows, column).0.iter().position(|m| *m >= level)
}

fn claim(figure: &'static str, thesis: &'static str, criterion: &'static str) -> Claim {
    Claim {
        figure,
        thesis,
        criterion,
        ours: String::new(),
        verdict: Verdict::NotRun,
    }
}

/// The Gaussian Task claims (thesis §5.1).
#[must_use]
pub fn gaussian_claims(cells: &[CellData]) -> Vec<Claim> {
    let g = |a: &str, k: usize| find(cells, "gaussian", a, k);
    let k10: Vec<&CellData> = ALGOS.iter().filter_map(|a| g(a, 10)).collect();
    let mut claims = Vec::new();

    let mut c = claim(
        "5.4",
        "“All three algorithms find the best reward.”",
        "final best-option normalised reward ≥ 0.95 for each learner, K=10",
    );
    let mut checks = Vec::new();
    for cell in &k10 {
        let s = ms(&at(cell, None, best));
        let _ = write!(c.ours, "{}: {}; ", algo_name(&cell.algo), pm(s));
        checks.push(Check::from(s.mean >= 0.95));
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);

    let mut c = claim("5.4", "“HiREPS and the EM variant converge much faster to the maximum reward than the non-EM variant.”", "first iteration where the mean best-option reward ≥ 0.95, K=10: HiREPS and EM before non-EM");
    if let (Some(h), Some(e), Some(n)) = (g("hireps", 10), g("lhireps-em", 10), g("lhireps", 10)) {
        let [ih, ie, i_n] = [h, e, n].map(|x| reaches(x, best, 0.95));
        let show = |i: Option<usize>| i.map_or("never".into(), |i| i.to_string());
        c.ours = format!("HiREPS {}, EM {}, non-EM {}", show(ih), show(ie), show(i_n));
        let later = |a: Option<usize>| match (a, i_n) {
            (Some(a), Some(n)) => a < n,
            (Some(_), None) => true,
            _ => false,
        };
        c.verdict = Verdict::of(&[later(ih).into(), later(ie).into()]);
    }
    claims.push(c);

    let mut c = claim("5.2", "“After less than ten iterations many of the options [of HiREPS] have zero probability”; “generally all options except one have zero probability.”", "HiREPS K=10: mean active options at iteration 10 ≤ 5, and at the end ≤ 1.5");
    if let Some(h) = g("hireps", 10) {
        let (a10, aend) = (ms(&at(h, Some(10), active)), ms(&at(h, None, active)));
        c.ours = format!("iteration 10: {}; final: {}", pm(a10), pm(aend));
        c.verdict = if a10.mean.is_nan() {
            Verdict::NotRun
        } else {
            Verdict::of(&[(a10.mean <= 5.0).into(), (aend.mean <= 1.5).into()])
        };
    }
    claims.push(c);

    let mut c = claim("5.6", "Without the highest mode “the best option of our new approach in both variants always converged to the maximum, whereas the best option of HiREPS does not”.", "K=10, final: both LHiREPS ≥ 0.95 in mean and every trial ≥ 0.9; HiREPS mean below both");
    if let (Some(h), Some(e), Some(n)) = (g("hireps", 10), g("lhireps-em", 10), g("lhireps", 10)) {
        let [vh, ve, vn] = [h, e, n].map(|x| at(x, None, without1));
        let (sh, se, sn) = (ms(&vh), ms(&ve), ms(&vn));
        let all = |v: &[f64]| v.iter().all(|x| *x >= 0.9);
        c.ours = format!(
            "HiREPS {}; EM {} (min {:.3}); non-EM {} (min {:.3})",
            pm(sh),
            pm(se),
            min(&ve),
            pm(sn),
            min(&vn)
        );
        c.verdict = Verdict::of(&[
            (se.mean >= 0.95 && all(&ve)).into(),
            (sn.mean >= 0.95 && all(&vn)).into(),
            Check::all(&[above(se, sh, 0.0), above(sn, sh, 0.0)]),
        ]);
    }
    claims.push(c);

    let mut c = claim("5.8", "Without the two highest modes “both LHiREPS variants find the third-best mode often but not always … HiREPS never finds the third-best mode”.", "K=10, final reward ≥ 0.9 counts as found: LHiREPS in ≥ 50% and < 100% of trials, HiREPS in none");
    if let (Some(h), Some(e), Some(n)) = (g("hireps", 10), g("lhireps-em", 10), g("lhireps", 10)) {
        let values = [h, e, n].map(|x| at(x, None, without2));
        let [fh, fe, fnn] = values.each_ref().map(|v| found(v));
        c.ours = format!(
            "found in: HiREPS {:.0}%, EM {:.0}%, non-EM {:.0}% of trials",
            100.0 * fh,
            100.0 * fe,
            100.0 * fnn
        );
        let often = |f: f64| Check::from((0.5..1.0).contains(&f));
        // "Often but not always" is a frequency over trials.
        let spread = enough_for_spread(&values.each_ref().map(|v| ms(v)));
        c.verdict = Verdict::of(&[
            spread.unwrap_or_else(|| often(fe)),
            spread.unwrap_or_else(|| often(fnn)),
            (fh == 0.0).into(),
        ]);
    }
    claims.push(c);

    let mut c = claim(
        "5.8",
        "“On average the non-EM variant is slightly more diverse than the EM variant.”",
        "K=10, final reward without the two highest modes: non-EM mean > EM mean + 0.005",
    );
    if let (Some(e), Some(n)) = (g("lhireps-em", 10), g("lhireps", 10)) {
        let (se, sn) = (ms(&at(e, None, without2)), ms(&at(n, None, without2)));
        c.ours = format!("EM {}, non-EM {}", pm(se), pm(sn));
        c.verdict = Verdict::of(&[above(sn, se, 0.005)]);
    }
    claims.push(c);

    let mut c = claim("5.10", "“The diversity of the EM variant rises fast, but always decreases again between the 10th and 20th iteration.”", "EM, each K: the mean diversity curve peaks before iteration 20 and ends below its peak");
    let mut checks = Vec::new();
    for k in [5, 10, 20] {
        if let Some(e) = g("lhireps-em", k) {
            let m = curve(&e.rows, diversity).0;
            if let Some((peak_it, peak)) = argmax(&m) {
                let last = m.last().copied().unwrap_or(f64::NAN);
                let _ = write!(
                    c.ours,
                    "K={k}: peak {peak:.3} at {peak_it}, final {last:.3}; "
                );
                checks.push((peak_it < 20 && last < peak - 0.005).into());
            }
        }
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);

    let mut c = claim("5.9", "“The non-EM variant does not decrease again generally and also finds more modes on average [than EM].”", "each K: non-EM final diversity ≥ 0.95 × its peak, and > EM final diversity");
    let mut checks = Vec::new();
    for k in [5, 10, 20] {
        if let (Some(e), Some(n)) = (g("lhireps-em", k), g("lhireps", k)) {
            let m = curve(&n.rows, diversity).0;
            let peak = argmax(&m).map_or(f64::NAN, |p| p.1);
            let (fe, fnn) = (ms(&at(e, None, diversity)), ms(&at(n, None, diversity)));
            let _ = write!(
                c.ours,
                "K={k}: non-EM {} (peak {peak:.3}), EM {}; ",
                pm(fnn),
                pm(fe)
            );
            checks.push(Check::all(&[
                (fnn.mean >= 0.95 * peak).into(),
                above(fnn, fe, 0.0),
            ]));
        }
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);

    let mut c = claim("5.9/5.10", "“For 10 options … the non-EM variant reaches up to 85% and the EM variant only reaches a bit above 75%.”", "K=10, peak of the mean diversity curve within ±0.05 of 0.85 (non-EM) and 0.77 (EM)");
    if let (Some(e), Some(n)) = (g("lhireps-em", 10), g("lhireps", 10)) {
        let pe = argmax(&curve(&e.rows, diversity).0).map_or(f64::NAN, |p| p.1);
        let pn = argmax(&curve(&n.rows, diversity).0).map_or(f64::NAN, |p| p.1);
        c.ours = format!("non-EM peak {pn:.3}, EM peak {pe:.3}");
        c.verdict = Verdict::of(&[
            ((pn - 0.85).abs() <= 0.05).into(),
            ((pe - 0.77).abs() <= 0.05).into(),
        ]);
    }
    claims.push(c);

    let mut c = claim(
        "5.9",
        "HiREPS with 20 options were “the most diverse HiREPS trials”.",
        "final HiREPS diversity: K=20 above K=5 and above K=10 (a tie is no support)",
    );
    let d: Vec<(usize, Stat)> = [5, 10, 20]
        .iter()
        .filter_map(|k| g("hireps", *k).map(|h| (*k, ms(&at(h, None, diversity)))))
        .collect();
    if d.len() == 3 {
        c.ours = d
            .iter()
            .map(|(k, s)| format!("K={k}: {}", pm(*s)))
            .collect::<Vec<_>>()
            .join("; ");
        c.verdict = Verdict::of(&[Check::all(&[
            above(d[2].1, d[0].1, 0.0),
            above(d[2].1, d[1].1, 0.0),
        ])]);
    }
    claims.push(c);
    claims
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NAN, f64::min)
}

fn found(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().filter(|x| **x >= 0.9).count() as f64 / v.len() as f64
}

fn argmax(v: &[f64]) -> Option<(usize, f64)> {
    v.iter()
        .copied()
        .enumerate()
        .filter(|(_, x)| x.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// The reaching claims (thesis §5.2).
#[must_use]
pub fn reach_claims(cells: &[CellData]) -> Vec<Claim> {
    let r = |a: &str, k: usize| find(cells, "reach", a, k);
    let fin = |c: &CellData| ms(&at(c, None, best));
    let mut claims = Vec::new();

    let mut c = claim("5.13", "“The difference between our EM and our non-EM variant is very small … for two options the EM variant is slightly better, but for five and ten options the non-EM variant is slightly better.”", "final best-option reward: EM > non-EM for K=2, non-EM > EM for K=5, 10");
    let mut checks = Vec::new();
    for k in [2, 5, 10] {
        if let (Some(e), Some(n)) = (r("lhireps-em", k), r("lhireps", k)) {
            let (se, sn) = (fin(e), fin(n));
            let _ = write!(c.ours, "K={k}: EM {}, non-EM {}; ", pm(se), pm(sn));
            checks.push(if k == 2 {
                above(se, sn, 0.0)
            } else {
                above(sn, se, 0.0)
            });
        }
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);

    let mut c = claim(
        "5.13",
        "“For 10 options HiREPS is slightly better than our two variants.”",
        "K=10 final best-option reward: HiREPS > EM and > non-EM",
    );
    if let (Some(h), Some(e), Some(n)) = (r("hireps", 10), r("lhireps-em", 10), r("lhireps", 10)) {
        let (sh, se, sn) = (fin(h), fin(e), fin(n));
        c.ours = format!("HiREPS {}, EM {}, non-EM {}", pm(sh), pm(se), pm(sn));
        c.verdict = Verdict::of(&[above(sh, se, 0.0), above(sh, sn, 0.0)]);
    }
    claims.push(c);

    let mut c = claim(
        "5.13",
        "“Using more options improves the learning speed of our algorithm.”",
        "non-EM: mean best-option reward averaged over all iterations increases with K",
    );
    let speed: Vec<(usize, f64)> = [2, 5, 10]
        .iter()
        .filter_map(|k| r("lhireps", *k).map(|n| (*k, mean_of(&curve(&n.rows, best).0))))
        .collect();
    if speed.len() == 3 {
        c.ours = speed
            .iter()
            .map(|(k, v)| format!("K={k}: {v:.0}"))
            .collect::<Vec<_>>()
            .join("; ");
        // Averages of mean curves have no per-trial spread here: only a tie is within noise.
        let stat = |v: f64| Stat {
            mean: v,
            std: 0.0,
            n: 0,
        };
        c.verdict = Verdict::of(&[
            above(stat(speed[1].1), stat(speed[0].1), 0.0),
            above(stat(speed[2].1), stat(speed[1].1), 0.0),
        ]);
    }
    claims.push(c);

    let loo = |a: &str, k: usize| r(a, k).and_then(|c| final_stat(c, "leave_one_out_diversity"));
    let mut c = claim("5.14", "“HiREPS does not benefit from using more options … our EM and non-EM improve in diversity the more options are used. For 5 and 10 options our variants are better than HiREPS.”", "leave-one-out diversity: HiREPS K=10 ≤ K=2 + its std; EM and non-EM increase with K; both above HiREPS for K=5, 10");
    let mut checks = Vec::new();
    for a in ALGOS {
        let v: Vec<Option<Stat>> = [2, 5, 10].iter().map(|k| loo(a, *k)).collect();
        if let [Some(v2), Some(v5), Some(v10)] = v[..] {
            let _ = write!(
                c.ours,
                "{}: {} / {} / {}; ",
                algo_name(a),
                pm(v2),
                pm(v5),
                pm(v10)
            );
            checks.push(if a == "hireps" {
                // "Does not benefit": within one std of K=2, a criterion on the spread.
                enough_for_spread(&[v2, v10])
                    .unwrap_or_else(|| (v10.mean <= v2.mean + v2.std).into())
            } else {
                Check::all(&[above(v5, v2, 0.0), above(v10, v5, 0.0)])
            });
        }
    }
    for k in [5, 10] {
        if let (Some(h), Some(e), Some(n)) =
            (loo("hireps", k), loo("lhireps-em", k), loo("lhireps", k))
        {
            checks.push(Check::all(&[above(e, h, 0.0), above(n, h, 0.0)]));
        }
    }
    if !checks.is_empty() {
        c.ours.push_str("(K = 2 / 5 / 10)");
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);

    let mut c = claim(
        "5.14",
        "“The non-EM variant has much higher standard deviation than the EM variant.”",
        "leave-one-out diversity std: non-EM > EM for K=5 and 10",
    );
    let mut checks = Vec::new();
    for k in [5, 10] {
        if let (Some(e), Some(n)) = (loo("lhireps-em", k), loo("lhireps", k)) {
            let _ = write!(c.ours, "K={k}: std EM {:.0}, non-EM {:.0}; ", e.std, n.std);
            checks.push(enough_for_spread(&[e, n]).unwrap_or_else(|| {
                let std = |s: Stat| Stat {
                    mean: s.std,
                    std: 0.0,
                    n: 0,
                };
                above(std(n), std(e), 0.0)
            }));
        }
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);

    let mut c = claim(
        "5.15",
        "For HiREPS on the reaching task “most options end with zero probability”.",
        "HiREPS final active options < K/2 for K=5 and 10",
    );
    let mut checks = Vec::new();
    for k in [2, 5, 10] {
        if let Some(h) = r("hireps", k) {
            let s = ms(&at(h, None, active));
            let _ = write!(c.ours, "K={k}: {}; ", pm(s));
            if k > 2 {
                checks.push((s.mean < k as f64 / 2.0).into());
            }
        }
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);

    let mut c = claim("5.16", "K=2: “In the beginning both options can use effectively 1000 samples, but after 50 iterations option 1 has only about 700 effective samples and option 2 has only about 300.”", "non-EM K=2, N samples per update (new + reused; thesis 1000): summed effective samples = 2N at iteration 0 and ≤ 1.3 N at iteration 50");
    if let Some(n) = r("lhireps", 2) {
        let (s0, s50) = (
            ms(&at(n, Some(0), effective)),
            ms(&at(n, Some(50), effective)),
        );
        let n_samples = samples_per_update(n);
        c.ours = format!(
            "N = {n_samples:.0}; sum at 0: {}; at 50: {}",
            pm(s0),
            pm(s50)
        );
        c.verdict = if s50.mean.is_nan() {
            Verdict::NotRun
        } else {
            Verdict::of(&[
                (s0.mean >= 2.0 * n_samples - 1.0).into(),
                (s50.mean <= 1.3 * n_samples).into(),
            ])
        };
    }
    claims.push(c);

    let mut c = claim(
        "5.17",
        "“For all algorithms the sum is below 2000 at the 40th iteration.”",
        "summed effective samples at iteration 40 < 2N for every learner and K (N samples per update, new + reused; thesis 1000)",
    );
    let mut checks = Vec::new();
    for a in ALGOS {
        for k in [2, 5, 10] {
            if let Some(x) = r(a, k) {
                let s = ms(&at(x, Some(40), effective));
                if s.mean.is_finite() {
                    let n_samples = samples_per_update(x);
                    let _ = write!(
                        c.ours,
                        "{} K={k}: {} (2N = {:.0}); ",
                        algo_name(a),
                        pm(s),
                        2.0 * n_samples
                    );
                    checks.push((s.mean < 2.0 * n_samples).into());
                }
            }
        }
    }
    c.verdict = Verdict::of(&checks);
    claims.push(c);
    claims
}

/// Samples an update weighs: the new ones plus the reused previous ones (thesis 500 + 500). The
/// thesis's effective-sample counts are for 1000; a reduced run's criteria scale with it.
fn samples_per_update(c: &CellData) -> f64 {
    (c.config.samples * if c.config.reuse_previous { 2 } else { 1 }) as f64
}

fn mean_of(v: &[f64]) -> f64 {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    ms(&f).mean
}
