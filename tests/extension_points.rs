//! The run loop is open: a learner, a task (with its own metrics) and a featurisation of the
//! contexts defined outside the crate run through it with everything the built-ins get
//! (results directory, resume, refusal of changed settings, determinism).

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use versatile::experiment::{run_experiment, run_trial, NoObserver, Output, RunConfig};
use versatile::learner::{
    Batch, HiReps, HiRepsConfig, LHiReps, LHiRepsConfig, Learner, Reps, RepsConfig, RunShape,
    Update, UpdateReport,
};
use versatile::policy::{LinearGaussian, MixedOptions};
use versatile::task::{GaussianTask, GaussianTaskConfig, Task};
use versatile::{Error, Result};

/// A tiny cross-entropy-style learner of a one-option policy: the new option is the mean and
/// covariance of the best `elite_fraction` of the batch's actions (no contexts), widened by
/// `widen` so that it does not collapse at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EliteMean {
    elite_fraction: f64,
    widen: f64,
}

impl Learner for EliteMean {
    fn name(&self) -> &'static str {
        "elite-mean"
    }

    fn check(&self, shape: &RunShape) -> Result<()> {
        if !(self.elite_fraction > 0.0 && self.elite_fraction <= 1.0) {
            return Err(Error::invalid(
                "elite_fraction",
                self.elite_fraction,
                "must be in (0, 1]",
            ));
        }
        if shape.options != 1 {
            return Err(Error::invalid(
                "options",
                shape.options,
                "elite-mean learns one option",
            ));
        }
        Ok(())
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        let mut order: Vec<usize> = (0..batch.len()).collect();
        order.sort_by(|a, b| batch.rewards[*b].total_cmp(&batch.rewards[*a]));
        let elite = ((batch.len() as f64 * self.elite_fraction).ceil() as usize).max(2);
        let rows: Vec<_> = order[..elite]
            .iter()
            .map(|i| batch.actions.row(*i))
            .collect();
        let d = batch.actions.ncols();
        let mean = rows
            .iter()
            .fold(DVector::zeros(d), |m, r| m + r.transpose())
            / elite as f64;
        let mut covariance = rows.iter().fold(DMatrix::zeros(d, d), |c, r| {
            let x = r.transpose() - &mean;
            c + &x * x.transpose()
        }) / elite as f64;
        covariance *= self.widen;
        covariance += DMatrix::identity(d, d) * 1e-9;
        let old = &policy.options()[0];
        let mut new = policy.clone();
        new.set_option(
            0,
            LinearGaussian::new(mean, old.gain().clone(), covariance)?,
        )?;
        Ok(Update {
            policy: new,
            report: UpdateReport::default(),
        })
    }
}

fn gaussian() -> (GaussianTask, serde_json::Value) {
    let config = GaussianTaskConfig::default();
    let json = serde_json::to_value(&config).unwrap();
    (GaussianTask::new(config).unwrap(), json)
}

fn elite_config(elite_fraction: f64) -> RunConfig<EliteMean> {
    RunConfig {
        options: 1,
        trials: 3,
        iterations: 6,
        samples: 80,
        ..RunConfig::default()
    }
    .with_learner(EliteMean {
        elite_fraction,
        widen: 1.5,
    })
}

fn output(dir: &std::path::Path, resume: bool) -> Output {
    Output {
        dir: Some(dir.to_path_buf()),
        resume,
        ..Output::default()
    }
}

fn read(path: std::path::PathBuf) -> Vec<u8> {
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn a_user_learner_gets_persistence_resume_refusal_and_determinism() {
    let (task, json) = gaussian();
    let config = elite_config(0.2);
    let dir = tempfile::tempdir().unwrap();
    let first = run_experiment(
        &task,
        &json,
        &config,
        &output(dir.path(), false),
        &NoObserver,
    )
    .expect("a user learner runs");
    assert_eq!(first.resumed_trials, 0);
    // It learns something: the best option's reward rises from the initial policy's.
    let t0 = &first.trials[0].rows;
    assert!(
        t0.last().unwrap().mean_reward > t0[0].mean_reward,
        "{} → {}",
        t0[0].mean_reward,
        t0.last().unwrap().mean_reward
    );
    let run_json: serde_json::Value =
        serde_json::from_slice(&read(dir.path().join("run.json"))).unwrap();
    assert_eq!(
        run_json["config"]["algorithm"],
        serde_json::json!({"elite_fraction": 0.2, "widen": 1.5})
    );
    let metrics = read(dir.path().join("metrics.csv"));
    let text = String::from_utf8_lossy(&metrics);
    assert!(
        text.lines()
            .nth(1)
            .unwrap()
            .starts_with("elite-mean,1,0,0,"),
        "{text}"
    );
    assert_eq!(first.summary.algo, "elite-mean");

    // Resume reuses every trial, bit for bit.
    let again = run_experiment(
        &task,
        &json,
        &config,
        &output(dir.path(), true),
        &NoObserver,
    )
    .expect("resume");
    assert_eq!(again.resumed_trials, config.trials);
    assert_eq!(read(dir.path().join("metrics.csv")), metrics);
    for (a, b) in first.trials.iter().zip(&again.trials) {
        // Debug prints every f64 exactly (and NaN as NaN, which `==` would not accept).
        assert_eq!(format!("{:?}", a.rows), format!("{:?}", b.rows));
        assert_eq!(
            serde_json::to_string(&a.policy).unwrap(),
            serde_json::to_string(&b.policy).unwrap()
        );
    }

    // Same seed, another directory: the same bits.
    let other = tempfile::tempdir().unwrap();
    run_experiment(
        &task,
        &json,
        &config,
        &output(other.path(), false),
        &NoObserver,
    )
    .unwrap();
    assert_eq!(read(other.path().join("metrics.csv")), metrics);
    assert_eq!(
        read(other.path().join("policies.json")),
        read(dir.path().join("policies.json"))
    );

    // One of its settings changed: the directory is refused, naming the setting.
    let before = read(dir.path().join("metrics.csv"));
    for resume in [true, false] {
        let err = run_experiment(
            &task,
            &json,
            &elite_config(0.3),
            &output(dir.path(), resume),
            &NoObserver,
        )
        .unwrap_err();
        match &err {
            Error::ResultsMismatch {
                setting, old, new, ..
            } => {
                assert_eq!(setting, "config.algorithm.elite_fraction", "{err}");
                assert_eq!((old.as_str(), new.as_str()), ("0.2", "0.3"), "{err}");
            }
            other => panic!("expected ResultsMismatch, got {other}"),
        }
    }
    assert_eq!(read(dir.path().join("metrics.csv")), before);
}

#[test]
fn a_user_learner_refuses_its_own_bad_settings_before_anything_is_written() {
    let (task, json) = gaussian();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let err = run_experiment(
        &task,
        &json,
        &elite_config(0.0),
        &output(&out, false),
        &NoObserver,
    )
    .unwrap_err();
    assert!(
        matches!(&err, Error::InvalidParameter { name, .. } if *name == "elite_fraction"),
        "{err}"
    );
    assert!(!out.exists(), "nothing may be written for a refused run");
    let err = run_trial(&task, &elite_config(1.5), 0, &NoObserver).unwrap_err();
    assert!(
        matches!(&err, Error::InvalidParameter { name, .. } if *name == "elite_fraction"),
        "{err}"
    );
}

#[test]
fn the_loop_refuses_a_trial_of_nothing_for_any_learner() {
    let (task, _) = gaussian();
    for (config, name) in [
        (
            RunConfig {
                iterations: 0,
                ..elite_config(0.2)
            },
            "iterations",
        ),
        (
            RunConfig {
                samples: 1,
                ..elite_config(0.2)
            },
            "samples",
        ),
        (
            RunConfig {
                options: 0,
                ..elite_config(0.2)
            },
            "options",
        ),
    ] {
        let err = run_trial(&task, &config, 0, &NoObserver).unwrap_err();
        assert!(
            matches!(&err, Error::InvalidParameter { name: n, .. } if *n == name),
            "{name}: {err}"
        );
    }
}

/// A batch of 40 samples from the Gaussian Task's initial policy with `k` options.
fn gaussian_batch(k: usize) -> (MixedOptions, Batch) {
    let (task, _) = gaussian();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let policy = task.initial_policy(k, &mut rng).unwrap();
    let n = 40;
    let mut batch = Batch {
        contexts: DMatrix::zeros(n, 0),
        actions: DMatrix::zeros(n, 1),
        ..Batch::default()
    };
    for i in 0..n {
        let (o, a) = policy.sample(&[], &mut rng);
        let s = DVector::zeros(0);
        batch.actions[(i, 0)] = a[0];
        batch
            .rewards
            .push(task.evaluate(&mut (), &s, &a).unwrap().reward);
        batch.options.push(o);
    }
    (policy, batch)
}

fn assert_names(result: Result<Update>, name: &str) {
    match result {
        Err(Error::InvalidParameter { name: n, .. }) if n == name => {}
        Err(other) => panic!("{name}: expected InvalidParameter, got {other}"),
        Ok(_) => panic!("{name}: an invalid setting reached an update"),
    }
}

#[test]
fn an_invalid_config_cannot_reach_an_update_through_a_learners_constructor() {
    let (policy, batch) = gaussian_batch(3);
    let lhireps = |c: LHiRepsConfig| LHiReps::new(c).update(&policy, &batch);
    assert_names(
        lhireps(LHiRepsConfig {
            option_epsilon: -0.5,
            ..LHiRepsConfig::default()
        }),
        "option_epsilon",
    );
    assert_names(
        lhireps(LHiRepsConfig {
            gating_epsilon: f64::NAN,
            ..LHiRepsConfig::default()
        }),
        "gating_epsilon",
    );
    assert_names(
        lhireps(LHiRepsConfig {
            non_em_tolerance: 0.0,
            ..LHiRepsConfig::default()
        }),
        "non_em_tolerance",
    );
    assert_names(
        HiReps::new(HiRepsConfig {
            epsilon: -1.0,
            ..HiRepsConfig::default()
        })
        .update(&policy, &batch),
        "epsilon",
    );
    let (one, batch) = gaussian_batch(1);
    assert_names(
        Reps::new(RepsConfig {
            baseline_ridge: -1.0,
            ..RepsConfig::default()
        })
        .update(&one, &batch),
        "baseline_ridge",
    );
}

/// A 1-D task of our own: reward −(a − 2)², no context, and a metric of its own, the mean of
/// the first option (plus one that is an index, to show it is written as a number too).
struct TargetTask;

impl Task for TargetTask {
    type Worker = ();

    fn name(&self) -> &'static str {
        "target"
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
    fn sample_context<R: rand::Rng + ?Sized>(&self, _rng: &mut R) -> DVector<f64> {
        DVector::zeros(0)
    }
    fn evaluate(
        &self,
        _worker: &mut (),
        _context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<versatile::task::Evaluation> {
        Ok(versatile::task::Evaluation::from_terms(vec![
            versatile::task::RewardTerm {
                name: "distance",
                value: -(action[0] - 2.0).powi(2),
            },
        ]))
    }
    fn initial_policy<R: rand::Rng + ?Sized>(
        &self,
        options: usize,
        _rng: &mut R,
    ) -> Result<MixedOptions> {
        let opts = (0..options)
            .map(|o| LinearGaussian::isotropic(DVector::from_element(1, o as f64), 1.0, 0))
            .collect::<Result<Vec<_>>>()?;
        MixedOptions::new(
            versatile::policy::Features::None,
            versatile::policy::Features::Bias,
            opts,
            0,
        )
    }
    fn policy_metrics(&self, policy: &MixedOptions, live: &[bool]) -> Vec<versatile::task::Metric> {
        vec![
            versatile::task::Metric::new("my_metric", policy.options()[0].bias()[0]),
            versatile::task::Metric::index("live_count", live.iter().filter(|l| **l).count()),
        ]
    }
}

#[test]
fn a_user_tasks_metrics_are_columns_of_metrics_csv_with_their_values() {
    let config = RunConfig {
        options: 2,
        trials: 2,
        iterations: 4,
        samples: 50,
        ..RunConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let result = run_experiment(
        &TargetTask,
        &serde_json::json!({}),
        &config,
        &output(dir.path(), false),
        &NoObserver,
    )
    .unwrap();
    let path = dir.path().join("metrics.csv");
    let text = String::from_utf8(read(path.clone())).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    assert_eq!(
        header[header.len() - 2..],
        ["my_metric", "live_count"],
        "{text}"
    );
    let mut csv = csv::Reader::from_path(&path).unwrap();
    let column = csv
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "my_metric")
        .unwrap();
    let written: Vec<f64> = csv
        .records()
        .map(|r| r.unwrap()[column].parse().unwrap())
        .collect();
    // Iteration i's value is the first option's mean before update i: the initial policy's,
    // then each update's.
    let mut expected = Vec::new();
    for t in &result.trials {
        for r in &t.rows {
            expected.push(r.task_metric("my_metric").unwrap());
        }
        assert_eq!(t.rows[0].task_metric("my_metric"), Some(0.0));
        assert_eq!(t.rows[0].task_metric("live_count"), Some(2.0));
    }
    assert_eq!(written.len(), config.trials * config.iterations);
    assert_eq!(written, expected);
    assert!(written.iter().any(|v| *v != 0.0), "the option never moved");
    // The trial files keep them too, and a resumed run reads them back.
    let trial = String::from_utf8(read(dir.path().join("trials/trial-001.metrics.csv"))).unwrap();
    assert!(trial
        .lines()
        .next()
        .unwrap()
        .ends_with(",my_metric,live_count"));
    let again = run_experiment(
        &TargetTask,
        &serde_json::json!({}),
        &config,
        &output(dir.path(), true),
        &NoObserver,
    )
    .unwrap();
    assert_eq!(again.resumed_trials, config.trials);
    assert_eq!(
        format!("{:?}", again.trials[1].rows),
        format!("{:?}", result.trials[1].rows)
    );
    assert_eq!(read(path), text.into_bytes());
}

/// Contexts s ~ U(−1, 1), reward −(a − |s|)²: the best action is |s|, which no policy linear
/// in s can follow (its best linear fit is the constant ½, a loss of Var|s| = 1/12). With
/// `fold` the task gives the policy |s| instead of s ([`Task::policy_context`]).
struct FoldTask {
    fold: bool,
}

impl Task for FoldTask {
    type Worker = ();

    fn name(&self) -> &'static str {
        "fold"
    }
    fn context_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn worker(&self) -> Result<()> {
        Ok(())
    }
    fn sample_context<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        DVector::from_element(1, rand::RngExt::random_range(rng, -1.0..1.0))
    }
    fn evaluate(
        &self,
        _worker: &mut (),
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<versatile::task::Evaluation> {
        assert!(context[0] >= -1.0 && context[0] < 1.0, "the raw context");
        Ok(versatile::task::Evaluation::from_terms(vec![
            versatile::task::RewardTerm {
                name: "distance",
                value: -(action[0] - context[0].abs()).powi(2),
            },
        ]))
    }
    fn policy_context(&self, context: &DVector<f64>) -> DVector<f64> {
        if self.fold {
            context.map(f64::abs)
        } else {
            context.clone()
        }
    }
    fn initial_policy<R: rand::Rng + ?Sized>(
        &self,
        options: usize,
        _rng: &mut R,
    ) -> Result<MixedOptions> {
        let opts = (0..options)
            .map(|_| LinearGaussian::isotropic(DVector::from_element(1, 0.0), 0.25, 1))
            .collect::<Result<Vec<_>>>()?;
        MixedOptions::new(
            versatile::policy::Features::Linear,
            versatile::policy::Features::Bias,
            opts,
            1,
        )
    }
}

/// The final mean reward of one REPS trial on the task, and the trained option's gain.
fn fold_run(fold: bool) -> (f64, f64) {
    let config = RunConfig {
        algorithm: versatile::learner::Algorithm::from_label("reps").unwrap(),
        options: 1,
        trials: 1,
        iterations: 25,
        samples: 200,
        seed: 7,
        ..RunConfig::default()
    };
    let result = run_trial(&FoldTask { fold }, &config, 0, &NoObserver).unwrap();
    let last = result.rows.last().unwrap().mean_reward;
    (last, result.policy.options()[0].gain()[(0, 0)])
}

#[test]
fn a_tasks_featuriser_lets_a_linear_policy_learn_a_nonlinear_reward() {
    let (with, gain_with) = fold_run(true);
    let (without, _) = fold_run(false);
    eprintln!("final mean reward: with |s| {with:.4} (gain {gain_with:.3}), with s {without:.4}");
    // Without the featuriser the loss stays above Var|s| = 1/12 ≈ 0.083; with it, only the
    // exploration noise is left.
    assert!(without < -0.083, "with s: {without}");
    // Seed 7 measured: −0.0000 with |s|, −0.127 with s.
    assert!(with > -0.01, "with |s|: {with}");
    // The policy learnt a ≈ |s|: a gain near 1 on |s|.
    assert!((gain_with - 1.0).abs() < 0.3, "gain {gain_with}");
}

/// Records what the loop tells an observer about the run's size.
#[derive(Default)]
struct Sizes {
    started: std::sync::Mutex<Vec<(usize, String)>>,
    iterations: std::sync::atomic::AtomicUsize,
    finished: std::sync::atomic::AtomicUsize,
}

impl versatile::experiment::Observer for Sizes {
    fn run_started(&self, total: usize, label: &str) {
        self.started
            .lock()
            .unwrap()
            .push((total, label.to_string()));
    }
    fn iteration(&self, _row: &versatile::experiment::MetricsRow) {
        self.iterations
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
    fn run_finished(&self) {
        self.finished
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
}

#[test]
fn progress_is_an_observer_that_composes_and_counts_resumed_trials() {
    use versatile::experiment::Observers;
    use versatile_app::progress::ProgressBarObserver;
    let (task, json) = gaussian();
    let config = elite_config(0.2);
    let total = (config.trials * config.iterations) as u64;
    let dir = tempfile::tempdir().unwrap();
    let (bar, sizes) = (ProgressBarObserver::new(), Sizes::default());
    run_experiment(
        &task,
        &json,
        &config,
        &output(dir.path(), false),
        &Observers(&[&bar, &sizes]),
    )
    .unwrap();
    assert_eq!(
        *sizes.started.lock().unwrap(),
        [(
            config.trials * config.iterations,
            "gaussian elite-mean K=1".to_string()
        )]
    );
    assert_eq!(
        sizes.iterations.load(std::sync::atomic::Ordering::Relaxed) as u64,
        total
    );
    assert_eq!(sizes.finished.load(std::sync::atomic::Ordering::Relaxed), 1);
    assert_eq!((bar.position(), bar.length()), (total, Some(total)));
    // On resume no iteration runs, yet the bar reaches the end.
    let resumed = ProgressBarObserver::new();
    run_experiment(&task, &json, &config, &output(dir.path(), true), &resumed).unwrap();
    assert_eq!((resumed.position(), resumed.length()), (total, Some(total)));
}
