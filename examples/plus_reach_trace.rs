//! What LHiREPS-plus's birth–death step does on the reaching task (the measurements behind
//! docs/lhireps-plus.md, "Reaching: why"): per trial, how often an option is re-initialised and
//! why, and, for the trained policy, which via-point combination each live option's mean passes
//! at context 0, its via-point reward, its spread, and the floored symmetric KL (per action
//! dimension) to its nearest live neighbour; with `--pairs`, for every pair of live options also
//! the symmetric KL per behaviour coordinate of Gaussian fits of their behaviours (the tips at
//! the via-point steps of `--behaviour-samples` episodes each, covariance floored at
//! `--behaviour-floor` times each coordinate's standard deviation under the initial policy), the
//! test LHiREPS-plus applies when the task gives behaviours.
//!
//! ```text
//! cargo run --release --example plus_reach_trace -- --options 5 --trials 5 --seed 101
//! ```

use clap::Parser;
use nalgebra::{DMatrix, DVector};
use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::Algorithm;
use versatile::policy::{LinearGaussian, MixedOptions};
use versatile::task::{ReachTask, ReachTaskConfig, Task};
use versatile::Result;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
struct Args {
    /// Learner label.
    #[arg(long, default_value = "lhireps-plus")]
    algo: String,
    /// Options K.
    #[arg(long, default_value_t = 5)]
    options: usize,
    /// Trials.
    #[arg(long, default_value_t = 5)]
    trials: usize,
    /// Iterations.
    #[arg(long, default_value_t = 100)]
    iterations: usize,
    /// Master seed.
    #[arg(long, default_value_t = 101)]
    seed: u64,
    /// Also print one line per pair of live options:
    /// `pair,trial,o,j,sKL/d,same p50,same p100,behaviour sKL/d_b`.
    #[arg(long)]
    pairs: bool,
    /// Episodes per option for the behaviour fits of `--pairs`.
    #[arg(long, default_value_t = 100)]
    behaviour_samples: usize,
    /// The behaviour fits' floor, as a fraction of each coordinate's standard deviation: of
    /// `--pairs` (over 1000 episodes of the initial policy) and, with `--algo lhireps-plus`, the
    /// learner's `behaviour_floor` (over the trial's first batch).
    #[arg(long, default_value_t = 0.1)]
    behaviour_floor: f64,
    /// With `--algo lhireps-plus`: the learner's `behaviour_redundancy`.
    #[arg(long, default_value_t = 1.0)]
    behaviour_redundancy: f64,
    /// With `--algo lhireps-plus`: the learner's `behaviour_radius`.
    #[arg(long, default_value_t = 3.0)]
    behaviour_radius: f64,
    /// With `--algo lhireps-plus`: the learner's `dominated_ratio` (0 turns the test off).
    #[arg(long, default_value_t = 5.0)]
    dominated_ratio: f64,
    /// With `--algo lhireps-plus`: the learner's `dominated_updates`.
    #[arg(long, default_value_t = 10)]
    dominated_updates: u32,
    /// With `--algo lhireps-plus`: keep one archived sample per behaviour neighbourhood
    /// (`diverse_archive`).
    #[arg(long)]
    diverse_archive: bool,
    /// The simulator (`analytic` or `rapier`; with `--seed 1` and `--out`, rapier gives
    /// `versatile reach … --backend rapier`'s files for the same learner settings).
    #[arg(long, default_value = "analytic")]
    backend: versatile::robot::Backend,
    /// Also write the run loop's files (metrics, options, per-trial final metrics) here.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

/// The behaviours of `n` episodes of `option` (contexts from the task), one row each.
fn behaviour_rows(
    task: &ReachTask,
    worker: &mut versatile::task::ReachWorker,
    policy: &MixedOptions,
    option: &LinearGaussian,
    n: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<DMatrix<f64>> {
    let mut contexts = Vec::with_capacity(n);
    let mut actions = Vec::with_capacity(n);
    for _ in 0..n {
        let s = task.sample_context(rng);
        actions.push(option.sample(&policy.option_features().of(s.as_slice()), rng));
        contexts.push(s);
    }
    let rows: Vec<Vec<f64>> = task
        .evaluate_batch(worker, &contexts, &actions)
        .into_iter()
        .map(|e| e.map(|e| e.behaviour.unwrap_or_default()))
        .collect::<Result<_>>()?;
    let d = rows.first().map_or(0, Vec::len);
    Ok(DMatrix::from_fn(rows.len(), d, |i, j| rows[i][j]))
}

/// Mean and covariance of the rows of `b`.
fn moments(b: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let d = b.ncols();
    let mean = b.row_mean().transpose();
    let centred = DMatrix::from_fn(b.nrows(), d, |i, j| b[(i, j)] - mean[j]);
    let covariance = centred.transpose() * &centred / b.nrows().max(1) as f64;
    (mean, covariance)
}

/// The symmetric KL of two Gaussians, their covariances floored (eigenvalues of the
/// floor-whitened covariance raised to 1) at the diagonal `floor`, per coordinate.
fn behaviour_kl(
    a: &(DVector<f64>, DMatrix<f64>),
    b: &(DVector<f64>, DMatrix<f64>),
    floor: &DVector<f64>,
) -> f64 {
    let lift = |c: &DMatrix<f64>| {
        let scale = floor.map(f64::sqrt);
        let w = DMatrix::from_fn(c.nrows(), c.ncols(), |i, j| {
            c[(i, j)] / (scale[i] * scale[j])
        });
        let e = w.symmetric_eigen();
        let l = &e.eigenvectors
            * DMatrix::from_diagonal(&e.eigenvalues.map(|v| v.max(1.0)))
            * e.eigenvectors.transpose();
        DMatrix::from_fn(l.nrows(), l.ncols(), |i, j| l[(i, j)] * scale[i] * scale[j])
    };
    let (sa, sb) = (lift(&a.1), lift(&b.1));
    // A coordinate that never varied has a zero floor: no KL to report.
    let (Some(ia), Some(ib)) = (sa.clone().try_inverse(), sb.clone().try_inverse()) else {
        return f64::NAN;
    };
    let d = floor.len() as f64;
    let gap = &a.0 - &b.0;
    let kl = ((&ib * &sa).trace() + (&ia * &sb).trace() - 2.0 * d) / 2.0
        + 0.5 * (gap.transpose() * (&ia + &ib) * &gap)[0];
    kl / d
}

/// Σ floored at σ₀²I: the eigenvalues below σ₀² raised to it.
fn floored(o: &LinearGaussian, variance: f64) -> DMatrix<f64> {
    let e = o.covariance().clone().symmetric_eigen();
    let lifted = DMatrix::from_diagonal(&e.eigenvalues.map(|l| l.max(variance)));
    &e.eigenvectors * lifted * e.eigenvectors.transpose()
}

/// E_s over s ∈ {−0.5, 0, 0.5} of the symmetric KL of the two options' floored Gaussians.
fn symmetric_kl(
    a: &LinearGaussian,
    b: &LinearGaussian,
    variance: f64,
    policy: &MixedOptions,
) -> f64 {
    let (sa, sb) = (floored(a, variance), floored(b, variance));
    let (ia, ib) = (
        sa.clone().try_inverse().expect("floored is invertible"),
        sb.clone().try_inverse().expect("floored is invertible"),
    );
    let d = a.action_dim() as f64;
    let trace = ((&ib * &sa).trace() + (&ia * &sb).trace() - 2.0 * d) / 2.0;
    let contexts = [-0.5, 0.0, 0.5];
    contexts
        .iter()
        .map(|s| {
            let f = policy.option_features().of(&[*s]);
            let gap: DVector<f64> = a.mean(&f) - b.mean(&f);
            trace + 0.5 * ((gap.transpose() * (&ia + &ib) * &gap)[0])
        })
        .sum::<f64>()
        / contexts.len() as f64
}

fn main() -> Result<()> {
    let args = Args::parse();
    let task_config = ReachTaskConfig {
        sim: versatile::robot::SimConfig {
            backend: args.backend,
            ..ReachTaskConfig::default().sim
        },
        ..ReachTaskConfig::default()
    };
    let task = ReachTask::new(task_config.clone())?;
    let json = serde_json::to_value(&task_config).expect("serialisable");
    let mut algorithm = Algorithm::from_label(&args.algo)?;
    if let Algorithm::LhirepsPlus(plus) = &mut algorithm {
        plus.behaviour_floor = args.behaviour_floor;
        plus.behaviour_redundancy = args.behaviour_redundancy;
        plus.behaviour_radius = args.behaviour_radius;
        plus.dominated_ratio = (args.dominated_ratio > 0.0).then_some(args.dominated_ratio);
        plus.dominated_updates = args.dominated_updates;
        plus.diverse_archive = args.diverse_archive;
    }
    let run = RunConfig {
        algorithm,
        options: args.options,
        trials: args.trials,
        iterations: args.iterations,
        samples: 500,
        seed: args.seed,
        ..RunConfig::default()
    };
    let output = Output {
        dir: args.out.clone(),
        ..Output::default()
    };
    let result = run_experiment(&task, &json, &run, &output, &NoObserver)?;
    let variance = task_config.initial_std.powi(2);
    let p50 = &task_config.via_points[0].points;
    let p100 = &task_config.via_points[1].points;
    let nearest = |tip: [f64; 2], points: &[[f64; 2]]| {
        (0..points.len())
            .min_by(|&i, &j| {
                let di = (tip[0] - points[i][0]).powi(2) + (tip[1] - points[i][1]).powi(2);
                let dj = (tip[0] - points[j][0]).powi(2) + (tip[1] - points[j][1]).powi(2);
                di.total_cmp(&dj)
            })
            .unwrap_or(0)
    };
    let mut worker = task.worker()?;
    // The floor: each behaviour coordinate's variance over episodes of an initial policy.
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(args.seed);
    let initial = task.initial_policy(args.options, &mut rng)?;
    let mut pooled: Vec<DMatrix<f64>> = Vec::new();
    for option in initial.options() {
        let n = 1000 / args.options.max(1);
        pooled.push(behaviour_rows(
            &task,
            &mut worker,
            &initial,
            option,
            n,
            &mut rng,
        )?);
    }
    let rows: Vec<_> = pooled.iter().flat_map(|b| b.row_iter()).collect();
    let (_, spread) = moments(&DMatrix::from_rows(&rows));
    let floor = spread.diagonal().map(|v| v * args.behaviour_floor.powi(2));
    let stds: Vec<String> = spread
        .diagonal()
        .iter()
        .map(|v| format!("{:.3}", v.sqrt()))
        .collect();
    println!(
        "behaviour std per coordinate under the initial policy (tip x, y at each via-point step): [{}]",
        stds.join(", ")
    );
    for t in &result.trials {
        let loo = t
            .final_metrics
            .iter()
            .find(|m| m.name == "leave_one_out_diversity")
            .map_or(f64::NAN, |m| m.value);
        let births: Vec<&str> = t
            .warnings
            .iter()
            .filter(|w| w.message.contains("re-initialised"))
            .map(|w| w.message.as_str())
            .collect();
        let count = |what: &str| births.iter().filter(|m| m.contains(what)).count();
        let last_birth = t
            .warnings
            .iter()
            .filter(|w| w.message.contains("re-initialised"))
            .map(|w| w.iteration)
            .max();
        println!(
            "trial {} loo {loo:.1}: {} re-initialisations (redundant {} (by behaviour {}), not live {}, flat {}, dominated {}; from archive {}, uniform {}), last at iteration {:?}",
            t.trial,
            births.len(),
            count("redundant"),
            count("behaviour symmetric"),
            count("not live"),
            count("worst"),
            count("dominated"),
            count("best unexplained"),
            count("uniform draw"),
            last_birth,
        );
        let policy = &t.policy;
        let gating = policy
            .gating()
            .log_probabilities(&policy.gating_features().of(&[0.0]));
        let k = policy.len();
        let mut points = Vec::with_capacity(k);
        let mut fits = Vec::with_capacity(k);
        for (o, option) in policy.options().iter().enumerate() {
            let share = gating[o].exp();
            let mean = option.mean(&policy.option_features().of(&[0.0]));
            let roll = task.rollout(&mut worker, &DVector::from_element(1, 0.0), &mean)?;
            let tip50 = roll.tip[50];
            let tip100 = roll.tip[100];
            let via: f64 = roll
                .evaluation
                .terms
                .iter()
                .filter(|x| x.name.starts_with("via_point"))
                .map(|x| x.value)
                .sum();
            let std = (option.covariance().trace() / option.action_dim() as f64).sqrt();
            let nearest_kl = (0..k)
                .filter(|&j| j != o)
                .map(|j| symmetric_kl(option, &policy.options()[j], variance, policy))
                .fold(f64::INFINITY, f64::min)
                / option.action_dim() as f64;
            let reinit: Vec<usize> = t
                .warnings
                .iter()
                .filter(|w| w.message.starts_with(&format!("option {o} re-initialised")))
                .map(|w| w.iteration)
                .collect();
            points.push((share, nearest(tip50, p50), nearest(tip100, p100)));
            if args.pairs {
                let b = behaviour_rows(
                    &task,
                    &mut worker,
                    policy,
                    option,
                    args.behaviour_samples,
                    &mut rng,
                )?;
                fits.push(moments(&b));
            }
            println!(
                "  o{o}: share {share:.3} p50 #{} p100 #{} via reward {via:.1} rms std {std:.2} nearest floored sKL/d {nearest_kl:.3} re-initialised at {reinit:?}",
                nearest(tip50, p50),
                nearest(tip100, p100),
            );
        }
        for o in 0..k {
            for j in (o + 1)..k {
                let (live_o, live_j) =
                    (points[o].0 >= 0.1 / k as f64, points[j].0 >= 0.1 / k as f64);
                if args.pairs && live_o && live_j {
                    let kl =
                        symmetric_kl(&policy.options()[o], &policy.options()[j], variance, policy)
                            / policy.action_dim() as f64;
                    println!(
                        "pair,{},{o},{j},{kl:.4},{},{},{:.4}",
                        t.trial,
                        points[o].1 == points[j].1,
                        points[o].2 == points[j].2,
                        behaviour_kl(&fits[o], &fits[j], &floor)
                    );
                }
            }
        }
    }
    Ok(())
}
