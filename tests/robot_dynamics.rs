//! Forward kinematics, inverse dynamics and the mass matrix against closed forms and identities.

use std::path::PathBuf;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::robot::{fk_json, ChainDynamics, PlanarChain};

fn robot(file: &str) -> PlanarChain {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("robots")
        .join(file);
    PlanarChain::from_urdf_file(path).unwrap()
}

fn random_q(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}

/// Link lengths of the robots in `robots/` (joint origins along x, plus the tip offset).
fn lengths(chain: &PlanarChain) -> Vec<f64> {
    let mut l: Vec<f64> = chain.joints()[1..].iter().map(|j| j.origin.x).collect();
    let tip = chain.tip_frame();
    l.push(tip.pose.x);
    l
}

#[test]
fn fk_matches_closed_form_for_every_robot() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for file in [
        "planar_2link.urdf",
        "planar_3link.urdf",
        "planar_5link.urdf",
    ] {
        let chain = robot(file);
        let l = lengths(&chain);
        let n = chain.dof();
        for trial in 0..50 {
            let q = if trial == 0 {
                vec![0.0; n]
            } else {
                random_q(&mut rng, n, 3.0)
            };
            let (mut x, mut y, mut angle) = (0.0, 0.0, 0.0);
            let frames = chain.frame_poses(&q).unwrap();
            for i in 0..n {
                angle += q[i];
                // Frame of link i+1 sits at the sum of the previous links.
                let f = frames.iter().find(|f| f.name == format!("link{}", i + 1));
                let f = f.unwrap();
                assert!((f.pose.x - x).abs() < 1e-9 && (f.pose.y - y).abs() < 1e-9);
                assert!((f.pose.theta - angle).abs() < 1e-9);
                x += l[i] * angle.cos();
                y += l[i] * angle.sin();
            }
            let tip = chain.tip_position(&q).unwrap();
            assert!(
                (tip[0] - x).abs() < 1e-9 && (tip[1] - y).abs() < 1e-9,
                "{file} q={q:?}"
            );
        }
    }
}

#[test]
fn fk_json_has_every_frame() {
    let chain = robot("planar_3link.urdf");
    let json = fk_json(&chain, &[0.0, std::f64::consts::FRAC_PI_2, 0.0]).unwrap();
    let frames = json["frames"].as_array().unwrap();
    let names: Vec<&str> = frames.iter().map(|f| f["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["base_link", "link1", "link2", "link3", "tip"]);
    let tip = &frames[4];
    assert!((tip["x"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!((tip["y"].as_f64().unwrap() - 2.0).abs() < 1e-12);
    assert!(fk_json(&chain, &[0.0]).is_err());
}

#[test]
fn rrbot_fk_in_its_xz_plane() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/rrbot_like.urdf");
    let chain = PlanarChain::from_urdf_file(path).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..20 {
        let q = random_q(&mut rng, 2, 3.0);
        // 3-D closed form: link2 at (0, 0.1, 1.95) turned about +y by q1; link3 0.9 up link2.
        // A rotation about +y by a maps z to (sin a, 0, cos a).
        let x3 = 0.9 * q[0].sin();
        let z3 = 1.95 + 0.9 * q[0].cos();
        let link3 = chain
            .frame_pose(&q, chain.frame_index("link3").unwrap())
            .unwrap();
        assert!((link3.x - x3).abs() < 1e-9 && (link3.y - z3).abs() < 1e-9);
        // Plane angles run from x towards z: a positive turn about +y is clockwise there.
        assert!((link3.theta + q[0] + q[1]).abs() < 1e-9);
    }
}

/// The mass matrix of three uniform 1 m, 1 kg rods (I = 1/12 about the CoM), derived by hand:
/// M33 = 1/3, M23 = 1/3 + c3/2, M22 = 5/3 + c3, M13 = 1/3 + c3/2 + c23/2,
/// M12 = 5/3 + 3c2/2 + c3 + c23/2, M11 = 4 + 3c2 + c3 + c23, with c23 = cos(q2 + q3).
fn closed_form_mass_matrix(q: &[f64]) -> [[f64; 3]; 3] {
    let (c2, c3, c23) = (q[1].cos(), q[2].cos(), (q[1] + q[2]).cos());
    let m11 = 4.0 + 3.0 * c2 + c3 + c23;
    let m12 = 5.0 / 3.0 + 1.5 * c2 + c3 + 0.5 * c23;
    let m13 = 1.0 / 3.0 + 0.5 * c3 + 0.5 * c23;
    let m22 = 5.0 / 3.0 + c3;
    let m23 = 1.0 / 3.0 + 0.5 * c3;
    let m33 = 1.0 / 3.0;
    [[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]]
}

#[test]
fn mass_matrix_of_the_3link_arm_matches_closed_form() {
    let chain = robot("planar_3link.urdf");
    let mut dynamics = ChainDynamics::new(&chain);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for trial in 0..50 {
        let q = if trial == 0 {
            vec![0.0; 3]
        } else {
            random_q(&mut rng, 3, 4.0)
        };
        let m = dynamics.mass_matrix(&q).unwrap();
        let expected = closed_form_mass_matrix(&q);
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (m[(i, j)] - expected[i][j]).abs() < 1e-9,
                    "M[{i}][{j}] at {q:?}: {} vs {}",
                    m[(i, j)],
                    expected[i][j]
                );
            }
        }
    }
}

/// Potential energy −Σ m g·c of the moving bodies.
fn potential(chain: &PlanarChain, q: &[f64], g: [f64; 2]) -> f64 {
    let poses = chain.body_poses(q).unwrap();
    chain
        .bodies()
        .iter()
        .zip(&poses)
        .skip(1)
        .map(|(b, p)| {
            let c = p.transform_point(b.inertia.com);
            -b.inertia.mass * (g[0] * c[0] + g[1] * c[1])
        })
        .sum()
}

#[test]
fn inverse_dynamics_is_consistent_with_m_c_g() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for file in [
        "planar_2link.urdf",
        "planar_3link.urdf",
        "planar_5link.urdf",
    ] {
        let chain = robot(file);
        let n = chain.dof();
        let mut dynamics = ChainDynamics::new(&chain);
        for _ in 0..20 {
            let q = random_q(&mut rng, n, 3.0);
            let qd = random_q(&mut rng, n, 2.0);
            let qdd = random_q(&mut rng, n, 5.0);
            let g = [rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0)];
            let mut tau = vec![0.0; n];
            dynamics
                .inverse_dynamics(&q, &qd, &qdd, g, &mut tau)
                .unwrap();
            let m = dynamics.mass_matrix(&q).unwrap();
            let mut h = vec![0.0; n];
            dynamics.bias_forces(&q, &qd, g, &mut h).unwrap();
            let mut gravity = vec![0.0; n];
            dynamics
                .bias_forces(&q, &vec![0.0; n], g, &mut gravity)
                .unwrap();
            let mut coriolis = vec![0.0; n];
            dynamics
                .bias_forces(&q, &qd, [0.0, 0.0], &mut coriolis)
                .unwrap();
            for i in 0..n {
                let mqdd: f64 = (0..n).map(|j| m[(i, j)] * qdd[j]).sum();
                assert!((tau[i] - mqdd - h[i]).abs() < 1e-9, "{file}: ID = M q̈ + h");
                assert!((h[i] - gravity[i] - coriolis[i]).abs() < 1e-9);
                // Gravity torque is the gradient of the potential energy.
                let eps = 1e-6;
                let mut qp = q.clone();
                qp[i] += eps;
                let mut qm = q.clone();
                qm[i] -= eps;
                let grad = (potential(&chain, &qp, g) - potential(&chain, &qm, g)) / (2.0 * eps);
                assert!((gravity[i] - grad).abs() < 1e-6, "{file}: g = dV/dq");
            }
            // Coriolis: q̇ᵀ C q̇ = ½ q̇ᵀ Ṁ q̇ (passivity), Ṁ by central differences along q̇.
            let eps = 1e-6;
            let qp: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + eps * b).collect();
            let qm: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a - eps * b).collect();
            let mdot = (dynamics.mass_matrix(&qp).unwrap() - dynamics.mass_matrix(&qm).unwrap())
                / (2.0 * eps);
            let qdv = nalgebra::DVector::from_vec(qd.clone());
            let half = 0.5 * qdv.dot(&(&mdot * &qdv));
            let cq: f64 = coriolis.iter().zip(&qd).map(|(c, v)| c * v).sum();
            assert!((cq - half).abs() < 1e-6, "{file}: {cq} vs {half}");
        }
    }
}

#[test]
fn forward_dynamics_inverts_inverse_dynamics() {
    let chain = robot("planar_5link.urdf");
    let mut dynamics = ChainDynamics::new(&chain);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let q = random_q(&mut rng, 5, 3.0);
    let qd = random_q(&mut rng, 5, 2.0);
    let qdd = random_q(&mut rng, 5, 5.0);
    let g = [0.0, -9.81];
    let mut tau = vec![0.0; 5];
    dynamics
        .inverse_dynamics(&q, &qd, &qdd, g, &mut tau)
        .unwrap();
    let mut back = vec![0.0; 5];
    dynamics
        .forward_dynamics(&q, &qd, &tau, g, &mut back)
        .unwrap();
    for i in 0..5 {
        assert!((back[i] - qdd[i]).abs() < 1e-9);
    }
    assert!(dynamics
        .inverse_dynamics(&q, &qd, &qdd[..2], g, &mut tau)
        .is_err());
}

#[test]
fn passive_integration_conserves_energy_to_first_order() {
    let chain = robot("planar_3link.urdf");
    let mut dynamics = ChainDynamics::new(&chain);
    let g = [0.0, -9.81];
    let energy = |d: &mut ChainDynamics, q: &[f64], qd: &[f64]| {
        let m = d.mass_matrix(q).unwrap();
        let v = nalgebra::DVector::from_column_slice(qd);
        0.5 * v.dot(&(&m * &v)) + potential(&chain, q, g)
    };
    let mut drift = Vec::new();
    for dt in [1e-3, 5e-4] {
        let (mut q, mut qd) = (vec![0.3, -0.4, 0.5], vec![0.0; 3]);
        let e0 = energy(&mut dynamics, &q, &qd);
        let steps = (0.5 / dt) as usize;
        for _ in 0..steps {
            dynamics
                .step_semi_implicit(&mut q, &mut qd, &[0.0; 3], g, dt)
                .unwrap();
        }
        drift.push((energy(&mut dynamics, &q, &qd) - e0).abs());
    }
    assert!(drift[0] < 0.1, "energy drift {drift:?}");
    assert!(drift[1] < drift[0], "drift shrinks with dt: {drift:?}");
}
