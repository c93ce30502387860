//! Ask/tell drives a learner one batch at a time: started where `run_trial` starts and told the
//! task's rewards, it gives the run loop's policies bit for bit; bad input is a typed error
//! that leaves its state unchanged.

use nalgebra::DVector;
use versatile::experiment::{run_trial, AskTell, NoObserver, RunConfig};
use versatile::learner::Algorithm;
use versatile::policy::MixedOptions;
use versatile::robot::Backend;
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig, Task};
use versatile::Error;

fn config(algo: &str, options: usize, iterations: usize, samples: usize) -> RunConfig {
    RunConfig {
        algorithm: Algorithm::from_label(algo).unwrap(),
        options,
        trials: 3,
        iterations,
        samples,
        ..RunConfig::default()
    }
}

fn json(policy: &MixedOptions) -> String {
    serde_json::to_string(policy).unwrap()
}

/// Runs trial `trial` of `config` through ask/tell, evaluating every episode on the task.
fn ask_tell_trial<T: Task>(task: &T, config: &RunConfig, trial: usize) -> MixedOptions {
    ask_tell_trial_telling(task, config, trial, Telling::Rewards)
}

/// What an ask/tell trial tells.
#[derive(Clone, Copy, PartialEq)]
enum Telling {
    /// The rewards alone.
    Rewards,
    /// The rewards and the behaviour descriptors (`tell_with_behaviours`).
    Behaviours,
    /// The asked samples back, with rewards and descriptors (`tell_samples_with_behaviours`).
    SamplesWithBehaviours,
}

/// [`ask_tell_trial`], telling what `telling` says.
fn ask_tell_trial_telling<T: Task>(
    task: &T,
    config: &RunConfig,
    trial: usize,
    telling: Telling,
) -> MixedOptions {
    let mut driver = AskTell::for_trial(task, config, trial).unwrap();
    let mut worker = task.worker().unwrap();
    for _ in 0..config.iterations {
        let (raw, asked) = driver.ask_task(task, config.samples).unwrap();
        let evaluations: Vec<_> = raw
            .iter()
            .zip(&asked.actions)
            .map(|(s, a)| task.evaluate(&mut worker, s, a).unwrap())
            .collect();
        let rewards: Vec<f64> = evaluations.iter().map(|e| e.reward).collect();
        let described: Vec<Vec<f64>> = evaluations
            .into_iter()
            .filter_map(|e| e.behaviour)
            .collect();
        match telling {
            Telling::Rewards => driver.tell(&rewards).map(drop).unwrap(),
            Telling::Behaviours => driver
                .tell_with_behaviours(&rewards, described)
                .map(drop)
                .unwrap(),
            Telling::SamplesWithBehaviours => {
                let asked = asked.clone();
                driver
                    .tell_samples_with_behaviours(
                        asked.contexts,
                        asked.actions,
                        asked.options,
                        rewards,
                        described,
                    )
                    .map(drop)
                    .unwrap();
            }
        }
    }
    assert_eq!(driver.updates(), config.iterations);
    driver.policy().clone()
}

#[test]
fn ask_tell_gives_the_run_loops_policy_on_the_gaussian_task() {
    let task = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    for algo in ["reps", "hireps", "lhireps-em", "lhireps", "lhireps-plus"] {
        let options = if algo == "reps" { 1 } else { 4 };
        let config = config(algo, options, 6, 60);
        let trial = 2;
        let looped = run_trial(&task, &config, trial, &NoObserver)
            .unwrap()
            .policy;
        assert_eq!(
            json(&ask_tell_trial(&task, &config, trial)),
            json(&looped),
            "{algo}"
        );
    }
}

#[test]
fn ask_tell_gives_the_run_loops_policy_on_the_arm() {
    let mut task_config = ReachTaskConfig::default();
    task_config.sim.backend = Backend::Analytic;
    let task = ReachTask::new(task_config).unwrap();
    let config = config("lhireps-em", 3, 2, 24);
    let looped = run_trial(&task, &config, 0, &NoObserver).unwrap().policy;
    assert_eq!(json(&ask_tell_trial(&task, &config, 0)), json(&looped));
}

#[test]
fn without_reuse_the_second_update_sees_only_its_own_batch() {
    let task = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    let mut with = config("lhireps-em", 3, 2, 40);
    let looped_with = run_trial(&task, &with, 0, &NoObserver).unwrap().policy;
    with.reuse_previous = false;
    let looped_without = run_trial(&task, &with, 0, &NoObserver).unwrap().policy;
    assert_ne!(json(&looped_with), json(&looped_without));
    assert_eq!(
        json(&ask_tell_trial(&task, &with, 0)),
        json(&looped_without)
    );
}

/// Told the behaviours, ask/tell gives the run loop's LHiREPS-plus policy on the arm (whose
/// behaviour tests need them: told only the rewards, it gives another policy).
#[test]
fn ask_tell_with_behaviours_gives_the_run_loops_plus_policy_on_the_arm() {
    let mut task_config = ReachTaskConfig::default();
    task_config.sim.backend = Backend::Analytic;
    let task = ReachTask::new(task_config).unwrap();
    let config = config("lhireps-plus", 5, 5, 100);
    let looped = json(&run_trial(&task, &config, 0, &NoObserver).unwrap().policy);
    for telling in [Telling::Behaviours, Telling::SamplesWithBehaviours] {
        assert_eq!(
            json(&ask_tell_trial_telling(&task, &config, 0, telling)),
            looped
        );
    }
    assert_ne!(json(&ask_tell_trial(&task, &config, 0)), looped);
}

#[test]
fn bad_behaviours_are_refused_and_the_tell_can_be_repeated() {
    let (task, mut driver) = gaussian_driver();
    let before = json(driver.policy());
    let (_, asked) = driver.ask_task(&task, 20).unwrap();
    let n = asked.actions.len();
    let rewards: Vec<f64> = asked.actions.iter().map(|a| task.reward(a[0])).collect();
    let good: Vec<Vec<f64>> = asked.actions.iter().map(|a| vec![a[0], 1.0]).collect();

    let err = driver
        .tell_with_behaviours(&rewards, good[..n - 1].to_vec())
        .unwrap_err();
    assert!(
        matches!(
            err,
            Error::ShapeMismatch {
                what: "behaviours",
                ..
            }
        ),
        "{err}"
    );
    let mut ragged = good.clone();
    ragged[4].push(2.0);
    let err = driver.tell_with_behaviours(&rewards, ragged).unwrap_err();
    assert!(err.to_string().contains("descriptor 4"), "{err}");
    let mut empty = good.clone();
    empty.iter_mut().for_each(Vec::clear);
    let err = driver.tell_with_behaviours(&rewards, empty).unwrap_err();
    assert!(err.to_string().contains("non-zero"), "{err}");
    let mut nan = good.clone();
    nan[2][1] = f64::NAN;
    let err = driver.tell_with_behaviours(&rewards, nan).unwrap_err();
    assert!(err.to_string().contains("descriptor 2"), "{err}");
    assert_eq!(json(driver.policy()), before, "an error changes nothing");

    driver.tell_with_behaviours(&rewards, good).unwrap();
    assert_ne!(json(driver.policy()), before);
    assert_eq!(driver.updates(), 1);

    // The next batch reuses these samples: descriptors of another length are refused.
    let after = json(driver.policy());
    let (_, asked) = driver.ask_task(&task, 20).unwrap();
    let rewards: Vec<f64> = asked.actions.iter().map(|a| task.reward(a[0])).collect();
    let longer: Vec<Vec<f64>> = asked.actions.iter().map(|a| vec![a[0], 1.0, 2.0]).collect();
    let err = driver.tell_with_behaviours(&rewards, longer).unwrap_err();
    assert!(err.to_string().contains("previous tell"), "{err}");
    assert_eq!(json(driver.policy()), after, "an error changes nothing");
}

fn gaussian_driver() -> (GaussianTask, AskTell) {
    let task = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    let driver = AskTell::for_trial(&task, &config("lhireps-em", 3, 1, 20), 0).unwrap();
    (task, driver)
}

#[test]
fn telling_before_asking_is_an_error() {
    let (_, mut driver) = gaussian_driver();
    let err = driver.tell(&[1.0, 2.0]).unwrap_err();
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err}");
    assert!(err.to_string().contains("ask"), "{err}");
}

#[test]
fn bad_rewards_are_refused_and_the_tell_can_be_repeated() {
    let (task, mut driver) = gaussian_driver();
    let before = json(driver.policy());
    let (_, asked) = driver.ask_task(&task, 20).unwrap();
    let n = asked.actions.len();
    let good: Vec<f64> = asked.actions.iter().map(|a| task.reward(a[0])).collect();

    let err = driver.tell(&good[..n - 1]).unwrap_err();
    assert!(
        matches!(
            err,
            Error::ShapeMismatch {
                what: "rewards",
                ..
            }
        ),
        "{err}"
    );
    let mut nan = good.clone();
    nan[3] = f64::NAN;
    let err = driver.tell(&nan).unwrap_err();
    assert!(err.to_string().contains("reward 3"), "{err}");
    assert_eq!(json(driver.policy()), before, "an error changes nothing");

    driver.tell(&good).unwrap();
    assert_ne!(json(driver.policy()), before);
    assert_eq!(driver.updates(), 1);
    assert!(driver.asked().is_none(), "a tell uses up its ask");
}

#[test]
fn contexts_actions_and_options_of_other_sizes_are_refused() {
    let (_, mut driver) = gaussian_driver();
    let err = driver.ask(&[DVector::from_element(2, 0.5)]).unwrap_err();
    assert!(
        matches!(
            err,
            Error::ShapeMismatch {
                what: "context",
                ..
            }
        ),
        "{err}"
    );
    let empty = || DVector::<f64>::zeros(0);
    let err = driver
        .tell_samples(
            vec![empty(), empty()],
            vec![DVector::from_element(1, 0.1), DVector::from_element(2, 0.1)],
            vec![0, 1],
            vec![1.0, 2.0],
        )
        .unwrap_err();
    assert!(
        matches!(err, Error::ShapeMismatch { what: "action", .. }),
        "{err}"
    );
    let err = driver
        .tell_samples(
            vec![empty(), empty()],
            vec![DVector::from_element(1, 0.1), DVector::from_element(1, 0.2)],
            vec![0, 3],
            vec![1.0, 2.0],
        )
        .unwrap_err();
    assert!(
        matches!(err, Error::ShapeMismatch { what: "option", .. }),
        "{err}"
    );
    let err = driver
        .tell_samples(
            vec![empty(), empty()],
            vec![
                DVector::from_element(1, f64::INFINITY),
                DVector::from_element(1, 0.2),
            ],
            vec![0, 1],
            vec![1.0, 2.0],
        )
        .unwrap_err();
    assert!(err.to_string().contains("action 0"), "{err}");
}

#[test]
fn the_same_seed_gives_the_same_draws() {
    let (_, mut a) = gaussian_driver();
    let (_, mut b) = gaussian_driver();
    let contexts = vec![DVector::<f64>::zeros(0); 10];
    assert_eq!(a.ask(&contexts).unwrap(), b.ask(&contexts).unwrap());
    let (_, c) = gaussian_driver();
    let mut c = c.with_stream(1, 5);
    assert_ne!(c.ask(&contexts).unwrap(), a.ask(&contexts).unwrap());
}
