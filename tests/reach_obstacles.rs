//! Obstacles in the reaching task: the signed distances against hand-computed values, the
//! `obstacle_penalty` term (a function of the joint trajectory alone, the same code on every
//! simulator), and what it does to an episode that hits or misses an obstacle.
//!
//! The cost per episode is printed by the ignored test at the end:
//!
//! ```text
//! cargo test --release --test reach_obstacles -- --ignored --nocapture
//! ```

use std::f64::consts::{FRAC_1_SQRT_2, PI};

use nalgebra::DVector;
use versatile::robot::{
    ArmPhysics, ArmSimulator, Backend, PlanarChain, SimConfig, SimulatorFactory, TrackedArm,
};
use versatile::task::reach::{Obstacle, OBSTACLE_TERM};
use versatile::task::{ReachTask, ReachTaskConfig, Task};
use versatile::Result;

/// f32 inside parry2d: distances of order 1 m are good to about 1e-6 m.
const F32_TOLERANCE: f64 = 2e-6;

fn circle(x: f64, y: f64, radius: f64) -> Obstacle {
    Obstacle::Circle {
        center: [x, y],
        radius,
    }
}

fn assert_distance(obstacle: &Obstacle, link: ([f64; 2], [f64; 2], f64), expected: f64) {
    let d = obstacle.signed_distance(link.0, link.1, link.2).unwrap();
    assert!(
        (d - expected).abs() < F32_TOLERANCE,
        "{obstacle:?} vs {link:?}: {d}, expected {expected}"
    );
}

#[test]
fn signed_distances_match_hand_computed_ones() {
    let link = ([-1.0, 0.0], [1.0, 0.0], 0.03);
    // Circle: apart, 1 − 0.2 − 0.03; overlapping, its centre 0.1 above the segment.
    assert_distance(&circle(0.0, 1.0, 0.2), link, 0.77);
    assert_distance(&circle(0.0, 0.1, 0.2), link, 0.1 - 0.23);
    // Beyond the segment's end: from the end cap.
    assert_distance(&circle(2.0, 0.0, 0.5), link, 1.0 - 0.53);
    // A segment (radius 0).
    assert_distance(&circle(0.5, 0.5, 0.2), ([0.0, 0.0], [1.0, 0.0], 0.0), 0.3);

    let short = ([0.0, 0.0], [1.0, 0.0], 0.03);
    // Box: its left face at x = 1.5; turned by 45°, its corner at x = 2 − 0.5·√2.
    let square = |angle: f64, center: [f64; 2], half: f64| Obstacle::Box {
        center,
        half_extents: [half, half],
        angle,
    };
    let wide = Obstacle::Box {
        center: [2.0, 0.0],
        half_extents: [0.5, 0.25],
        angle: 0.0,
    };
    assert_distance(&wide, short, 0.5 - 0.03);
    assert_distance(
        &square(PI / 4.0, [2.0, 0.0], 0.5),
        short,
        1.0 - FRAC_1_SQRT_2 - 0.03,
    );
    // The segment runs through a box's centre: it must move 0.2 + 0.03 sideways to get out.
    assert_distance(
        &square(0.0, [1.0, 0.0], 0.2),
        ([0.0, 0.0], [2.0, 0.0], 0.03),
        -0.23,
    );

    // Capsule: parallel, 1 m apart; overlapping side by side; crossing at the link's middle
    // (the shortest way out is along the link, 0.5 + 0.13).
    let capsule = |a: [f64; 2], b: [f64; 2], radius: f64| Obstacle::Capsule { a, b, radius };
    assert_distance(&capsule([0.0, 1.0], [1.0, 1.0], 0.1), short, 1.0 - 0.13);
    assert_distance(&capsule([0.0, 0.1], [1.0, 0.1], 0.1), short, 0.1 - 0.13);
    assert_distance(&capsule([0.5, -1.0], [0.5, 1.0], 0.1), short, -0.63);
    // Degenerate segments: a capsule of zero length is a disc; a link of zero length a point.
    assert_distance(&capsule([0.0, 1.0], [0.0, 1.0], 0.2), link, 0.77);
    assert_distance(&circle(0.5, 1.0, 0.2), ([0.5, 0.5], [0.5, 0.5], 0.03), 0.27);
}

/// The default task on the analytic backend with `obstacles`.
fn task_with(obstacles: Vec<Obstacle>, backend: Backend) -> ReachTask {
    ReachTask::new(ReachTaskConfig {
        obstacles,
        sim: SimConfig::default().with_backend(backend),
        ..ReachTaskConfig::default()
    })
    .unwrap()
}

fn obstacle_term(evaluation: &versatile::task::Evaluation) -> f64 {
    evaluation
        .terms
        .iter()
        .find(|t| t.name == OBSTACLE_TERM)
        .expect("an obstacle term")
        .value
}

/// Without forcing the arm swings from pointing left (π) to pointing right (0) over the top:
/// a disc above the shoulder is hit, one below it never comes near.
#[test]
fn an_episode_through_an_obstacle_is_penalised_one_beside_it_is_not() {
    let s = DVector::from_element(1, 0.0);
    let hit = task_with(vec![circle(0.0, 1.5, 0.2)], Backend::Analytic);
    let mut worker = hit.worker().unwrap();
    let action = DVector::zeros(hit.action_dim());
    let rollout = hit.rollout(&mut worker, &s, &action).unwrap();
    let names: Vec<_> = rollout.evaluation.terms.iter().map(|t| t.name).collect();
    assert_eq!(
        names,
        [
            "via_point_reward_50",
            "via_point_reward_100",
            OBSTACLE_TERM,
            "acceleration_penalty"
        ]
    );
    let penalty = obstacle_term(&rollout.evaluation);
    let depth = rollout.smallest_obstacle_distance.unwrap();
    eprintln!("through the disc: penalty {penalty:.1}, deepest {depth:.3} m");
    // The link passes through the disc's centre (0.2 + 0.03 deep), between two steps 4.7 cm
    // apart at 1.5 m from the shoulder.
    assert!((-0.23..-0.15).contains(&depth), "{depth}");
    // As much as missing a via-point by 9 cm.
    assert!(penalty < -50.0, "{penalty}");

    let clear = task_with(vec![circle(0.0, -1.5, 0.2)], Backend::Analytic);
    let rollout = clear.rollout(&mut worker, &s, &action).unwrap();
    assert_eq!(obstacle_term(&rollout.evaluation), 0.0);
    assert!(rollout.smallest_obstacle_distance.unwrap() > 1.0);
    // The other terms are those of the task without obstacles.
    let none = task_with(Vec::new(), Backend::Analytic);
    let plain = none.rollout(&mut worker, &s, &action).unwrap();
    assert_eq!(plain.smallest_obstacle_distance, None);
    assert_eq!(plain.evaluation.terms.len(), 3);
    let without_obstacle: Vec<_> = rollout
        .evaluation
        .terms
        .iter()
        .filter(|t| t.name != OBSTACLE_TERM)
        .copied()
        .collect();
    assert_eq!(without_obstacle, plain.evaluation.terms);
    // The via-point-only evaluation (diversity) has no obstacle term.
    let via = hit.evaluate_via_points(&mut worker, &s, &action).unwrap();
    assert!(via.terms.iter().all(|t| t.name != OBSTACLE_TERM));
}

/// A simulator that replays a given joint trajectory whatever the torques: the task must take
/// the term from the joint positions alone.
struct Replay {
    chain: PlanarChain,
    dt: f64,
    path: Vec<Vec<f64>>,
    step: usize,
    q: Vec<f64>,
    qd: Vec<f64>,
}

impl ArmPhysics for Replay {
    fn chain(&self) -> &PlanarChain {
        &self.chain
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()> {
        self.q = q0.to_vec();
        self.qd = qd0.to_vec();
        self.step = 0;
        Ok(())
    }
    fn step_torque(&mut self, _tau: &[f64]) -> Result<()> {
        self.q
            .clone_from(&self.path[self.step.min(self.path.len() - 1)]);
        self.step += 1;
        Ok(())
    }
    fn q(&self) -> &[f64] {
        &self.q
    }
    fn qd(&self) -> &[f64] {
        &self.qd
    }
    fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }
}

/// A sweep of every joint, 100 steps.
fn known_path() -> Vec<Vec<f64>> {
    (1..=100)
        .map(|k| {
            let t = f64::from(k) / 100.0;
            vec![PI * (1.0 - t), 0.8 * (3.0 * t).sin(), -0.6 * t]
        })
        .collect()
}

fn obstacles() -> Vec<Obstacle> {
    vec![
        circle(0.0, 1.5, 0.2),
        Obstacle::Box {
            center: [1.2, 1.6],
            half_extents: [0.3, 0.15],
            angle: 0.4,
        },
        Obstacle::Capsule {
            a: [-1.5, 1.0],
            b: [-0.8, 2.2],
            radius: 0.1,
        },
    ]
}

#[test]
fn the_term_is_a_function_of_the_joint_trajectory_on_any_simulator() {
    let path = known_path();
    let replayed = path.clone();
    let factory = SimulatorFactory::new("replay", move |chain: &PlanarChain, sim: &SimConfig| {
        let physics = Replay {
            chain: chain.clone(),
            dt: sim.dt,
            path: replayed.clone(),
            step: 0,
            q: vec![0.0; chain.dof()],
            qd: vec![0.0; chain.dof()],
        };
        Ok(Box::new(TrackedArm::new(physics, sim)?) as Box<dyn ArmSimulator>)
    });
    let config = ReachTaskConfig {
        obstacles: obstacles(),
        ..ReachTaskConfig::default()
    };
    let replay = ReachTask::with_simulator(config, factory).unwrap();
    let mut worker = replay.worker().unwrap();
    let s = DVector::from_element(1, 0.0);
    let e = replay
        .evaluate(&mut worker, &s, &DVector::zeros(replay.action_dim()))
        .unwrap();
    let from_path = replay.obstacle_penalty_of(&path).unwrap();
    eprintln!(
        "replayed path: term {} (offline {from_path})",
        obstacle_term(&e)
    );
    assert!(
        from_path < -1.0,
        "the path must touch the obstacles: {from_path}"
    );
    assert!((obstacle_term(&e) - from_path).abs() <= 1e-9 * from_path.abs());
    // The built-in backends' tasks compute the same value from the same path.
    for backend in [Backend::Analytic, Backend::Rapier] {
        let task = task_with(obstacles(), backend);
        assert!(
            (task.obstacle_penalty_of(&path).unwrap() - from_path).abs() <= 1e-9 * from_path.abs()
        );
    }
}

/// Each backend's term is the offline term of its own joint trajectory (to 1e-9), and the two
/// backends' terms differ by their trajectories' difference only.
#[test]
fn both_backends_take_the_term_from_their_own_joint_positions() {
    let s = DVector::from_element(1, -0.2);
    let action = DVector::from_fn(15, |i, _| ((i * 7 % 11) as f64 - 5.0) * 40.0);
    let mut terms = Vec::new();
    for backend in [Backend::Analytic, Backend::Rapier] {
        let task = task_with(obstacles(), backend);
        let mut worker = task.worker().unwrap();
        let rollout = task.rollout(&mut worker, &s, &action).unwrap();
        let term = obstacle_term(&rollout.evaluation);
        let offline = task.obstacle_penalty_of(&rollout.joints[1..]).unwrap();
        assert!(
            (term - offline).abs() <= 1e-9 * term.abs().max(1e-300),
            "{backend}: {term} vs {offline}"
        );
        terms.push(term);
    }
    let gap = (terms[0] - terms[1]).abs() / terms[0].abs();
    eprintln!(
        "obstacle term: analytic {} rapier {} ({gap:.2e} relative)",
        terms[0], terms[1]
    );
    assert!(
        terms[0] < -1.0,
        "the episode must touch the obstacles: {terms:?}"
    );
    // Measured: 1.7e-3 apart (the backends' tips differ by up to 6 cm on this swing).
    assert!(gap < 1e-2, "{terms:?}");
}

/// The cost of the obstacle queries per episode: 3 links × 3 obstacles × 100 steps.
#[test]
#[ignore = "timing: cargo test --release --test reach_obstacles -- --ignored --nocapture"]
fn obstacle_cost_per_episode() {
    let episodes = 2000;
    let s = DVector::from_element(1, 0.1);
    let action = DVector::from_fn(15, |i, _| ((i * 7 % 11) as f64 - 5.0) * 40.0);
    let mut per_episode = Vec::new();
    for obstacles in [Vec::new(), vec![circle(0.0, 1.5, 0.2)], obstacles()] {
        let count = obstacles.len();
        let task = task_with(obstacles, Backend::Analytic);
        let mut worker = task.worker().unwrap();
        let start = std::time::Instant::now();
        for _ in 0..episodes {
            std::hint::black_box(task.evaluate(&mut worker, &s, &action).unwrap());
        }
        let micros = start.elapsed().as_secs_f64() * 1e6 / f64::from(episodes);
        per_episode.push(micros);
        eprintln!("analytic episode with {count} obstacle(s): {micros:.1} µs");
    }
    eprintln!(
        "obstacles: {:.1} µs per episode for 3 obstacles ({:.0} ns per link, obstacle and step)",
        per_episode[2] - per_episode[0],
        (per_episode[2] - per_episode[0]) * 1e3 / 900.0
    );
}
