//! `evaluate_options`: every option of a policy on a task, its mean action and its samples;
//! seeded, the same bits whatever the thread count; bad input as typed errors; the reaching
//! task's success.

use std::sync::Mutex;

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use versatile::experiment::{
    evaluate_options, run_trial, EvalConfig, NoObserver, OptionsReport, RunConfig,
};
use versatile::learner::Algorithm;
use versatile::policy::{Features, LinearGaussian, MixedOptions, SoftmaxGating};
use versatile::robot::{Backend, SimConfig};
use versatile::task::{
    Evaluation, GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig, Task, ViaPoint,
};
use versatile::Error;

fn reach_config() -> ReachTaskConfig {
    ReachTaskConfig {
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    }
}

fn reach() -> ReachTask {
    ReachTask::new(reach_config()).expect("reaching task")
}

fn initial(task: &ReachTask, k: usize) -> MixedOptions {
    task.initial_policy(k, &mut ChaCha8Rng::seed_from_u64(7))
        .unwrap()
}

fn eval(episodes: usize, seed: u64) -> EvalConfig {
    EvalConfig { episodes, seed }
}

#[test]
fn the_same_seed_gives_the_same_bits_whatever_the_thread_count() {
    let task = reach();
    let policy = initial(&task, 3);
    let run = |threads: usize| -> OptionsReport {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| evaluate_options(&task, &policy, &eval(9, 5)).unwrap())
    };
    let one = run(1);
    let three = run(3);
    assert_eq!(one, three);
    assert_eq!(one.options.len(), 3);
    // Another seed draws other episodes.
    let other = evaluate_options(&task, &policy, &eval(9, 6)).unwrap();
    assert_ne!(one.options[0].mean_reward, other.options[0].mean_reward);
}

/// A task that records every episode it runs.
struct Recorder<'a> {
    inner: &'a ReachTask,
    episodes: Mutex<Vec<(f64, DVector<f64>, f64)>>,
}

impl Task for Recorder<'_> {
    type Worker = <ReachTask as Task>::Worker;
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn context_dim(&self) -> usize {
        self.inner.context_dim()
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn worker(&self) -> versatile::Result<Self::Worker> {
        self.inner.worker()
    }
    fn sample_context<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        self.inner.sample_context(rng)
    }
    fn evaluate(
        &self,
        worker: &mut Self::Worker,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> versatile::Result<Evaluation> {
        let e = self.inner.evaluate(worker, context, action)?;
        self.episodes
            .lock()
            .unwrap()
            .push((context[0], action.clone(), e.reward));
        Ok(e)
    }
    fn initial_policy<R: rand::Rng + ?Sized>(
        &self,
        options: usize,
        rng: &mut R,
    ) -> versatile::Result<MixedOptions> {
        self.inner.initial_policy(options, rng)
    }
}

/// The mean-action pass runs each option's mean at the same M contexts for every option, and
/// its `mean_reward` is those episodes' mean; the sampled pass runs M other actions at the same
/// contexts; the terms add up to the reward.
#[test]
fn mean_action_rewards_are_the_episodes_of_the_option_means() {
    let task = reach();
    let recorder = Recorder {
        inner: &task,
        episodes: Mutex::new(Vec::new()),
    };
    let policy = initial(&task, 2);
    let m = 5;
    let report = evaluate_options(&recorder, &policy, &eval(m, 3)).unwrap();
    let episodes = recorder.episodes.into_inner().unwrap();
    assert_eq!(
        episodes.len(),
        2 * 2 * m,
        "two passes of M episodes per option"
    );
    let mut contexts: Vec<f64> = episodes.iter().map(|e| e.0).collect();
    contexts.sort_by(f64::total_cmp);
    contexts.dedup();
    assert_eq!(
        contexts.len(),
        m,
        "every option and pass uses the same M contexts"
    );
    for o in &report.options {
        let mean_at = |s: f64| policy.options()[o.option].mean(&policy.option_features().of(&[s]));
        let deployed: Vec<f64> = episodes
            .iter()
            .filter(|(s, a, _)| *a == mean_at(*s))
            .map(|e| e.2)
            .collect();
        assert_eq!(deployed.len(), m, "option {}", o.option);
        let mean = deployed.iter().sum::<f64>() / m as f64;
        assert!(
            (mean - o.mean_reward).abs() <= 1e-12 * mean.abs(),
            "option {}: {mean} vs {}",
            o.option,
            o.mean_reward
        );
        let sd = (deployed.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (m - 1) as f64).sqrt();
        assert!(
            (sd - o.std_reward).abs() <= 1e-9 * sd,
            "{sd} vs {}",
            o.std_reward
        );
        assert_ne!(o.mean_reward, o.sampled_mean_reward);
        let sum: f64 = o.terms.0.iter().map(|t| t.value).sum();
        assert!((sum - o.mean_reward).abs() <= 1e-9 * o.mean_reward.abs());
        assert_eq!(
            o.terms
                .0
                .iter()
                .map(|t| t.name.as_str())
                .collect::<Vec<_>>(),
            [
                "via_point_reward_50",
                "via_point_reward_100",
                "acceleration_penalty"
            ]
        );
        assert!(o.live);
    }
}

/// An option the gating never picks is not live, and is never the best option even when its
/// mean action is the best.
#[test]
fn a_dead_option_is_reported_but_never_the_best() {
    let task = reach();
    let mut policy = initial(&task, 2);
    let probe = evaluate_options(&task, &policy, &eval(4, 1)).unwrap();
    let better = probe.best_option.unwrap();
    let mut gating = DMatrix::zeros(2, 3);
    gating[(better, 0)] = -100.0; // p(better) ≈ e^-100
    policy
        .set_gating(SoftmaxGating::from_parameters(gating).unwrap())
        .unwrap();
    let report = evaluate_options(&task, &policy, &eval(4, 1)).unwrap();
    assert!(!report.options[better].live);
    assert!(report.options[better].gating_probability < 1e-10);
    assert!(report.options[1 - better].live);
    assert_eq!(report.best_option, Some(1 - better));
    // Its episodes are still evaluated, and the gating does not change them.
    assert_eq!(
        report.options[better].mean_reward,
        probe.options[better].mean_reward
    );
}

#[test]
fn a_policy_with_another_action_size_is_a_typed_error_naming_both_sizes() {
    let task = reach();
    let mut four_basis = reach_config();
    four_basis.dmp.basis_functions = 4;
    let other = ReachTask::new(four_basis).unwrap();
    let policy = initial(&other, 2); // 3 joints × 4 basis functions = 12
    let err = evaluate_options(&task, &policy, &eval(4, 1)).unwrap_err();
    match &err {
        Error::ShapeMismatch {
            what,
            expected,
            found,
        } => {
            assert_eq!(*what, "policy actions");
            assert!(expected.contains("15"), "{err}");
            assert!(found.contains("12"), "{err}");
        }
        other => panic!("expected a shape mismatch, got {other}"),
    }
}

#[test]
fn a_policy_of_other_context_features_is_a_typed_error() {
    let task = reach();
    // Linear features of a 2-value context: 2 option features where the task's 1-value
    // context gives 1.
    let option = LinearGaussian::new(
        DVector::zeros(15),
        DMatrix::zeros(15, 2),
        DMatrix::identity(15, 15),
    )
    .unwrap();
    let policy = MixedOptions::new(Features::Linear, Features::Quadratic, vec![option], 2).unwrap();
    let err = evaluate_options(&task, &policy, &eval(4, 1)).unwrap_err();
    assert!(
        matches!(&err, Error::ShapeMismatch { what, .. } if *what == "policy context features"),
        "{err}"
    );
    assert!(err.to_string().contains("1-value policy context"), "{err}");
}

#[test]
fn an_episode_count_below_two_is_refused() {
    let task = reach();
    let policy = initial(&task, 1);
    for episodes in [0, 1, 100_001] {
        let err = evaluate_options(&task, &policy, &eval(episodes, 1)).unwrap_err();
        assert!(
            matches!(&err, Error::InvalidParameter { name, .. } if *name == "episodes"),
            "{episodes}: {err}"
        );
    }
}

/// Success is every via-point within 5 cm: via points placed 4 cm from a rollout's tip count,
/// 6 cm do not; the task reads the distances from its via-point terms.
#[test]
fn reach_success_is_every_via_point_within_5_cm() {
    let task = reach();
    let policy = initial(&task, 1);
    let s = DVector::from_element(1, 0.1);
    let action = policy.options()[0].mean(&policy.option_features().of(&[0.1]));
    let mut worker = task.worker().unwrap();
    let rollout = task.rollout(&mut worker, &s, &action).unwrap();
    let at = |offset: f64, only_first: bool| -> ReachTask {
        let vias = task
            .config()
            .via_points
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let tip = rollout.tip[v.step];
                let d = if only_first && i > 0 { 0.0 } else { offset };
                ViaPoint {
                    step: v.step,
                    points: vec![[tip[0] + d * 0.6, tip[1] + d * 0.8], [100.0, 100.0]],
                }
            })
            .collect();
        task.with_via_points(vias).unwrap()
    };
    for (offset, only_first, expected) in [
        (0.04, false, true),
        (0.06, false, false),
        (0.06, true, false),
        (0.0, false, true),
    ] {
        let moved = at(offset, only_first);
        let e = moved.evaluate(&mut worker, &s, &action).unwrap();
        assert_eq!(moved.success(&e), Some(expected), "offset {offset}");
    }
    let mut unweighted = reach_config();
    unweighted.via_point_weight = 0.0;
    let unweighted = ReachTask::new(unweighted).unwrap();
    let e = unweighted.evaluate(&mut worker, &s, &action).unwrap();
    assert_eq!(unweighted.success(&e), None);
    // An evaluation reports the share of successful episodes.
    let report = evaluate_options(&at(0.0, false), &policy, &eval(3, 1)).unwrap();
    let rate = report.options[0].success_rate.unwrap();
    assert!((0.0..=1.0).contains(&rate));
}

/// Any task: the Gaussian Task has no notion of success.
#[test]
fn any_task_evaluates_and_a_task_without_success_reports_none() {
    let task = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    let policy = task
        .initial_policy(4, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap();
    let report = evaluate_options(&task, &policy, &eval(20, 1)).unwrap();
    assert_eq!(report.task, "gaussian");
    assert_eq!(report.options.len(), 4);
    assert!(report.options.iter().all(|o| o.success_rate.is_none()));
    assert!(report.best_option.is_some());
}

/// The trained policy of a run evaluated on the task it was trained on: the run's own final
/// estimate of its best option's via-point reward (`best_option_via_point_reward`, the mean of
/// `diversity_samples` = 20 sampled episodes without the acceleration penalty, drawn from the
/// trial's stream) and the evaluation's sampled via-point terms of that option (M = 200 other
/// draws of the same distribution) are two estimates of one expectation. They must agree
/// within 4 standard errors of their difference, sd · √(1/20 + 1/200), sd the spread of the
/// option's sampled via-point rewards (measured here on 200 further episodes): a difference
/// that large has a probability below 1e-4 for a normal estimate, so the check fails only when
/// the evaluation draws from another distribution (another option, features, task).
///
/// Measured (seed 1, 40 iterations of 200 samples, K = 2, analytic): run −3.6, evaluation
/// −3.1, sd 1.5, |difference| 0.5 against a tolerance of 1.4 (z = 1.5); the other option's
/// sampled via-point reward is −1110.
#[test]
fn eval_on_the_healthy_arm_agrees_with_the_runs_final_reward() {
    let task = reach();
    let config = RunConfig {
        algorithm: Algorithm::from_label("lhireps").unwrap(),
        options: 2,
        trials: 1,
        iterations: 40,
        samples: 200,
        ..RunConfig::default()
    };
    let trial = run_trial(&task, &config, 0, &NoObserver).unwrap();
    let metric = |name: &str| {
        trial
            .final_metrics
            .iter()
            .find(|m| m.name == name)
            .unwrap()
            .value
    };
    let best = metric("best_option") as usize;
    let run_reward = metric("best_option_via_point_reward");
    let report = evaluate_options(&task, &trial.policy, &eval(200, 11)).unwrap();
    let option = &report.options[best];
    assert!(option.live);
    let via = |terms: &versatile::experiment::TermMeans| {
        terms.get("via_point_reward_50").unwrap() + terms.get("via_point_reward_100").unwrap()
    };
    let eval_reward = via(&option.sampled_terms);
    let mut worker = task.worker().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let spread: Vec<f64> = (0..200)
        .map(|_| {
            let s = task.sample_context(&mut rng);
            let a = trial.policy.options()[best]
                .sample(&trial.policy.option_features().of(s.as_slice()), &mut rng);
            task.evaluate_via_points(&mut worker, &s, &a)
                .unwrap()
                .reward
        })
        .collect();
    let mean = spread.iter().sum::<f64>() / 200.0;
    let sd = (spread.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / 199.0).sqrt();
    let tolerance = 4.0 * sd * (1.0_f64 / 20.0 + 1.0 / 200.0).sqrt();
    eprintln!(
        "run {run_reward:.1}, eval {eval_reward:.1}, sd {sd:.1}, |diff| {:.1} ≤ {tolerance:.1} \
         (z = {:.2})",
        (run_reward - eval_reward).abs(),
        (run_reward - eval_reward).abs() / (tolerance / 4.0)
    );
    assert!(
        (run_reward - eval_reward).abs() <= tolerance,
        "run {run_reward}, eval {eval_reward}, tolerance {tolerance}"
    );
    // The mean-action pass is a different quantity (no exploration noise): on a trained
    // option it does better than the sampled pass.
    assert!(option.mean_reward > option.sampled_mean_reward);
}
