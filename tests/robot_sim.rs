//! The two simulators: rapier poses against FK, free swing against the analytic integrator,
//! tracking accuracy, limits, determinism and the passive CSV.

use std::path::PathBuf;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::robot::{
    make_simulator, simulate_csv, write_simulation_csv, AnalyticArm, ArmPhysics, ArmSimulator,
    Backend, JointLimits, JointReference, PlanarChain, RapierArm, SimConfig, TrackingGains,
    MAX_SIMULATION_STEPS,
};
use versatile::Error;

fn robot(file: &str) -> PlanarChain {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("robots")
        .join(file);
    PlanarChain::from_urdf_file(path).unwrap()
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

#[test]
fn rapier_link_poses_match_fk() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for file in [
        "planar_2link.urdf",
        "planar_3link.urdf",
        "planar_5link.urdf",
    ] {
        let chain = robot(file);
        let n = chain.dof();
        let config = SimConfig::default().with_gravity([0.0, -9.81, 0.0]);
        let mut arm = RapierArm::new(&chain, &config).unwrap();
        for _ in 0..5 {
            let q0: Vec<f64> = (0..n).map(|_| rng.random_range(-3.0..3.0)).collect();
            arm.reset(&q0, &vec![0.0; n]).unwrap();
            for (a, b) in arm.q().iter().zip(&q0) {
                assert!((a - b).abs() < 1e-6, "{file}: reset sets q");
            }
            // After a reset and after a few passive steps, rapier's bodies sit where FK says.
            for steps in [0, 7] {
                for _ in 0..steps {
                    arm.step_passive().unwrap();
                }
                let fk = chain.body_poses(arm.q()).unwrap();
                let rapier = arm.body_poses().unwrap();
                for (k, (f, r)) in fk.iter().zip(&rapier).enumerate() {
                    assert!(
                        (f.x - r.x).abs() < 1e-4
                            && (f.y - r.y).abs() < 1e-4
                            && wrap(f.theta - r.theta).abs() < 1e-4,
                        "{file} body {k}: fk {f:?} rapier {r:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn initial_velocity_is_honoured_by_both_backends() {
    let chain = robot("planar_3link.urdf");
    for backend in [Backend::Rapier, Backend::Analytic] {
        let mut sim = make_simulator(&chain, &SimConfig::default().with_backend(backend)).unwrap();
        sim.reset(&[0.0; 3], &[1.0, 0.0, 0.0]).unwrap();
        for _ in 0..10 {
            sim.step_passive().unwrap();
        }
        // No gravity, no damping: a rigid rotation of the whole arm at 1 rad/s.
        assert!((sim.q()[0] - 0.1).abs() < 1e-5, "{backend}: {:?}", sim.q());
        assert!(sim.q()[1].abs() < 1e-5 && sim.q()[2].abs() < 1e-5);
        assert!((sim.time() - 0.1).abs() < 1e-12);
        // Rapier's default 0.1 N·m·s/rad multibody damping must be gone (URDF damping is 0):
        // it would cost about 1 % of the speed per second here.
        for _ in 0..190 {
            sim.step_passive().unwrap();
        }
        assert!(
            (sim.qd()[0] - 1.0).abs() < 1e-4,
            "{backend}: {:?}",
            sim.qd()
        );
    }
}

/// Largest joint-angle difference between rapier and the analytic integrator over a 1 s swing.
fn swing_error(chain: &PlanarChain, dt: f64) -> f64 {
    let config = SimConfig::default()
        .with_dt(dt)
        .with_gravity([0.0, -9.81, 0.0]);
    let mut rapier = make_simulator(chain, &config.with_backend(Backend::Rapier)).unwrap();
    let mut analytic = make_simulator(chain, &config.with_backend(Backend::Analytic)).unwrap();
    let q0 = [-0.6, 0.4, 0.3];
    rapier.reset(&q0, &[0.0; 3]).unwrap();
    analytic.reset(&q0, &[0.0; 3]).unwrap();
    let mut worst: f64 = 0.0;
    for _ in 0..(1.0 / dt).round() as usize {
        rapier.step_passive().unwrap();
        analytic.step_passive().unwrap();
        for (a, b) in rapier.q().iter().zip(analytic.q()) {
            worst = worst.max((a - b).abs());
        }
    }
    worst
}

#[test]
fn free_swing_rapier_agrees_with_analytic_and_converges() {
    let chain = robot("planar_3link.urdf");
    let errors: Vec<f64> = [0.01, 0.005, 0.0025]
        .iter()
        .map(|&dt| swing_error(&chain, dt))
        .collect();
    eprintln!("free swing max |Δq| for dt = 10, 5, 2.5 ms: {errors:?}");
    assert!(errors[0] < 0.1, "bounded: {errors:?}");
    assert!(
        errors[1] < 0.8 * errors[0] && errors[2] < 0.8 * errors[1],
        "shrinks: {errors:?}"
    );
}

#[test]
fn damped_rrbot_swings_alike_on_both_backends() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/rrbot_like.urdf");
    let chain = PlanarChain::from_urdf_file(path).unwrap();
    let config = SimConfig::default()
        .with_dt(0.002)
        .with_gravity([0.0, 0.0, -9.81]);
    let mut sims: Vec<Box<dyn ArmSimulator>> = [Backend::Rapier, Backend::Analytic]
        .iter()
        .map(|&b| make_simulator(&chain, &config.with_backend(b)).unwrap())
        .collect();
    for sim in &mut sims {
        sim.reset(&[0.5, 0.0], &[0.0, 0.0]).unwrap();
        for _ in 0..500 {
            sim.step_passive().unwrap();
        }
    }
    for i in 0..2 {
        assert!(
            (sims[0].q()[i] - sims[1].q()[i]).abs() < 0.05,
            "{:?} vs {:?}",
            sims[0].q(),
            sims[1].q()
        );
    }
}

/// Minimum-jerk move from `a` to `b` in 1 s: position, velocity, acceleration at `t`.
fn min_jerk(a: &[f64], b: &[f64], t: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let s = t.clamp(0.0, 1.0);
    let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    let v = 30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4);
    let acc = 60.0 * s - 180.0 * s.powi(2) + 120.0 * s.powi(3);
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| y - x).collect();
    (
        a.iter().zip(&d).map(|(x, d)| x + d * p).collect(),
        d.iter().map(|d| d * v).collect(),
        d.iter().map(|d| d * acc).collect(),
    )
}

/// RMS over joints and steps of q(t_{k+1}) − q_ref(t_{k+1}) for 100 steps of 10 ms.
fn tracking_rms(sim: &mut dyn ArmSimulator, from: &[f64], to: &[f64]) -> f64 {
    let dt = sim.dt();
    sim.reset(from, &vec![0.0; from.len()]).unwrap();
    let mut sum = 0.0;
    for k in 0..100 {
        let (q, qd, qdd) = min_jerk(from, to, k as f64 * dt);
        sim.step_tracking(&JointReference::new(&q, &qd, &qdd))
            .unwrap();
        let (next, _, _) = min_jerk(from, to, (k + 1) as f64 * dt);
        sum += sim
            .q()
            .iter()
            .zip(&next)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>();
    }
    (sum / (100 * from.len()) as f64).sqrt()
}

#[test]
fn tracking_is_accurate_with_feedforward_and_poor_without() {
    let chain = robot("planar_3link.urdf");
    let pi = std::f64::consts::PI;
    let (from, to) = ([pi, 0.0, 0.0], [pi - 1.0, 1.0, -1.0]);
    for gravity in [[0.0; 3], [0.0, -9.81, 0.0]] {
        for backend in [Backend::Rapier, Backend::Analytic] {
            let config = SimConfig::default()
                .with_backend(backend)
                .with_gravity(gravity);
            let mut sim = make_simulator(&chain, &config).unwrap();
            let rms = tracking_rms(sim.as_mut(), &from, &to);
            sim.set_gains(TrackingGains::default().with_feedforward(false))
                .unwrap();
            let rms_pd = tracking_rms(sim.as_mut(), &from, &to);
            eprintln!("{backend} gravity {gravity:?}: RMS PD+FF {rms:.2e}, PD alone {rms_pd:.2e}");
            assert!(rms < 5e-3, "{backend}: {rms}");
            assert!(rms_pd > 10.0 * rms, "{backend}: PD alone {rms_pd} vs {rms}");
        }
    }
}

#[test]
fn rapier_substeps_track_as_well() {
    let chain = robot("planar_3link.urdf");
    let config = SimConfig::default().with_substeps(4);
    let mut sim = make_simulator(&chain, &config).unwrap();
    let rms = tracking_rms(sim.as_mut(), &[3.0, 0.0, 0.0], &[2.0, 1.0, -1.0]);
    assert!(rms < 5e-3, "4 substeps: {rms}");
}

#[test]
fn rapier_episodes_are_deterministic_after_reset() {
    let chain = robot("planar_3link.urdf");
    let mut sim = make_simulator(&chain, &SimConfig::default()).unwrap();
    let (from, to) = ([3.0, 0.0, 0.0], [2.0, 0.5, -0.5]);
    let run = |sim: &mut dyn ArmSimulator| {
        tracking_rms(sim, &from, &to);
        sim.q().to_vec()
    };
    let first = run(sim.as_mut());
    let second = run(sim.as_mut());
    assert_eq!(first, second);
}

#[test]
fn effort_and_position_limits_hold_on_both_backends() {
    let mut chain = robot("planar_3link.urdf");
    let weak = JointLimits {
        lower: -0.5,
        upper: 0.5,
        effort: 5.0,
        velocity: 10.0,
    };
    chain.set_joint_limits("joint2", weak).unwrap();
    assert!(chain.set_joint_limits("nope", weak).is_err());
    let mut finals = Vec::new();
    for backend in [Backend::Rapier, Backend::Analytic] {
        let mut sim = make_simulator(&chain, &SimConfig::default().with_backend(backend)).unwrap();
        sim.reset(&[0.0; 3], &[0.0; 3]).unwrap();
        let mut range = (0.0_f64, 0.0_f64);
        for k in 0..100 {
            // Joint 2 is asked for 1.5 rad; its 5 N·m motor loses against the reaction of the
            // accelerating joint 1 and the arm drives it into its lower limit.
            let (q, qd, qdd) = min_jerk(&[0.0; 3], &[0.5, 1.5, 0.5], k as f64 * 0.01);
            sim.step_tracking(&JointReference::new(&q, &qd, &qdd))
                .unwrap();
            assert!(sim.applied_torque()[1].abs() <= 5.0 + 1e-9, "{backend}");
            range = (range.0.min(sim.q()[1]), range.1.max(sim.q()[1]));
        }
        assert!(
            range.0 > -0.5 - 0.02 && range.1 < 0.5 + 0.02,
            "{backend}: joint2 range {range:?}"
        );
        assert!(
            range.0 < -0.45,
            "{backend}: the limit was reached ({range:?})"
        );
        finals.push(sim.q().to_vec());
    }
    for i in 0..3 {
        assert!(
            (finals[0][i] - finals[1][i]).abs() < 0.05,
            "backends agree at a limit: {finals:?}"
        );
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let chain = robot("planar_3link.urdf");
    assert!(matches!(
        make_simulator(&chain, &SimConfig::default().with_dt(0.0)),
        Err(Error::InvalidParameter { name: "dt", .. })
    ));
    assert!(matches!(
        AnalyticArm::new(&chain, &SimConfig::default().with_substeps(0)),
        Err(Error::InvalidParameter {
            name: "substeps",
            ..
        })
    ));
    for backend in [Backend::Rapier, Backend::Analytic] {
        let mut sim = make_simulator(&chain, &SimConfig::default().with_backend(backend)).unwrap();
        assert!(matches!(
            sim.reset(&[0.0; 2], &[0.0; 3]),
            Err(Error::ShapeMismatch { what: "q0", .. })
        ));
        let short = [0.0; 2];
        let ok = [0.0; 3];
        assert!(sim
            .step_tracking(&JointReference::new(&ok, &short, &ok))
            .is_err());
        assert!(sim.step_torque(&short).is_err());
        assert!(sim
            .set_gains(TrackingGains::default().with_kp(-1.0))
            .is_err());
    }
    assert_eq!("analytic".parse::<Backend>().unwrap(), Backend::Analytic);
    assert!("mujoco".parse::<Backend>().is_err());
}

#[test]
fn simulate_csv_rows_and_header() {
    let chain = robot("planar_2link.urdf");
    for backend in [Backend::Rapier, Backend::Analytic] {
        let csv =
            simulate_csv(&chain, &[0.3, -0.2], [0.0, -9.81, 0.0], 0.01, 0.5, backend).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "t,q1,q2");
        assert_eq!(lines.len(), 1 + 51);
        assert!(lines[1].starts_with("0,0.3"));
        let last: Vec<f64> = lines[51].split(',').map(|x| x.parse().unwrap()).collect();
        assert!((last[0] - 0.5).abs() < 1e-9);
        assert!((last[1] - 0.3).abs() > 0.01, "the arm fell");
    }
    assert!(simulate_csv(&chain, &[0.0], [0.0; 3], 0.01, 1.0, Backend::Analytic).is_err());
    assert!(simulate_csv(&chain, &[0.0, 0.0], [0.0; 3], 0.01, -1.0, Backend::Analytic).is_err());
}

#[test]
fn simulation_csv_refuses_bad_input_before_running() {
    let chain = robot("planar_2link.urdf");
    let run = |q0: &[f64], gravity: [f64; 3], dt: f64, seconds: f64| {
        let mut out = Vec::new();
        let result = write_simulation_csv(
            &chain,
            q0,
            gravity,
            dt,
            seconds,
            Backend::Analytic,
            &mut out,
        );
        (result, out)
    };
    for (q0, gravity, dt, seconds) in [
        (vec![f64::NAN, 0.0], [0.0; 3], 0.01, 1.0),
        (vec![0.0, 0.0], [0.0, f64::INFINITY, 0.0], 0.01, 1.0),
        (vec![0.0, 0.0], [0.0; 3], 0.0, 1.0),
        (vec![0.0, 0.0], [0.0; 3], f64::NAN, 1.0),
        // 1e18 steps: refused at once, with the limit in the message.
        (vec![0.0, 0.0], [0.0; 3], 1e-9, 1e9),
    ] {
        let (result, out) = run(&q0, gravity, dt, seconds);
        let e = result.unwrap_err();
        assert!(matches!(e, Error::InvalidParameter { .. }), "{e}");
        assert!(out.is_empty(), "nothing written before the error");
    }
    let (result, _) = run(&[0.0, 0.0], [0.0; 3], 1e-9, 1e9);
    assert!(result
        .unwrap_err()
        .to_string()
        .contains(&MAX_SIMULATION_STEPS.to_string()));
    let (result, out) = run(&[0.3, 0.0], [0.0, -9.81, 0.0], 0.01, 0.05);
    assert_eq!(result.unwrap(), 5);
    assert_eq!(String::from_utf8(out).unwrap().lines().count(), 7);
}

#[test]
fn fk_json_rejects_non_finite_angles() {
    let chain = robot("planar_2link.urdf");
    for q in [[f64::NAN, 0.0], [0.0, f64::INFINITY]] {
        assert!(matches!(
            versatile::robot::fk_json(&chain, &q),
            Err(Error::InvalidParameter { name: "q", .. })
        ));
    }
}

#[test]
fn describe_reads_like_check_urdf() {
    let chain = robot("planar_3link.urdf");
    let text = versatile::robot::describe(&chain);
    assert!(text.starts_with("robot name is: planar_3link"));
    assert!(text.contains("root Link: base_link"));
    assert!(text.contains("joint 3: revolute `joint3` link2 -> link3"));
    assert!(text.contains("link `tip` merged into `link3`"));
    assert!(text.contains("mass 1 kg"));
}

#[test]
fn the_analytic_backend_stays_finite_for_an_absurd_reference() {
    // A DMP weight of ~1e4 asks for 1e4 rad/s²: the arm saturates, but the state stays finite.
    use versatile::robot::{make_simulator, Backend, JointReference, PlanarChain, SimConfig};
    let chain = PlanarChain::from_urdf_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/planar_3link.urdf"
    ))
    .unwrap();
    let mut sim = make_simulator(
        &chain,
        &SimConfig::default().with_backend(Backend::Analytic),
    )
    .unwrap();
    sim.reset(&[std::f64::consts::PI, 0.0, 0.0], &[0.0; 3])
        .unwrap();
    for k in 0..100 {
        let t = k as f64 * 0.01;
        let q = [1e3 * t * t, -1e3 * t * t, 1e3 * t * t];
        let qd = [2e3 * t, -2e3 * t, 2e3 * t];
        let qdd = [2e3, -2e3, 2e3];
        sim.step_tracking(&JointReference::new(&q, &qd, &qdd))
            .unwrap();
    }
    assert!(sim.q().iter().chain(sim.qd()).all(|v| v.is_finite()));
}
