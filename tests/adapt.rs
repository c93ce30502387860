//! `select_option` / `adapt`: the selection's rule on a task whose rewards are known, its budget
//! counted by the task's own `evaluate` calls, fine-tuning from the trained policy
//! (`run_trial_from`), and a damaged arm (tests/data/locked_wrist_3link.urdf).

use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{DMatrix, DVector};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::experiment::{
    adapt, evaluate_options, run_trial, run_trial_from, select_option, AdaptConfig, EvalConfig,
    FineTune, NoObserver, OptionsReport, Phase, RunConfig, SelectionStop,
};
use versatile::learner::Algorithm;
use versatile::policy::{Features, LinearGaussian, MixedOptions};
use versatile::robot::{Backend, SimConfig};
use versatile::task::{Evaluation, ReachTask, ReachTaskConfig, RewardTerm, Task, ViaPoint};
use versatile::{Error, Result};

/// A task whose reward is −(a − target)², whatever the context: each option's reward is known.
struct Target(f64);

impl Task for Target {
    type Worker = ();
    fn name(&self) -> &'static str {
        "target"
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
    fn sample_context<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        DVector::from_element(1, rng.random_range(0.0..1.0))
    }
    fn evaluate(&self, _: &mut (), _: &DVector<f64>, a: &DVector<f64>) -> Result<Evaluation> {
        Ok(Evaluation::from_terms(vec![RewardTerm {
            name: "distance",
            value: -(a[0] - self.0).powi(2),
        }]))
    }
    fn initial_policy<R: Rng + ?Sized>(&self, _: usize, _: &mut R) -> Result<MixedOptions> {
        unreachable!("the tests bring their policies")
    }
}

/// Options that always act `means[o]` (tiny noise), with a uniform gating.
fn options_at(means: &[f64]) -> MixedOptions {
    let options = means
        .iter()
        .map(|m| LinearGaussian::isotropic(DVector::from_element(1, *m), 1e-12, 0).unwrap())
        .collect();
    MixedOptions::new(Features::None, Features::Bias, options, 1).unwrap()
}

fn eval(episodes: usize, seed: u64) -> EvalConfig {
    EvalConfig { episodes, seed }
}

fn config(budget: usize, fraction: f64) -> AdaptConfig {
    AdaptConfig {
        budget,
        fraction,
        eval: eval(4, 1),
        finetune: None,
    }
}

/// Counts the episodes a task runs.
struct Counting<'a, T> {
    inner: &'a T,
    episodes: AtomicUsize,
}

impl<'a, T> Counting<'a, T> {
    fn new(inner: &'a T) -> Self {
        Self {
            inner,
            episodes: AtomicUsize::new(0),
        }
    }
    fn take(&self) -> usize {
        self.episodes.swap(0, Ordering::SeqCst)
    }
}

impl<T: Task> Task for Counting<'_, T> {
    type Worker = T::Worker;
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn context_dim(&self) -> usize {
        self.inner.context_dim()
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn worker(&self) -> Result<T::Worker> {
        self.inner.worker()
    }
    fn sample_context<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        self.inner.sample_context(rng)
    }
    fn evaluate(
        &self,
        worker: &mut T::Worker,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Evaluation> {
        self.episodes.fetch_add(1, Ordering::SeqCst);
        self.inner.evaluate(worker, context, action)
    }
    fn initial_policy<R: Rng + ?Sized>(&self, k: usize, rng: &mut R) -> Result<MixedOptions> {
        self.inner.initial_policy(k, rng)
    }
    fn success(&self, evaluation: &Evaluation) -> Option<bool> {
        self.inner.success(evaluation)
    }
}

/// The rule on known rewards. Healthy target 0.5 with options at 0, 1, 3: predictions −0.25,
/// −0.25, −6.25; h = −0.25 (option 0, the lower index of the tie), threshold with f = 0.9:
/// −0.275.
#[test]
fn selection_walks_down_the_healthy_ranking_until_an_option_reaches_the_threshold() {
    let policy = options_at(&[0.0, 1.0, 3.0]);
    let healthy = evaluate_options(&Target(0.5), &policy, &eval(4, 1)).unwrap();
    assert_eq!(healthy.best_option, Some(0));
    // Changed: target 1. Option 0 observes −1 (below option 1's −0.25), option 1 observes 0 ≥
    // −0.275: stop after two episodes.
    let s = select_option(&Target(1.0), &policy, &healthy, &config(10, 0.9)).unwrap();
    assert_eq!(s.threshold, -0.275);
    assert_eq!(
        s.trials.iter().map(|t| t.option).collect::<Vec<_>>(),
        [0, 1]
    );
    assert_eq!(s.trials[1].prediction, -0.25);
    assert_eq!((s.selected_option, s.episodes_used), (1, 2));
    assert_eq!(s.stop, SelectionStop::Threshold);
    // Changed: target −3. Every option falls below the threshold; once each is tried the best
    // observed (option 0, −9) is tried again, and the budget ends the selection.
    let s = select_option(&Target(-3.0), &policy, &healthy, &config(6, 0.9)).unwrap();
    assert_eq!(
        s.trials.iter().map(|t| t.option).collect::<Vec<_>>(),
        [0, 1, 2, 0, 0, 0]
    );
    assert_eq!((s.selected_option, s.stop), (0, SelectionStop::Budget));
    // The rule for negative rewards: f = 0 accepts twice the best prediction (−0.5 here), so
    // option 0's −1 at target 1 is not enough, option 1's 0 is.
    let s = select_option(&Target(1.0), &policy, &healthy, &config(10, 0.0)).unwrap();
    assert_eq!(s.threshold, -0.5);
    // With positive rewards it is ITE's r ≥ f·h.
    let mut shifted = healthy.clone();
    shifted
        .options
        .iter_mut()
        .for_each(|o| o.mean_reward += 10.0);
    let s = select_option(&Target(1.0), &policy, &shifted, &config(1, 0.9)).unwrap();
    assert!((s.threshold - 0.9 * 9.75).abs() < 1e-12);
}

/// A dead option is never tried.
#[test]
fn selection_tries_only_live_options() {
    let mut policy = options_at(&[0.0, 0.5]);
    let mut gating = DMatrix::zeros(2, 1);
    gating[(1, 0)] = -100.0;
    policy
        .set_gating(versatile::policy::SoftmaxGating::from_parameters(gating).unwrap())
        .unwrap();
    let healthy = evaluate_options(&Target(0.5), &policy, &eval(4, 1)).unwrap();
    assert!(!healthy.options[1].live);
    let s = select_option(&Target(0.5), &policy, &healthy, &config(5, 1.0)).unwrap();
    assert!(s.trials.iter().all(|t| t.option == 0), "{:?}", s.trials);
}

#[test]
fn a_budget_of_0_and_a_fraction_outside_0_1_are_typed_errors() {
    let policy = options_at(&[0.0, 1.0]);
    let healthy = evaluate_options(&Target(0.0), &policy, &eval(4, 1)).unwrap();
    let err = adapt(&Target(1.0), &policy, &healthy, &config(0, 0.9)).unwrap_err();
    assert!(
        matches!(&err, Error::InvalidParameter { name, .. } if *name == "budget"),
        "{err}"
    );
    for f in [-0.1, 1.1, f64::NAN] {
        let err = adapt(&Target(1.0), &policy, &healthy, &config(3, f)).unwrap_err();
        assert!(
            matches!(&err, Error::InvalidParameter { name, .. } if *name == "fraction"),
            "{f}: {err}"
        );
    }
    let mut bad = config(3, 0.9);
    bad.eval.episodes = 0;
    let err = adapt(&Target(1.0), &policy, &healthy, &bad).unwrap_err();
    assert!(
        matches!(&err, Error::InvalidParameter { name, .. } if *name == "episodes"),
        "{err}"
    );
    // A healthy report of another policy.
    let other = evaluate_options(&Target(0.0), &options_at(&[0.0]), &eval(4, 1)).unwrap();
    let err = adapt(&Target(1.0), &policy, &other, &config(3, 0.9)).unwrap_err();
    assert!(matches!(&err, Error::ShapeMismatch { .. }), "{err}");
}

fn analytic(urdf: &str) -> ReachTask {
    ReachTask::new(ReachTaskConfig {
        urdf: urdf.into(),
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    })
    .unwrap()
}

fn trained(task: &ReachTask) -> MixedOptions {
    let config = RunConfig {
        algorithm: Algorithm::from_label("lhireps").unwrap(),
        options: 3,
        trials: 1,
        iterations: 10,
        samples: 100,
        ..RunConfig::default()
    };
    run_trial(task, &config, 0, &NoObserver).unwrap().policy
}

/// Selection never runs more than B episodes of the changed task, whatever B (below K, at K,
/// above), and the fresh evaluations run exactly M episodes per option evaluated.
#[test]
fn adapt_never_spends_more_than_the_budget_in_selection() {
    let healthy_task = analytic("robots/planar_3link.urdf");
    let policy = trained(&healthy_task);
    let healthy = evaluate_options(&healthy_task, &policy, &eval(10, 1)).unwrap();
    let live = healthy.ranking().len();
    // Far via points: no option comes near the threshold, every budget is spent in full.
    let far: Vec<ViaPoint> = healthy_task
        .config()
        .via_points
        .iter()
        .map(|v| ViaPoint {
            step: v.step,
            points: vec![[40.0, 40.0]],
        })
        .collect();
    let unreachable = healthy_task.with_via_points(far).unwrap();
    let damaged = analytic("tests/data/locked_wrist_3link.urdf");
    for budget in [1, 2, live, live + 4, 25] {
        let counting = Counting::new(&unreachable);
        let s = select_option(&counting, &policy, &healthy, &config(budget, 0.9)).unwrap();
        assert_eq!(counting.take(), s.episodes_used);
        assert_eq!((s.episodes_used, s.stop), (budget, SelectionStop::Budget));
        for (changed, name) in [(&unreachable, "unreachable"), (&damaged, "damaged")] {
            let counting = Counting::new(changed);
            let mut c = config(budget, 0.9);
            c.eval.episodes = 7;
            let r = adapt(&counting, &policy, &healthy, &c).unwrap();
            assert!(
                r.episodes_used <= budget,
                "{name} {budget}: {}",
                r.episodes_used
            );
            let evaluated = if r.selected_option == r.healthy_best_option {
                1
            } else {
                2
            };
            assert_eq!(
                counting.take(),
                r.episodes_used + 7 * evaluated,
                "{name} budget {budget}"
            );
            assert_eq!(r.trace.len(), r.episodes_used);
            assert_eq!(r.curve.len(), r.episodes_used);
            assert!(r.curve.iter().all(|p| p.phase == Phase::Selection));
        }
    }
}

/// The damaged arm (joint 3 locked): the fresh evaluations are those of an evaluation of the
/// changed task with the same seed, and the curve is the best observed mean.
#[test]
fn adapt_on_a_damaged_arm_reports_fresh_evaluations_of_the_changed_task() {
    let healthy_task = analytic("robots/planar_3link.urdf");
    let damaged = analytic("tests/data/locked_wrist_3link.urdf");
    let policy = trained(&healthy_task);
    let healthy = evaluate_options(&healthy_task, &policy, &eval(20, 3)).unwrap();
    let mut c = config(6, 0.9);
    c.eval = eval(20, 3);
    let r = adapt(&damaged, &policy, &healthy, &c).unwrap();
    let on_damaged = evaluate_options(&damaged, &policy, &eval(20, 3)).unwrap();
    assert_eq!(
        r.reward_before,
        on_damaged.options[r.healthy_best_option].mean_reward
    );
    assert_eq!(
        r.reward_selected,
        on_damaged.options[r.selected_option].mean_reward
    );
    assert_eq!(
        r.success_selected,
        on_damaged.options[r.selected_option].success_rate
    );
    assert_eq!(
        r.reward_healthy,
        healthy.options[r.selected_option].mean_reward
    );
    assert_eq!(r.healthy_best_option, healthy.best_option.unwrap());
    // The curve's last point is the selected option's observed mean.
    let last = r.curve.last().unwrap();
    assert_eq!(last.option, r.selected_option);
    let observed: Vec<f64> = r
        .trace
        .iter()
        .filter(|t| t.option == r.selected_option)
        .map(|t| t.reward)
        .collect();
    let mean = observed.iter().sum::<f64>() / observed.len() as f64;
    assert!((last.reward - mean).abs() <= 1e-12 * mean.abs());
    assert!(r.reward_finetuned.is_none() && r.finetuned_policy.is_none());
    // The locked wrist changes the episodes.
    assert_ne!(
        r.reward_before,
        healthy.options[r.healthy_best_option].mean_reward
    );
}

fn policy_json(p: &MixedOptions) -> String {
    serde_json::to_string(p).unwrap()
}

#[test]
fn fine_tuning_with_0_iterations_returns_the_same_policy() {
    let healthy_task = analytic("robots/planar_3link.urdf");
    let damaged = analytic("tests/data/locked_wrist_3link.urdf");
    let policy = trained(&healthy_task);
    let healthy = evaluate_options(&healthy_task, &policy, &eval(10, 1)).unwrap();
    let mut c = config(4, 0.9);
    c.finetune = Some(FineTune {
        learner: Algorithm::from_label("lhireps").unwrap(),
        iterations: 0,
        samples: 50,
    });
    let r = adapt(&damaged, &policy, &healthy, &c).unwrap();
    assert_eq!(
        policy_json(r.finetuned_policy.as_ref().unwrap()),
        policy_json(&policy)
    );
    assert_eq!(r.reward_finetuned, Some(r.reward_selected));
    assert_eq!(r.finetune_episodes, 0);
    // Two iterations change the policy, add a curve point per iteration with the cumulative
    // episodes, and evaluate the fine-tuned selected option at the same contexts.
    c.finetune.as_mut().unwrap().iterations = 2;
    let tuned = adapt(&damaged, &policy, &healthy, &c).unwrap();
    assert_ne!(
        policy_json(tuned.finetuned_policy.as_ref().unwrap()),
        policy_json(&policy)
    );
    let points: Vec<_> = tuned
        .curve
        .iter()
        .filter(|p| p.phase == Phase::Finetune)
        .collect();
    assert_eq!(points.len(), 2);
    assert_eq!(points[0].episodes, tuned.episodes_used + 50);
    assert_eq!(points[1].episodes, tuned.episodes_used + 100);
    assert_eq!(tuned.finetune_episodes, 100);
    let again =
        evaluate_options(&damaged, tuned.finetuned_policy.as_ref().unwrap(), &c.eval).unwrap();
    assert_eq!(
        tuned.reward_finetuned,
        Some(again.options[tuned.selected_option].mean_reward)
    );
    // Selection is the same with or without fine-tuning.
    assert_eq!(tuned.trace, r.trace);
}

/// A task whose initial policy is a given one and draws nothing.
struct StartingAt<'a> {
    inner: &'a ReachTask,
    policy: MixedOptions,
}

impl Task for StartingAt<'_> {
    type Worker = <ReachTask as Task>::Worker;
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn context_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn worker(&self) -> Result<Self::Worker> {
        self.inner.worker()
    }
    fn sample_context<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        self.inner.sample_context(rng)
    }
    fn evaluate(
        &self,
        worker: &mut Self::Worker,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Evaluation> {
        self.inner.evaluate(worker, context, action)
    }
    fn initial_policy<R: Rng + ?Sized>(&self, _: usize, _: &mut R) -> Result<MixedOptions> {
        Ok(self.policy.clone())
    }
}

/// `run_trial_from(task, config, t, P)` is the trial `run_trial` runs on a task whose initial
/// policy is P (and draws nothing): the same rows and the same trained policy, bit for bit.
#[test]
fn run_trial_from_trains_from_the_given_policy() {
    let task = analytic("robots/planar_3link.urdf");
    let start = task
        .initial_policy(2, &mut ChaCha8Rng::seed_from_u64(42))
        .unwrap();
    let config = RunConfig {
        algorithm: Algorithm::from_label("hireps").unwrap(),
        options: 2,
        trials: 1,
        iterations: 3,
        samples: 40,
        ..RunConfig::default()
    };
    let from = run_trial_from(&task, &config, 1, start.clone(), &NoObserver).unwrap();
    let wrapped = StartingAt {
        inner: &task,
        policy: start.clone(),
    };
    let reference = run_trial(&wrapped, &config, 1, &NoObserver).unwrap();
    assert_eq!(policy_json(&from.policy), policy_json(&reference.policy));
    assert_eq!(
        serde_json::to_string(&from.option_rows).unwrap(),
        serde_json::to_string(&reference.option_rows).unwrap()
    );
    // …and not the trial of the task's own initial policy.
    let own = run_trial(&task, &config, 1, &NoObserver).unwrap();
    assert_ne!(policy_json(&from.policy), policy_json(&own.policy));
    // A starting policy of another number of options, or of another arm, is refused.
    let three = task
        .initial_policy(3, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap();
    let err = run_trial_from(&task, &config, 0, three, &NoObserver).unwrap_err();
    assert!(err.to_string().contains("2 options"), "{err}");
    let err = run_trial_from(&task, &config, 0, options_at(&[0.0, 1.0]), &NoObserver).unwrap_err();
    assert!(
        matches!(&err, Error::ShapeMismatch { what, .. } if *what == "policy actions"),
        "{err}"
    );
}

/// The healthy report is a plain value: an evaluation read back from elsewhere works as well.
#[test]
fn the_healthy_report_must_have_a_live_option() {
    let policy = options_at(&[0.0, 1.0]);
    let mut healthy: OptionsReport = evaluate_options(&Target(0.0), &policy, &eval(4, 1)).unwrap();
    healthy.options.iter_mut().for_each(|o| o.live = false);
    let err = select_option(&Target(0.0), &policy, &healthy, &config(3, 0.9)).unwrap_err();
    assert!(err.to_string().contains("no live option"), "{err}");
}

/// A fine-tuning the run loop would refuse is refused before any episode runs.
#[test]
fn a_bad_fine_tuning_is_refused_before_any_episode() {
    let policy = options_at(&[0.0, 1.0, 2.0]);
    let healthy = evaluate_options(&Target(0.0), &policy, &eval(4, 1)).unwrap();
    let changed = Target(1.0);
    let counting = Counting::new(&changed);
    let mut c = config(3, 0.9);
    c.finetune = Some(FineTune {
        learner: Algorithm::from_label("hireps").unwrap(),
        iterations: 2,
        samples: 2, // fewer than the 3 options
    });
    let err = adapt(&counting, &policy, &healthy, &c).unwrap_err();
    assert!(
        matches!(&err, Error::InvalidParameter { name, .. } if *name == "samples"),
        "{err}"
    );
    assert!(err.to_string().contains("3 options"), "{err}");
    assert_eq!(counting.take(), 0);
    // With 0 iterations the samples do not matter.
    c.finetune.as_mut().unwrap().iterations = 0;
    adapt(&counting, &policy, &healthy, &c).unwrap();
}

/// Selection, fresh evaluations and fine-tuning: the same bits whatever the thread count.
#[test]
fn adapt_gives_the_same_bits_whatever_the_thread_count() {
    let healthy_task = analytic("robots/planar_3link.urdf");
    let damaged = analytic("tests/data/locked_wrist_3link.urdf");
    let policy = trained(&healthy_task);
    let healthy = evaluate_options(&healthy_task, &policy, &eval(8, 2)).unwrap();
    let mut c = config(5, 0.9);
    c.eval = eval(8, 2);
    c.finetune = Some(FineTune {
        learner: Algorithm::from_label("lhireps").unwrap(),
        iterations: 2,
        samples: 30,
    });
    let run = |threads: usize| {
        let r = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| adapt(&damaged, &policy, &healthy, &c).unwrap());
        (
            serde_json::to_string(&r).unwrap(),
            policy_json(r.finetuned_policy.as_ref().unwrap()),
        )
    };
    assert_eq!(run(1), run(3));
}
