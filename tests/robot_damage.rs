//! Damaged arms as URDF files (`versatile::robot::damage`): each damage against closed forms
//! (FK, mass matrix, gravity torque, the parallel-axis theorem), every bad input a typed error,
//! the output plain URDF; and the tip of an arm without a tip link placed at the end of its
//! geometry. The simulators on damaged arms: `robot_damage_sim.rs`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::robot::{damage_urdf, describe, ChainDynamics, Damage, JointKind, PlanarChain};
use versatile::Error;

#[path = "support/damaged_arms.rs"]
mod damaged_arms;

use damaged_arms::*;

/// Closed-form FK of a planar chain of hinges about z with links `l` along x from the origin:
/// the joint positions, then the tip.
fn chain_points(q: &[f64], l: &[f64]) -> Vec<[f64; 2]> {
    let (mut x, mut y, mut a) = (0.0, 0.0, 0.0);
    let mut points = vec![[0.0, 0.0]];
    for (qi, li) in q.iter().zip(l) {
        a += qi;
        x += li * a.cos();
        y += li * a.sin();
        points.push([x, y]);
    }
    points
}

fn assert_close(a: [f64; 2], b: [f64; 2], tol: f64, what: &str) {
    assert!(
        (a[0] - b[0]).abs() < tol && (a[1] - b[1]).abs() < tol,
        "{what}: {a:?} vs {b:?}"
    );
}

// --- the tip from geometry ---

/// The far end of `wrist_link`'s visual cylinder in `tests/data/ros_3link_no_tip.urdf`, in the
/// link frame: centre (0.5, 0, 0) plus half the length along the cylinder's z axis turned by
/// rpy = (1.57, 0, 1.57), i.e. Rz(ψ) Rx(φ) z = (sin ψ sin φ, −cos ψ sin φ, cos φ).
fn ros_wrist_end(half_length: f64, centre: f64) -> [f64; 2] {
    let (phi, psi) = (1.57_f64, 1.57_f64);
    [
        centre + half_length * psi.sin() * phi.sin(),
        -half_length * psi.cos() * phi.sin(),
    ]
}

/// Closed-form FK of the ROS-style arm: 1 m links, the tip `end` (link frame) on the third.
fn ros_tip(q: &[f64], end: [f64; 2]) -> [f64; 2] {
    let (a1, a2, a3) = (q[0], q[0] + q[1], q[0] + q[1] + q[2]);
    [
        a1.cos() + a2.cos() + a3.cos() * end[0] - a3.sin() * end[1],
        a1.sin() + a2.sin() + a3.sin() * end[0] + a3.cos() * end[1],
    ]
}

#[test]
fn an_arm_without_a_tip_link_gets_its_tip_at_the_end_of_the_last_links_geometry() {
    let chain = PlanarChain::from_urdf_file(manifest("tests/data/ros_3link_no_tip.urdf")).unwrap();
    assert_eq!(chain.tip_frame().name, "wrist_link_end");
    assert!(
        chain
            .notes()
            .iter()
            .any(|n| n.contains("wrist_link_end") && n.contains("visual")),
        "{:?}",
        chain.notes()
    );
    // The visual (1 m) is used, not the longer collision (1.2 m).
    let end = ros_wrist_end(0.5, 0.5);
    assert!(
        (end[0] - 1.0).abs() < 1e-6 && end[1].abs() < 1e-3,
        "{end:?}"
    );
    let mut state = 12345_u64;
    let mut uniform = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 8.0 - 4.0
    };
    for trial in 0..20 {
        let q = if trial == 0 {
            [0.0; 3]
        } else {
            [uniform(), uniform(), uniform()]
        };
        let tip = chain.tip_position(&q).unwrap();
        let expected = ros_tip(&q, end);
        assert!(
            (tip[0] - expected[0]).abs() < 1e-12 && (tip[1] - expected[1]).abs() < 1e-12,
            "q {q:?}: tip {tip:?}, closed form {expected:?}"
        );
    }
    // Without the visual, the collision cylinder (1.2 m, centred at 0.6) marks the end.
    let text = std::fs::read_to_string(manifest("tests/data/ros_3link_no_tip.urdf")).unwrap();
    let last_visual = text.rfind("<visual>").unwrap();
    let end_visual = text.rfind("</visual>").unwrap() + "</visual>".len();
    let collision_only = format!("{}{}", &text[..last_visual], &text[end_visual..]);
    let chain = PlanarChain::from_urdf_str(&collision_only).unwrap();
    assert_eq!(chain.tip_frame().name, "wrist_link_end");
    let tip = chain.tip_position(&[0.0; 3]).unwrap();
    let end = ros_wrist_end(0.6, 0.6);
    assert!((tip[0] - 2.0 - end[0]).abs() < 1e-12 && (tip[1] - end[1]).abs() < 1e-12);
    assert!(chain.notes().iter().any(|n| n.contains("collision")));
}

#[test]
fn arms_with_a_tip_link_or_no_geometry_keep_their_tip() {
    for file in [
        "robots/planar_2link.urdf",
        "robots/planar_3link.urdf",
        "robots/planar_5link.urdf",
    ] {
        let chain = PlanarChain::from_urdf_file(manifest(file)).unwrap();
        assert_eq!(chain.tip_frame().name, "tip", "{file}");
        assert!(chain.frames().iter().all(|f| !f.name.ends_with("_end")));
    }
    // `hand` has no geometry: its frame stays the tip.
    let chain =
        PlanarChain::from_urdf_file(manifest("tests/data/ros_3link_continuous.urdf")).unwrap();
    assert_eq!(chain.tip_frame().name, "hand");
}

// --- the damages ---

#[test]
fn no_damage_round_trips_every_arm_exactly() {
    for file in [
        "robots/planar_2link.urdf",
        "robots/planar_3link.urdf",
        "robots/planar_5link.urdf",
        "tests/data/ros_3link_continuous.urdf",
        "tests/data/ros_3link_no_tip.urdf",
        "tests/data/rrbot_like.urdf",
        "tests/data/locked_wrist_3link.urdf",
    ] {
        let original = intact(file);
        let out = damaged(file, &[]);
        let chain = &out.chain;
        assert_eq!(chain.joints(), original.joints(), "{file}");
        assert_eq!(chain.bodies(), original.bodies(), "{file}");
        assert_eq!(chain.frames(), original.frames(), "{file}");
        assert_eq!(chain.plane(), original.plane(), "{file}");
        assert_eq!(chain.tip_frame(), original.tip_frame(), "{file}");
        assert!(out.changes.is_empty());
        assert!(out.urdf.contains("damages applied in this order: none"));
    }
}

#[test]
fn lock_collapses_the_limits_and_keeps_the_dof() {
    let out = damaged(ARM, &[lock("joint2", 0.5)]);
    let chain = &out.chain;
    assert_eq!(chain.dof(), 3);
    let limits = chain.joints()[1].limits;
    assert_eq!((limits.lower, limits.upper), (0.5, 0.5));
    assert_eq!(chain.joints()[0].limits, intact(ARM).joints()[0].limits);
    assert_eq!(out.changes.len(), 1);
    assert!(out.changes[0].contains("[0.5, 0.5]"), "{:?}", out.changes);
    // A continuous joint becomes a revolute one, at any finite angle.
    let out = damaged(
        "tests/data/ros_3link_continuous.urdf",
        &[lock("elbow", -7.0)],
    );
    let elbow = &out.chain.joints()[1];
    assert_eq!(elbow.kind, JointKind::Revolute);
    assert_eq!((elbow.limits.lower, elbow.limits.upper), (-7.0, -7.0));
    // A second lock of one joint replaces the first (damages apply in order).
    let out = damaged(ARM, &[lock("joint2", 0.5), lock("joint2", -0.25)]);
    let limits = out.chain.joints()[1].limits;
    assert_eq!((limits.lower, limits.upper), (-0.25, -0.25));
}

#[test]
fn offset_shifts_the_zero_of_the_joint() {
    let delta = 0.3;
    let chain = damaged(ARM, &[offset("joint2", delta)]).chain;
    assert_eq!(chain.joints()[1].limits, intact(ARM).joints()[1].limits);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        let q = random_q(&mut rng);
        let physical = [q[0], q[1] + delta, q[2]];
        let expected = chain_points(&physical, &[1.0, 1.0, 1.0]);
        assert_close(chain.tip_position(&q).unwrap(), expected[3], 1e-12, "tip");
        let theta = chain.tip_pose(&q).unwrap().theta;
        assert!((theta - (q[0] + q[1] + q[2] + delta)).abs() < 1e-12);
    }
    // On an arm turning about −y (axis sign −1, a vertical plane) the physical angle is still
    // q + RAD: the damaged arm at q is the intact arm at q + RAD on that joint.
    let file = "tests/data/rrbot_like.urdf";
    let original = intact(file);
    let chain = damaged(file, &[offset("joint2", -0.8)]).chain;
    for _ in 0..20 {
        let q = [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)];
        let shifted = [q[0], q[1] - 0.8];
        assert_close(
            chain.tip_position(&q).unwrap(),
            original.tip_position(&shifted).unwrap(),
            1e-12,
            "rrbot tip",
        );
    }
}

#[test]
fn scale_link_scales_its_length_centre_of_mass_geometry_and_inertia() {
    let f = 1.5;
    // FK: the second link is 1.5 m long.
    let out = damaged(ARM, &[scale("link2", f)]);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for _ in 0..20 {
        let q = random_q(&mut rng);
        let expected = chain_points(&q, &[1.0, f, 1.0]);
        assert_close(
            out.chain.tip_position(&q).unwrap(),
            expected[3],
            1e-12,
            "tip",
        );
    }
    let robot = urdf_rs::read_from_string(&out.urdf).unwrap();
    let link2 = robot.links.iter().find(|l| l.name == "link2").unwrap();
    assert_eq!(link2.visual[0].origin.xyz.0, [0.75, 0.0, 0.0]);
    match link2.visual[0].geometry {
        urdf_rs::Geometry::Cylinder { length, radius } => {
            assert_eq!((length, radius), (f, 0.03));
        }
        ref other => panic!("{other:?}"),
    }
    // Dynamics: a 1 kg rod of length F about its end, M₃₃ = m F²/12 + m (F/2)² = m F²/3, and
    // the torque that holds it against gravity, m g (F/2) cos(θ₁ + θ₂ + θ₃).
    let chain = damaged(ARM, &[scale("link3", f)]).chain;
    let body = &chain.bodies()[3];
    assert_eq!((body.inertia.mass, body.inertia.com), (1.0, [0.75, 0.0]));
    let mut dynamics = ChainDynamics::new(&chain);
    for _ in 0..10 {
        let q = random_q(&mut rng);
        let m = dynamics.mass_matrix(&q).unwrap();
        assert!((m[(2, 2)] - f * f / 3.0).abs() < 1e-12, "{}", m[(2, 2)]);
        let mut tau = [0.0; 3];
        dynamics
            .inverse_dynamics(&q, &[0.0; 3], &[0.0; 3], [0.0, -G], &mut tau)
            .unwrap();
        let hold = G * (f / 2.0) * (q[0] + q[1] + q[2]).cos();
        assert!((tau[2] - hold).abs() < 1e-9, "{} vs {hold}", tau[2]);
    }
}

/// The tip Jacobian of `chain` at `q` by the planar closed form: column i is the tip's offset
/// from joint i turned by 90°.
fn tip_jacobian(chain: &PlanarChain, q: &[f64]) -> Vec<[f64; 2]> {
    let tip = chain.tip_position(q).unwrap();
    let bodies = chain.body_poses(q).unwrap();
    (0..chain.dof())
        .map(|i| {
            let joint = bodies[i].compose(&chain.joints()[i].origin);
            [-(tip[1] - joint.y), tip[0] - joint.x]
        })
        .collect()
}

/// A point mass p at the tip adds p JᵀJ to the mass matrix and p g J_yᵀ to the torque that
/// holds the arm (its potential is p g y_tip).
fn assert_payload_at_tip(original: &PlanarChain, chain: &PlanarChain, p: f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let n = chain.dof();
    let (mut before, mut after) = (ChainDynamics::new(original), ChainDynamics::new(chain));
    for _ in 0..10 {
        let q = random_q(&mut rng);
        let j = tip_jacobian(original, &q);
        let (m0, m1) = (
            before.mass_matrix(&q).unwrap(),
            after.mass_matrix(&q).unwrap(),
        );
        let (mut t0, mut t1) = ([0.0; 3], [0.0; 3]);
        let zero = [0.0; 3];
        before
            .inverse_dynamics(&q, &zero, &zero, [0.0, -G], &mut t0)
            .unwrap();
        after
            .inverse_dynamics(&q, &zero, &zero, [0.0, -G], &mut t1)
            .unwrap();
        for r in 0..n {
            for c in 0..n {
                let expected = p * (j[r][0] * j[c][0] + j[r][1] * j[c][1]);
                let got = m1[(r, c)] - m0[(r, c)];
                assert!(
                    (got - expected).abs() < 1e-9,
                    "ΔM[{r},{c}] {got} vs {expected}"
                );
            }
            let expected = p * G * j[r][1];
            assert!((t1[r] - t0[r] - expected).abs() < 1e-9, "Δτ[{r}]");
        }
    }
}

#[test]
fn payload_adds_a_point_mass_at_the_end_of_the_link() {
    let p = 0.7;
    let original = intact(ARM);
    let out = damaged(ARM, &[payload("link3", p)]);
    // At the end of link 3 (distance 1 from joint 3): M₃₃ grows by p · 1².
    let mut dynamics = ChainDynamics::new(&out.chain);
    let m = dynamics.mass_matrix(&[0.3, -1.0, 2.0]).unwrap();
    assert!((m[(2, 2)] - (1.0 / 3.0 + p)).abs() < 1e-12, "{}", m[(2, 2)]);
    assert_payload_at_tip(&original, &out.chain, p);
    // The link's inertial, by the parallel-axis theorem: c = (0.5 + p)/(1 + p),
    // I = 1/12 + (0.5 − c)² + p (1 − c)².
    let body = &out.chain.bodies()[3].inertia;
    let c = (0.5 + p) / (1.0 + p);
    assert!((body.mass - (1.0 + p)).abs() < 1e-15);
    assert!((body.com[0] - c).abs() < 1e-15 && body.com[1] == 0.0);
    let i = 1.0 / 12.0 + (0.5 - c).powi(2) + p * (1.0 - c).powi(2);
    assert!((body.inertia - i).abs() < 1e-15);
    assert!(out.changes[0].contains("tip_joint"), "{:?}", out.changes);
    // On a link with no child the end is the far end of its geometry: the ROS arm's
    // `wrist_link`, whose tip frame is there too.
    let file = "tests/data/ros_3link_no_tip.urdf";
    let out = damaged(file, &[payload("wrist_link", p)]);
    assert_eq!(out.chain.tip_frame().name, "wrist_link_end");
    assert_payload_at_tip(&intact(file), &out.chain, p);
    assert!(
        out.changes[0].contains("visual geometry"),
        "{:?}",
        out.changes
    );
}

#[test]
fn bad_damages_are_typed_errors_naming_what_is_wrong() {
    let name_err = |d: Damage, what: &str, name: &str| match damage(ARM, std::slice::from_ref(&d)) {
        Err(Error::UnknownName { what: w, name: n }) => assert_eq!((w, n.as_str()), (what, name)),
        other => panic!("{d:?}: {other:?}"),
    };
    name_err(lock("elbow", 0.0), "joint", "elbow");
    name_err(offset("tip_joint", 0.1), "moving joint", "tip_joint");
    name_err(weaken("nope", 0.5), "joint", "nope");
    name_err(scale("link9", 2.0), "link", "link9");
    name_err(payload("hand", 1.0), "link", "hand");
    let invalid = |d: Damage, flag: &str| match damage(ARM, std::slice::from_ref(&d)) {
        Err(Error::InvalidParameter { name, value, .. }) => {
            assert_eq!(name, flag, "{d:?}");
            assert!(value.starts_with(d.target()), "{value}");
        }
        other => panic!("{d:?}: {other:?}"),
    };
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        invalid(scale("link2", bad), "scale-link");
        invalid(weaken("joint2", bad), "weaken");
        invalid(payload("link3", bad), "payload");
    }
    for bad in [f64::NAN, f64::NEG_INFINITY] {
        invalid(lock("joint2", bad), "lock");
        invalid(offset("joint2", bad), "offset");
    }
    match damage(ARM, &[lock("joint2", 3.2)]) {
        Err(e @ Error::LockOutsideLimits { .. }) => {
            let Error::LockOutsideLimits {
                ref joint,
                angle,
                lower,
                upper,
            } = e
            else {
                unreachable!()
            };
            assert_eq!(
                (joint.as_str(), angle, lower, upper),
                ("joint2", 3.2, -3.1, 3.1)
            );
            let text = e.to_string();
            assert!(text.contains("joint2") && text.contains("3.2") && text.contains("-3.1"));
        }
        other => panic!("{other:?}"),
    }
    // The limits that count are the original ones, even after a lock.
    assert!(damage(ARM, &[lock("joint2", 0.5), lock("joint2", 3.0)]).is_ok());
    match damage(
        "tests/data/ros_3link_continuous.urdf",
        &[weaken("shoulder", 0.5)],
    ) {
        Err(Error::NoEffortLimit { joint, effort }) => {
            assert_eq!((joint.as_str(), effort), ("shoulder", 0.0));
        }
        other => panic!("{other:?}"),
    }
    // `hand` has no child and no geometry: its end is unknown.
    match damage(
        "tests/data/ros_3link_continuous.urdf",
        &[payload("hand", 1.0)],
    ) {
        Err(Error::InvalidParameter { name, reason, .. }) => {
            assert_eq!(name, "payload");
            assert!(reason.contains("hand"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    // A damage that makes the chain unloadable gives the loader's own error.
    match damage(ARM, &[scale("link1", 2e6)]) {
        Err(Error::InvalidOrigin { joint, .. }) => assert_eq!(joint, "joint2"),
        other => panic!("{other:?}"),
    }
    match damage(ARM, &[weaken("joint3", 1e3)]) {
        Err(Error::InvalidLimit { joint, .. }) => assert_eq!(joint, "joint3"),
        other => panic!("{other:?}"),
    }
    // So does an input the loader rejects.
    assert!(matches!(
        damage_urdf("<robot name=\"x\">", "broken.urdf", &[]),
        Err(Error::Urdf { path, .. }) if path == "broken.urdf"
    ));
}

#[test]
fn the_damaged_urdf_loads_inspects_and_records_its_damages() {
    let damages = [
        lock("joint2", 0.5),
        offset("joint1", 0.1),
        scale("link3", 1.2),
        weaken("joint3", 0.5),
        payload("link3", 0.3),
    ];
    let out = damaged(ARM, &damages);
    assert_eq!(out.changes.len(), damages.len());
    for (change, d) in out.changes.iter().zip(&damages) {
        assert!(change.starts_with(&d.to_string()), "{change}");
    }
    // The provenance comment, near the top, lists them in order.
    let head: String = out.urdf.lines().take(3).collect::<Vec<_>>().join("\n");
    assert!(
        head.contains("<!--")
            && head.contains("robots/planar_3link.urdf")
            && head.contains(
                "lock joint2=0.5; offset joint1=0.1; scale-link link3=1.2; weaken joint3=0.5; \
                 payload link3=0.3"
            ),
        "{head}"
    );
    // Plain URDF: it loads like any other, to the chain returned.
    let reloaded = PlanarChain::from_urdf_str(&out.urdf).unwrap();
    assert_eq!(reloaded.joints(), out.chain.joints());
    assert_eq!(reloaded.bodies(), out.chain.bodies());
    let text = describe(&reloaded);
    assert!(text.contains("limits [0.5, 0.5] rad"), "{text}");
    assert!(text.contains("effort 5000 N·m"), "{text}");
    assert!((reloaded.joints()[0].origin.theta - 0.1).abs() < 1e-15);
}
