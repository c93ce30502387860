//! Simulators written outside the crate, plugged into the reaching task: a physics-only backend
//! (semi-implicit Euler of the URDF dynamics) tracked by the shared [`Tracker`] through
//! [`TrackedArm`], and a kinematic "perfect tracker" that implements [`ArmSimulator`] itself.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use nalgebra::DVector;
use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::Algorithm;
use versatile::robot::{
    ArmPhysics, ArmSimulator, Backend, ChainDynamics, JointReference, PlanarChain, SimConfig,
    SimulatorFactory, TrackedArm, TrackingGains,
};
use versatile::task::{ReachTask, ReachTaskConfig, Task};
use versatile::{Error, Result};

/// A user's simulator: the crate's URDF dynamics, integrated by semi-implicit Euler. It counts
/// its steps so that the tests can tell it ran.
struct EulerArm {
    chain: PlanarChain,
    dynamics: ChainDynamics,
    gravity: [f64; 2],
    dt: f64,
    q: Vec<f64>,
    qd: Vec<f64>,
    time: f64,
    steps: Arc<AtomicUsize>,
}

impl EulerArm {
    fn new(chain: &PlanarChain, sim: &SimConfig, steps: Arc<AtomicUsize>) -> Self {
        Self {
            chain: chain.clone(),
            dynamics: ChainDynamics::new(chain),
            gravity: chain.gravity_in_plane(sim.gravity_world),
            dt: sim.dt,
            q: vec![0.0; chain.dof()],
            qd: vec![0.0; chain.dof()],
            time: 0.0,
            steps,
        }
    }
}

impl ArmPhysics for EulerArm {
    fn chain(&self) -> &PlanarChain {
        &self.chain
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()> {
        self.q = q0.to_vec();
        self.qd = qd0.to_vec();
        self.time = 0.0;
        Ok(())
    }
    fn step_torque(&mut self, tau: &[f64]) -> Result<()> {
        self.steps.fetch_add(1, Ordering::Relaxed);
        self.time += self.dt;
        let (q, qd) = (&mut self.q, &mut self.qd);
        self.dynamics
            .step_semi_implicit(q, qd, tau, self.gravity, self.dt)
    }
    fn q(&self) -> &[f64] {
        &self.q
    }
    fn qd(&self) -> &[f64] {
        &self.qd
    }
    fn time(&self) -> f64 {
        self.time
    }
    fn name(&self) -> &str {
        "euler"
    }
}

/// The Euler arm with the shared tracker, counting simulators built and steps taken.
fn euler_factory(built: Arc<AtomicUsize>, steps: Arc<AtomicUsize>) -> SimulatorFactory {
    SimulatorFactory::new("euler", move |chain, sim| {
        built.fetch_add(1, Ordering::Relaxed);
        let physics = EulerArm::new(chain, sim, steps.clone());
        Ok(Box::new(TrackedArm::new(physics, sim)?) as Box<dyn ArmSimulator>)
    })
}

/// The default task without position limits (the Euler arm has none), on `backend`.
fn config(backend: Backend) -> ReachTaskConfig {
    ReachTaskConfig {
        sim: SimConfig::default()
            .with_backend(backend)
            .with_position_limits(false),
        ..ReachTaskConfig::default()
    }
}

fn action(task: &ReachTask, scale: f64) -> DVector<f64> {
    DVector::from_fn(task.action_dim(), |i, _| scale * ((i as f64) * 0.7).sin())
}

/// One episode of the Euler arm under the shared tracker follows the analytic backend's
/// (same law, same model; the analytic backend solves the implicit step once, the tracker
/// predicts with one solve and the Euler arm solves again, so they differ by rounding only),
/// with feedforward and with the PD alone (which an explicit PD at these gains cannot do).
/// Measured: tips within 3e-15 m, rewards within a relative 2e-15.
#[test]
fn the_shared_tracker_on_user_physics_follows_the_analytic_backend() {
    for feedforward in [true, false] {
        let gains = TrackingGains::default().with_feedforward(feedforward);
        let with_gains = |mut c: ReachTaskConfig| {
            c.sim = c.sim.with_gains(gains);
            c
        };
        let steps = Arc::new(AtomicUsize::new(0));
        // `backend` is rapier: if the factory were ignored, rapier's f32 multibody would run.
        let user = ReachTask::with_simulator(
            with_gains(config(Backend::Rapier)),
            euler_factory(Arc::default(), steps.clone()),
        )
        .unwrap();
        assert_eq!(user.simulator_name(), "euler");
        let analytic = ReachTask::new(with_gains(config(Backend::Analytic))).unwrap();
        compare_rollouts(&user, &analytic, &steps, feedforward);
    }
}

fn compare_rollouts(user: &ReachTask, analytic: &ReachTask, steps: &AtomicUsize, ff: bool) {
    let s = DVector::from_element(1, 0.2);
    for scale in [0.0, 50.0, 300.0] {
        let a = action(user, scale);
        let before = steps.load(Ordering::Relaxed);
        let mine = user.rollout(&mut user.worker().unwrap(), &s, &a).unwrap();
        let theirs = analytic
            .rollout(&mut analytic.worker().unwrap(), &s, &a)
            .unwrap();
        assert_eq!(
            steps.load(Ordering::Relaxed) - before,
            100,
            "scale {scale}, ff {ff}"
        );
        let worst = mine
            .tip
            .iter()
            .zip(&theirs.tip)
            .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-12,
            "scale {scale}, ff {ff}: tips {worst:e} m apart"
        );
        let reward_gap = (mine.evaluation.reward - theirs.evaluation.reward).abs();
        assert!(
            reward_gap <= 1e-12 * theirs.evaluation.reward.abs().max(1.0),
            "scale {scale}, ff {ff}: rewards {} and {}",
            mine.evaluation.reward,
            theirs.evaluation.reward
        );
    }
}

/// Training through the crate's run loop on the user's simulator: every episode runs on it, and
/// the learning curve is the analytic backend's to a relative 1e-9 (measured: 4e-16).
#[test]
fn a_user_simulator_trains_through_run_experiment() {
    let (built, steps) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
    let user = ReachTask::with_simulator(
        config(Backend::Rapier),
        euler_factory(built.clone(), steps.clone()),
    )
    .unwrap();
    let analytic = ReachTask::new(config(Backend::Analytic)).unwrap();
    let run = RunConfig {
        algorithm: Algorithm::from_label("hireps").unwrap(),
        options: 2,
        trials: 1,
        iterations: 3,
        samples: 40,
        ..RunConfig::default()
    };
    let task_json = serde_json::json!({ "simulator": user.simulator_name() });
    let (after_new, steps_new) = (built.load(Ordering::Relaxed), steps.load(Ordering::Relaxed));
    let mine = run_experiment(&user, &task_json, &run, &Output::default(), &NoObserver).unwrap();
    let theirs =
        run_experiment(&analytic, &task_json, &run, &Output::default(), &NoObserver).unwrap();
    assert!(
        built.load(Ordering::Relaxed) > after_new,
        "no simulator built"
    );
    // 40 new samples per iteration of 100 steps, plus the final diversity evaluation.
    let episodes = (steps.load(Ordering::Relaxed) - steps_new) / 100;
    assert!(
        episodes >= 3 * 40,
        "only {episodes} episodes on the user simulator"
    );
    let (a, b) = (&mine.trials[0].rows, &theirs.trials[0].rows);
    assert_eq!(a.len(), 3);
    for (x, y) in a.iter().zip(b) {
        let gap = (x.mean_reward - y.mean_reward).abs();
        assert!(
            gap <= 1e-9 * y.mean_reward.abs(),
            "iteration {}: mean rewards {} and {}",
            x.iteration,
            x.mean_reward,
            y.mean_reward
        );
    }
}

/// A kinematic simulator that puts the arm exactly on the reference position it is given: it
/// overrides tracking (no torques at all), as a backend with a native servo does.
struct PerfectTracker {
    chain: PlanarChain,
    dt: f64,
    q: Vec<f64>,
    qd: Vec<f64>,
    time: f64,
}

impl ArmPhysics for PerfectTracker {
    fn chain(&self) -> &PlanarChain {
        &self.chain
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()> {
        self.q = q0.to_vec();
        self.qd = qd0.to_vec();
        self.time = 0.0;
        Ok(())
    }
    fn step_torque(&mut self, _tau: &[f64]) -> Result<()> {
        Err(Error::Simulation {
            reason: "a kinematic arm takes no torques".into(),
        })
    }
    fn q(&self) -> &[f64] {
        &self.q
    }
    fn qd(&self) -> &[f64] {
        &self.qd
    }
    fn time(&self) -> f64 {
        self.time
    }
}

impl ArmSimulator for PerfectTracker {
    fn gains(&self) -> TrackingGains {
        TrackingGains::default()
    }
    fn set_gains(&mut self, _gains: TrackingGains) -> Result<()> {
        Ok(())
    }
    fn step_tracking(&mut self, reference: &JointReference<'_>) -> Result<()> {
        reference.check(self.q.len())?;
        self.q.copy_from_slice(reference.q);
        self.qd.copy_from_slice(reference.qd);
        self.time += self.dt;
        Ok(())
    }
    fn applied_torque(&self) -> &[f64] {
        &[]
    }
}

fn perfect_factory() -> SimulatorFactory {
    SimulatorFactory::new("perfect", |chain, sim| {
        Ok(Box::new(PerfectTracker {
            chain: chain.clone(),
            dt: sim.dt,
            q: vec![0.0; chain.dof()],
            qd: vec![0.0; chain.dof()],
            time: 0.0,
        }) as Box<dyn ArmSimulator>)
    })
}

/// With the perfect tracker the tip after step k is FK of the reference of step k, bit for bit,
/// and the via-point terms are computed from those tips.
#[test]
fn a_native_tracker_backend_puts_the_tip_at_the_references_fk() {
    let task = ReachTask::with_simulator(ReachTaskConfig::default(), perfect_factory()).unwrap();
    let mut worker = task.worker().unwrap();
    assert!(
        format!("{worker:?}").contains("PerfectTracker"),
        "{worker:?}"
    );
    let s = DVector::from_element(1, -0.3);
    let rollout = task
        .rollout(&mut worker, &s, &action(&task, 200.0))
        .unwrap();
    let trajectory = &worker.trajectory;
    assert_eq!(rollout.tip.len(), trajectory.steps() + 1);
    for k in 0..trajectory.steps() {
        let reference = trajectory.positions_at(k).unwrap();
        let fk = task.chain().tip_position(reference).unwrap();
        assert_eq!(rollout.tip[k + 1], fk, "step {k}");
    }
    let via = &task.config().via_points[0];
    let tip = rollout.tip[via.step];
    let nearest = via
        .points
        .iter()
        .map(|p| (tip[0] - p[0]).powi(2) + (tip[1] - p[1]).powi(2))
        .fold(f64::INFINITY, f64::min);
    assert_eq!(
        rollout.evaluation.terms[0].value,
        -task.config().via_point_weight * nearest
    );
}

/// A factory whose simulator does not fit the task is refused when the task is built, naming
/// what does not match.
#[test]
fn a_simulator_that_does_not_fit_is_a_typed_error() {
    let wrong_dt = SimulatorFactory::new("slow", |chain, sim| {
        let steps = Arc::new(AtomicUsize::new(0));
        let physics = EulerArm::new(chain, &sim.with_dt(2.0 * sim.dt), steps);
        Ok(
            Box::new(TrackedArm::new(physics, &sim.with_dt(2.0 * sim.dt))?)
                as Box<dyn ArmSimulator>,
        )
    });
    match ReachTask::with_simulator(ReachTaskConfig::default(), wrong_dt) {
        Err(Error::InvalidParameter { name: "dt", .. }) => {}
        other => panic!("expected a dt error, got {other:?}"),
    }
    let two_links = PlanarChain::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/rrbot_like.urdf"
    ))
    .unwrap();
    let wrong_arm = SimulatorFactory::new("other arm", move |_, sim| {
        let physics = EulerArm::new(&two_links, sim, Arc::default());
        Ok(Box::new(TrackedArm::new(physics, sim)?) as Box<dyn ArmSimulator>)
    });
    match ReachTask::with_simulator(ReachTaskConfig::default(), wrong_arm) {
        Err(Error::ShapeMismatch { expected, .. }) if expected == "3 entries" => {}
        other => panic!("expected a DoF mismatch, got {other:?}"),
    }
    // The tracker refuses a simulator stepping at another dt than it predicts over.
    let chain = PlanarChain::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/planar_3link.urdf"
    ))
    .unwrap();
    let sim = SimConfig::default();
    let physics = EulerArm::new(&chain, &sim.with_dt(0.02), Arc::default());
    assert!(matches!(
        TrackedArm::new(physics, &sim),
        Err(Error::InvalidParameter { name: "dt", .. })
    ));
}
