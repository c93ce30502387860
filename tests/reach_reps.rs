//! Single-option REPS on the reaching task (analytic backend): the final policy's mean movement
//! must pass one P50 point and one P100 point.

use nalgebra::DVector;
use versatile::experiment::{run_trial, NoObserver, RunConfig, TrialResult};
use versatile::learner::Algorithm;
use versatile::robot::{Backend, SimConfig};
use versatile::task::{ReachTask, ReachTaskConfig, Task};

fn task() -> ReachTask {
    ReachTask::new(ReachTaskConfig {
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    })
    .expect("reaching task")
}

fn train(task: &ReachTask, iterations: usize) -> TrialResult {
    let config = RunConfig {
        algorithm: Algorithm::from_label("reps").unwrap(),
        options: 1,
        trials: 1,
        iterations,
        ..RunConfig::default()
    };
    run_trial(task, &config, 0, &NoObserver).expect("REPS trial")
}

/// Distances of the mean movement's tip (at context `s`) to the nearest point after step 50
/// and after step 100, and the movement's reward.
fn distances(task: &ReachTask, result: &TrialResult, s: f64) -> (f64, f64, f64) {
    let policy = &result.policy;
    let mean = policy.options()[0].mean(&policy.option_features().of(&[s]));
    let mut worker = task.worker().unwrap();
    let rollout = task
        .rollout(&mut worker, &DVector::from_element(1, s), &mean)
        .unwrap();
    let nearest = |tip: [f64; 2], points: &[[f64; 2]]| {
        points
            .iter()
            .map(|p| (tip[0] - p[0]).hypot(tip[1] - p[1]))
            .fold(f64::INFINITY, f64::min)
    };
    let vias = &task.config().via_points;
    (
        nearest(rollout.tip[vias[0].step], &vias[0].points),
        nearest(rollout.tip[vias[1].step], &vias[1].points),
        rollout.evaluation.reward,
    )
}

/// The full check: within 2 cm of one point combination, on average over the contexts.
///
/// Measured (seed 1, 200 iterations, ≈ 4 s in the dev profile): the mean movement passes
/// 1.4–2.1 cm (mean 1.9) from its P50 point and 0.3–0.9 cm (mean 0.5) from its P100 point
/// across s ∈ [−0.5, 0.5];
/// at s = 0 it is 2.1 cm / 0.45 cm. The remaining P50 gap is the reward's own trade-off with
/// the acceleration penalty (it does not shrink from 200 to 400 iterations).
#[test]
fn reps_reaches_one_point_combination_within_2_cm() {
    let task = task();
    let start = std::time::Instant::now();
    let result = train(&task, 200);
    let elapsed = start.elapsed();
    let contexts: Vec<f64> = (0..=10).map(|i| -0.5 + 0.1 * f64::from(i)).collect();
    let (mut m50, mut m100) = (0.0, 0.0);
    for &s in &contexts {
        let (d50, d100, reward) = distances(&task, &result, s);
        eprintln!("s = {s:+.1}: d50 = {d50:.4} m, d100 = {d100:.4} m, reward {reward:.1}");
        m50 += d50 / contexts.len() as f64;
        m100 += d100 / contexts.len() as f64;
    }
    eprintln!(
        "{} iterations in {elapsed:.1?}; mean over contexts d50 = {m50:.4} m, d100 = {m100:.4} m",
        result.rows.len()
    );
    assert!(m50 < 0.02 && m100 < 0.02, "mean d50 {m50}, d100 {m100}");
    let (d50, d100, _) = distances(&task, &result, 0.0);
    assert!(d50 < 0.025 && d100 < 0.02, "s = 0: d50 {d50}, d100 {d100}");
}

/// The cheap variant: a short run must cut the cost of the mean movement by a lot.
#[test]
fn reps_cuts_the_reaching_cost() {
    let task = task();
    let start = std::time::Instant::now();
    let result = train(&task, 25);
    let rows = &result.rows;
    let (first, last) = (rows[0].mean_reward, rows[rows.len() - 1].mean_reward);
    let (d50, d100, reward) = distances(&task, &result, 0.0);
    eprintln!(
        "mean reward {first:.0} -> {last:.0}; mean action at s = 0: reward {reward:.0}, \
         d50 {d50:.3} m, d100 {d100:.3} m ({:.1?})",
        start.elapsed()
    );
    assert!(last > 0.1 * first, "{first} -> {last}");
    assert!(d50 < 0.5 && d100 < 0.5, "d50 {d50}, d100 {d100}");
}
