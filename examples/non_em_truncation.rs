//! Does a truncated non-EM procedure reproduce the thesis's "non-EM is a lot slower [than EM]
//! and more diverse" (figs. 5.4, 5.9)? Runs the Gaussian Task (K = 10, default initial options,
//! 70 iterations, seed 1) with EM, the exact non-EM step, our default non-EM and its truncations
//! (1–3 alternations, ζ without the line search, ζ frozen at 0), and prints a markdown table:
//! final and peak diversity, the batch's mean reward at iterations 5, 10 and the last, and how
//! many trials end more diverse than EM on the same seed.
//!
//! `cargo run --release --example non_em_truncation -- [TRIALS]` (default 20; docs/non-em.md).

use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::{Algorithm, LHiRepsConfig, LHiRepsVariant, ZetaStep};
use versatile::math::mean_std;
use versatile::task::{GaussianTask, GaussianTaskConfig};

fn settings() -> Vec<(&'static str, LHiRepsConfig)> {
    let base = LHiRepsConfig::default();
    let non_em = |iterations: usize, zeta: ZetaStep| LHiRepsConfig {
        non_em_iterations: iterations,
        non_em_zeta: zeta,
        ..base
    };
    vec![
        (
            "EM",
            LHiRepsConfig {
                variant: LHiRepsVariant::Em,
                ..base
            },
        ),
        (
            "exact non-EM",
            LHiRepsConfig {
                variant: LHiRepsVariant::NonEmExact,
                ..base
            },
        ),
        ("non-EM (default: line search, ≤ 10)", base),
        (
            "line search, 1 alternation",
            non_em(1, ZetaStep::LineSearch),
        ),
        (
            "line search, 2 alternations",
            non_em(2, ZetaStep::LineSearch),
        ),
        (
            "line search, 3 alternations",
            non_em(3, ZetaStep::LineSearch),
        ),
        ("ζ full step (t = 1), ≤ 10", non_em(10, ZetaStep::Full)),
        ("ζ frozen at 0, 1 alternation", non_em(1, ZetaStep::Frozen)),
        ("ζ frozen at 0, 3 alternations", non_em(3, ZetaStep::Frozen)),
    ]
}

fn main() -> versatile::Result<()> {
    let trials = std::env::args()
        .nth(1)
        .map_or(Ok(20), |t| t.parse::<usize>())
        .map_err(|e| versatile::Error::invalid("TRIALS", e, "a number of trials"))?;
    let task_config = GaussianTaskConfig::default();
    let task = GaussianTask::new(task_config.clone())?;
    let json = serde_json::to_value(&task_config).map_err(|e| versatile::Error::Serialization {
        what: "task configuration".into(),
        reason: e.to_string(),
    })?;
    println!(
        "Gaussian Task, K = 10, {trials} trials, 70 iterations, seed 1, initial std {}\n",
        task_config.initial_std
    );
    println!(
        "| procedure | final diversity | peak diversity (it.) | mean reward it. 5 / 10 / 69 | \
         trials more diverse than EM | wall s |\n|---|---|---|---|---|---|"
    );
    let mut em_final: Vec<f64> = Vec::new();
    for (name, lhireps) in settings() {
        let config = RunConfig {
            algorithm: Algorithm::Lhireps(lhireps),
            options: 10,
            trials,
            iterations: 70,
            samples: 500,
            reuse_previous: true,
            seed: 1,
            strict: false,
        };
        let start = std::time::Instant::now();
        let result = run_experiment(&task, &json, &config, &Output::default(), &NoObserver)?;
        let wall = start.elapsed().as_secs_f64();
        let diversity = |t: &versatile::experiment::TrialResult, it: usize| {
            t.rows[it].task_metric("diversity").unwrap_or(f64::NAN)
        };
        let finals: Vec<f64> = result.trials.iter().map(|t| diversity(t, 69)).collect();
        let curve: Vec<f64> = (0..70)
            .map(|it| {
                mean_std(
                    &result
                        .trials
                        .iter()
                        .map(|t| diversity(t, it))
                        .collect::<Vec<_>>(),
                )
                .0
            })
            .collect();
        let (peak_it, peak) =
            curve
                .iter()
                .copied()
                .enumerate()
                .fold(
                    (0, f64::NEG_INFINITY),
                    |b, (i, v)| if v > b.1 { (i, v) } else { b },
                );
        let reward = |it: usize| {
            mean_std(
                &result
                    .trials
                    .iter()
                    .map(|t| t.rows[it].mean_reward)
                    .collect::<Vec<_>>(),
            )
            .0
        };
        if em_final.is_empty() {
            em_final.clone_from(&finals);
        }
        let wins = finals.iter().zip(&em_final).filter(|(a, b)| a > b).count();
        let (m, s) = mean_std(&finals);
        println!(
            "| {name} | {m:.3} ± {s:.3} | {peak:.3} ({peak_it}) | {:.3} / {:.3} / {:.3} | {wins} of {trials} | {wall:.0} |",
            reward(5),
            reward(10),
            reward(69)
        );
    }
    Ok(())
}
