//! URDF loader: the robots in `robots/`, ROS-style arms in `tests/data/`, and every rejection.

use std::path::PathBuf;

use versatile::robot::{JointKind, PlanarChain};
use versatile::Error;

fn manifest(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// A ROS-style test URDF from `tests/data/`, which must load unchanged.
fn ros_style(name: &str) -> PlanarChain {
    PlanarChain::from_urdf_file(manifest("tests/data").join(name))
        .expect("ROS-style URDF must load unchanged")
}

const ROD: &str = r#"<inertial><origin xyz="0.5 0 0"/><mass value="1"/>
  <inertia ixx="0" ixy="0" ixz="0" iyy="0.0833333333333333" iyz="0" izz="0.0833333333333333"/></inertial>"#;

fn link(name: &str) -> String {
    format!(r#"<link name="{name}">{ROD}</link>"#)
}

fn joint(name: &str, kind: &str, parent: &str, child: &str, extra: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>{extra}</joint>"#
    )
}

const AXIS_Z: &str = r#"<origin xyz="1 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/>"#;

/// base → j1 → l1 → j2 → l2, with `j2` described by `kind` and `extra`.
fn two_link(kind: &str, extra: &str) -> String {
    format!(
        r#"<robot name="t"><link name="base"/>{}{}{}{}</robot>"#,
        joint("j1", "revolute", "base", "l1", AXIS_Z),
        link("l1"),
        joint("j2", kind, "l1", "l2", extra),
        link("l2")
    )
}

fn load(text: &str) -> Result<PlanarChain, Error> {
    PlanarChain::from_urdf_str(text)
}

#[test]
fn robots_folder_loads_with_expected_structure() {
    for (file, dof, mass) in [
        ("planar_2link.urdf", 2, 2.2),
        ("planar_3link.urdf", 3, 3.0),
        ("planar_5link.urdf", 5, 5.4),
    ] {
        let chain = PlanarChain::from_urdf_file(manifest("robots").join(file)).unwrap();
        assert_eq!(chain.dof(), dof, "{file}");
        assert_eq!(chain.plane().normal, [0.0, 0.0, 1.0]);
        assert_eq!(chain.tip_frame().name, "tip");
        let total: f64 = chain.bodies().iter().map(|b| b.inertia.mass).sum();
        assert!((total - mass).abs() < 1e-12, "{file}: {total}");
        assert!(chain
            .joints()
            .iter()
            .all(|j| j.axis_sign == 1.0 && j.kind == JointKind::Revolute && j.damping == 0.0));
        assert_eq!(chain.bodies().last().unwrap().merged_links, vec!["tip"]);
    }
}

#[test]
fn planar_3link_matches_spec() {
    let chain = PlanarChain::from_urdf_file(manifest("robots/planar_3link.urdf")).unwrap();
    for body in &chain.bodies()[1..] {
        assert_eq!(body.inertia.mass, 1.0);
        assert_eq!(body.inertia.com, [0.5, 0.0]);
        assert!((body.inertia.inertia - 1.0 / 12.0).abs() < 1e-15);
    }
    let j = &chain.joints()[0];
    assert!(
        j.limits.lower < -3.64 && j.limits.upper > 3.64,
        "start q1 = pi + 0.5 inside"
    );
    assert_eq!(chain.gravity_in_plane([0.0, -9.81, 0.0]), [0.0, -9.81]);
}

#[test]
fn ros_style_3link_loads() {
    let chain = ros_style("ros_3link_continuous.urdf");
    assert_eq!(chain.dof(), 3);
    assert_eq!(chain.plane().normal, [0.0, 0.0, 1.0]);
    assert!(chain
        .joints()
        .iter()
        .all(|j| j.kind == JointKind::Continuous && j.limits.lower == f64::NEG_INFINITY));
    assert_eq!(chain.joints()[0].origin.x, 0.1);
    let masses: Vec<f64> = chain.bodies().iter().map(|b| b.inertia.mass).collect();
    assert_eq!(masses, vec![0.0, 2.0, 1.0, 1.0]);
    assert_eq!(chain.tip_frame().name, "hand");
}

#[test]
fn rrbot_like_loads_in_the_xz_plane() {
    let chain = ros_style("rrbot_like.urdf");
    assert_eq!(chain.dof(), 2);
    let plane = chain.plane();
    assert_eq!(plane.normal, [0.0, -1.0, 0.0]);
    assert_eq!(plane.u, [1.0, 0.0, 0.0]);
    assert_eq!(plane.v, [0.0, 0.0, 1.0]);
    assert!(chain
        .joints()
        .iter()
        .all(|j| j.axis_sign == -1.0 && j.damping == 0.7));
    // Gravity along -z lies in the plane: "down" in plane coordinates.
    assert_eq!(chain.gravity_in_plane([0.0, 0.0, -9.81]), [0.0, -9.81]);
    assert_eq!(chain.bodies()[0].merged_links, vec!["link1"]);
    assert!(chain
        .notes()
        .iter()
        .any(|n| n.contains("along the plane normal dropped")));
    let joint1 = &chain.joints()[0];
    assert!((joint1.origin.y - 1.95).abs() < 1e-12 && joint1.origin.x.abs() < 1e-12);
}

#[test]
fn inertial_rotation_and_fixed_merging_are_mass_correct() {
    // The rod's inertia is written in a frame pitched by 90°: its long axis is the inertial z,
    // so the inertia about the link's z is the inertial frame's I_xx.
    let rotated = r#"<inertial><origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/><mass value="2"/>
        <inertia ixx="0.3" ixy="0" ixz="0" iyy="0.3" iyz="0" izz="0.001"/></inertial>"#;
    let text = format!(
        r#"<robot name="t"><link name="base"/>{}<link name="l1">{rotated}</link>{}
           <link name="weight"><inertial><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.01"/></inertial></link></robot>"#,
        joint("j1", "continuous", "base", "l1", r#"<axis xyz="0 0 1"/>"#),
        joint("w", "fixed", "l1", "weight", r#"<origin xyz="1 0 0.3"/>"#),
    );
    let chain = load(&text).unwrap();
    let body = &chain.bodies()[1];
    assert_eq!(body.merged_links, vec!["weight"]);
    assert!((body.inertia.mass - 3.0).abs() < 1e-12);
    // CoM (2·0.5 + 1·1)/3; I = 0.3 + 2·(1/6)² + 0.01 + 1·(1/3)².
    assert!((body.inertia.com[0] - 2.0 / 3.0).abs() < 1e-12);
    let expected = 0.3 + 2.0 / 36.0 + 0.01 + 1.0 / 9.0;
    assert!((body.inertia.inertia - expected).abs() < 1e-9);
    assert_eq!(chain.tip_frame().name, "weight");
}

#[test]
fn axis_sign_and_yaw_are_mapped() {
    let text = two_link(
        "revolute",
        r#"<origin xyz="1 0 0.2" rpy="0 0 0.5"/><axis xyz="0 0 -2"/><limit lower="-1" upper="2" effort="0" velocity="1"/>"#,
    );
    let chain = load(&text).unwrap();
    let j2 = &chain.joints()[1];
    assert_eq!(j2.axis_sign, -1.0);
    assert!((j2.origin.theta - 0.5).abs() < 1e-12);
    assert_eq!(j2.limits.effort, f64::INFINITY, "effort 0 means unlimited");
    assert!(chain.notes().iter().any(|n| n.contains("effort 0")));
    let pose = chain.frame_pose(&[0.0, 0.3], 2).unwrap();
    assert!((pose.theta - (0.5 - 0.3)).abs() < 1e-12);
}

fn expect<T: std::fmt::Debug>(result: Result<T, Error>, check: impl Fn(&Error) -> bool) {
    match result {
        Err(e) if check(&e) => {
            // The message must name something useful.
            assert!(!e.to_string().is_empty());
        }
        other => panic!("unexpected result: {other:?}"),
    }
}

#[test]
fn rejects_non_parallel_axes() {
    let text = two_link(
        "revolute",
        r#"<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
    );
    expect(
        load(&text),
        |e| matches!(e, Error::NonParallelAxis { joint, .. } if joint == "j2"),
    );
}

#[test]
fn rejects_tilting_origin() {
    let text = two_link(
        "revolute",
        r#"<origin xyz="1 0 0" rpy="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
    );
    expect(
        load(&text),
        |e| matches!(e, Error::TiltedOrigin { joint, .. } if joint == "j2"),
    );
}

#[test]
fn rejects_omitted_and_zero_axis() {
    let text = two_link(
        "revolute",
        r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
    );
    expect(
        load(&text),
        |e| matches!(e, Error::MissingAxis { joint } if joint == "j2"),
    );
    let text = two_link("continuous", r#"<axis xyz="0 0 0"/>"#);
    expect(
        load(&text),
        |e| matches!(e, Error::InvalidAxis { joint, .. } if joint == "j2"),
    );
}

#[test]
fn rejects_unsupported_joint_types() {
    for kind in ["floating", "planar", "spherical", "prismatic"] {
        let text = two_link(
            kind,
            r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
        );
        expect(
            load(&text),
            |e| matches!(e, Error::UnsupportedJoint { joint, kind: k } if joint == "j2" && k == kind),
        );
    }
    let text = two_link("continuous", r#"<axis xyz="0 0 1"/><mimic joint="j1"/>"#);
    expect(
        load(&text),
        |e| matches!(e, Error::UnsupportedJoint { joint, .. } if joint == "j2"),
    );
}

#[test]
fn rejects_revolute_without_limit_and_bad_limits() {
    let text = two_link("revolute", r#"<axis xyz="0 0 1"/>"#);
    expect(
        load(&text),
        |e| matches!(e, Error::MissingLimit { joint } if joint == "j2"),
    );
    let text = two_link(
        "revolute",
        r#"<axis xyz="0 0 1"/><limit lower="1" upper="-1" effort="1" velocity="1"/>"#,
    );
    expect(
        load(&text),
        |e| matches!(e, Error::InvalidLimit { joint, .. } if joint == "j2"),
    );
    let text = two_link(
        "continuous",
        r#"<axis xyz="0 0 1"/><dynamics damping="-1"/>"#,
    );
    expect(
        load(&text),
        |e| matches!(e, Error::InvalidLimit { joint, .. } if joint == "j2"),
    );
}

#[test]
fn rejects_branches_loops_and_roots() {
    let branch = format!(
        r#"<robot name="t"><link name="base"/>{}{}{}{}{}{}</robot>"#,
        joint("j1", "revolute", "base", "l1", AXIS_Z),
        link("l1"),
        joint("a", "continuous", "l1", "l2", r#"<axis xyz="0 0 1"/>"#),
        link("l2"),
        joint("b", "continuous", "l1", "l3", r#"<axis xyz="0 0 1"/>"#),
        link("l3"),
    );
    expect(
        load(&branch),
        |e| matches!(e, Error::BranchedChain { link, joints } if link == "l1" && joints.len() == 2),
    );
    let two_parents = format!(
        r#"<robot name="t"><link name="base"/>{}{}{}{}</robot>"#,
        joint("j1", "revolute", "base", "l1", AXIS_Z),
        link("l1"),
        joint("j2", "revolute", "l1", "l1b", AXIS_Z),
        joint("j3", "revolute", "base", "l1b", AXIS_Z),
    ) + &link("l1b");
    let two_parents = two_parents.replace("</robot>", "") + "</robot>";
    expect(
        load(&two_parents),
        |e| matches!(e, Error::KinematicLoop { link } if link == "l1b"),
    );
    let two_roots = format!(
        r#"<robot name="t"><link name="base"/>{}{}{}</robot>"#,
        joint("j1", "revolute", "base", "l1", AXIS_Z),
        link("l1"),
        link("stray"),
    );
    expect(
        load(&two_roots),
        |e| matches!(e, Error::RootCount { roots } if roots.len() == 2),
    );
    let no_root = format!(
        r#"<robot name="t">{}{}{}{}</robot>"#,
        link("a"),
        link("b"),
        joint("ab", "revolute", "a", "b", AXIS_Z),
        joint("ba", "revolute", "b", "a", AXIS_Z),
    );
    expect(
        load(&no_root),
        |e| matches!(e, Error::RootCount { roots } if roots.is_empty()),
    );
    let unknown = format!(
        r#"<robot name="t"><link name="base"/>{}</robot>"#,
        joint("j1", "revolute", "base", "ghost", AXIS_Z),
    );
    expect(
        load(&unknown),
        |e| matches!(e, Error::UnknownLink { link, .. } if link == "ghost"),
    );
}

#[test]
fn rejects_massless_dof_and_bad_inertials() {
    let text = format!(
        r#"<robot name="t"><link name="base"/>{}{}{}<link name="l2"/></robot>"#,
        joint("j1", "revolute", "base", "l1", AXIS_Z),
        link("l1"),
        joint(
            "j2",
            "continuous",
            "l1",
            "l2",
            r#"<origin xyz="1 0 0"/><axis xyz="0 0 1"/>"#
        ),
    );
    expect(
        load(&text),
        |e| matches!(e, Error::MasslessDof { joint, links, problem } if joint == "j2" && links == &["l2"] && *problem == "no mass"),
    );
    // The message names the link without mass, not only the joint.
    let message = load(&text).unwrap_err().to_string();
    assert!(
        message.contains("\"l2\"") && message.contains("no mass"),
        "{message}"
    );
    let text = two_link("continuous", r#"<axis xyz="0 0 1"/>"#).replace(
        r#"<link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>"#,
        r#"<link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="-1"/>"#,
    );
    expect(
        load(&text),
        |e| matches!(e, Error::InvalidInertial { link, .. } if link == "l2"),
    );
    let fixed_only = r#"<robot name="t"><link name="a"/><link name="b"/>
        <joint name="f" type="fixed"><parent link="a"/><child link="b"/></joint></robot>"#;
    expect(load(fixed_only), |e| {
        matches!(e, Error::NoMovingJoint { .. })
    });
}

#[test]
fn rejects_unreadable_input() {
    expect(
        load("<robot name='t'><link name="),
        |e| matches!(e, Error::Urdf { path, .. } if path == "<string>"),
    );
    expect(load("not xml at all"), |e| matches!(e, Error::Urdf { .. }));
    expect(
        PlanarChain::from_urdf_file(manifest("robots/does_not_exist.urdf")),
        |e| matches!(e, Error::Urdf { path, .. } if path.ends_with("does_not_exist.urdf")),
    );
}

/// The planar 3-link arm of `robots/` with `from` replaced by `to` (once, or everywhere).
fn shipped_with(from: &str, to: &str, everywhere: bool) -> String {
    let text = std::fs::read_to_string(manifest("robots/planar_3link.urdf")).unwrap();
    assert!(text.contains(from), "{from}");
    if everywhere {
        text.replace(from, to)
    } else {
        text.replacen(from, to, 1)
    }
}

#[test]
fn rejects_non_finite_and_huge_numbers_naming_the_element() {
    let joint2_origin = r#"<origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1""#;
    for value in ["inf", "-inf", "nan", "1e300", "-2e6"] {
        let text = shipped_with(
            joint2_origin,
            &joint2_origin.replace(r#"xyz="1 0 0""#, &format!(r#"xyz="{value} 0 0""#)),
            false,
        );
        expect(
            load(&text),
            |e| matches!(e, Error::InvalidOrigin { joint, .. } if joint == "joint2"),
        );
        let text = shipped_with(
            joint2_origin,
            &joint2_origin.replace(r#"rpy="0 0 0""#, &format!(r#"rpy="0 0 {value}""#)),
            false,
        );
        expect(
            load(&text),
            |e| matches!(e, Error::InvalidOrigin { joint, .. } if joint == "joint2"),
        );
        let text = shipped_with(
            r#"<axis xyz="0 0 1"/>"#,
            &format!(r#"<axis xyz="0 0 {value}"/>"#),
            false,
        );
        expect(
            load(&text),
            |e| matches!(e, Error::InvalidAxis { joint, .. } if joint == "joint1"),
        );
        for attribute in ["lower", "upper", "effort", "velocity"] {
            let from = r#"<limit lower="-3.1" upper="3.1" effort="10000" velocity="100"/>"#;
            let to = from.replace(
                &format!(r#"{attribute}=""#),
                &format!(r#"{attribute}="{value}" x=""#),
            );
            let text = shipped_with(from, &to, false);
            expect(
                load(&text),
                |e| matches!(e, Error::InvalidLimit { joint, reason } if joint == "joint2" && reason.contains(attribute)),
            );
        }
        let text = shipped_with(
            r#"<dynamics damping="0" friction="0"/>"#,
            &format!(r#"<dynamics damping="{value}" friction="0"/>"#),
            false,
        );
        expect(
            load(&text),
            |e| matches!(e, Error::InvalidLimit { joint, .. } if joint == "joint1"),
        );
        for (from, to) in [
            (
                r#"<mass value="1"/>"#,
                format!(r#"<mass value="{value}"/>"#),
            ),
            (r#"izz="0.08333333333333333""#, format!(r#"izz="{value}""#)),
            (
                r#"<origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass"#,
                format!(
                    r#"<origin xyz="{value} 0 0" rpy="0 0 0"/>
      <mass"#
                ),
            ),
        ] {
            let text = shipped_with(from, &to, false);
            expect(
                load(&text),
                |e| matches!(e, Error::InvalidInertial { link, .. } if link == "link1"),
            );
        }
    }
    // The bound is on magnitude, and it is stated.
    let text = shipped_with(r#"<mass value="1"/>"#, r#"<mass value="1e300"/>"#, false);
    let message = load(&text).unwrap_err().to_string();
    assert!(
        message.contains("1e300") && message.contains("1e6"),
        "{message}"
    );
    let text = shipped_with(r#"<mass value="1"/>"#, r#"<mass value="1e5"/>"#, false);
    assert!(load(&text).is_ok(), "large but plausible values load");
}

#[test]
fn rejects_a_revolute_limit_without_lower_or_upper() {
    let from = r#"<limit lower="-3.1" upper="3.1" effort="10000" velocity="100"/>"#;
    for (to, missing) in [
        (r#"<limit effort="10000" velocity="100"/>"#, "lower"),
        (
            r#"<limit lower="-3.1" effort="10000" velocity="100"/>"#,
            "upper",
        ),
        (
            r#"<limit upper="3.1" effort="10000" velocity="100"/>"#,
            "lower",
        ),
    ] {
        let text = shipped_with(from, to, false);
        expect(
            load(&text),
            |e| matches!(e, Error::InvalidLimit { joint, reason } if joint == "joint2" && reason.contains(missing)),
        );
    }
    // A continuous joint needs no position bounds.
    let text = two_link(
        "continuous",
        r#"<axis xyz="0 0 1"/><limit effort="10" velocity="5"/>"#,
    );
    assert!(load(&text).is_ok());
}

#[test]
fn rejects_duplicate_names() {
    let text = shipped_with(r#"name="joint3""#, r#"name="joint2""#, false);
    expect(
        load(&text),
        |e| matches!(e, Error::DuplicateName { what: "joint", name } if name == "joint2"),
    );
    let text = shipped_with("</robot>", r#"<link name="tip"/></robot>"#, false);
    expect(
        load(&text),
        |e| matches!(e, Error::DuplicateName { what: "link", name } if name == "tip"),
    );
}

/// The reason of an [`Error::Urdf`] for `text`.
fn urdf_reason(text: &str) -> String {
    match load(text) {
        Err(Error::Urdf { reason, .. }) => reason,
        other => panic!("expected Error::Urdf, got {other:?}"),
    }
}

#[test]
fn unreadable_files_say_what_is_wrong_and_where() {
    for empty in ["", "  \n\t\n", "\u{feff}"] {
        assert_eq!(urdf_reason(empty), "empty file");
    }
    assert_eq!(
        urdf_reason("<notrobot/>"),
        "root element is <notrobot>, expected <robot>"
    );
    let xacro = "<?xml version=\"1.0\"?>\n<robot name=\"r\" xmlns:xacro=\"http://www.ros.org/wiki/xacro\">\n  <xacro:property name=\"l\" value=\"1\"/>\n  <link name=\"base\"/>\n</robot>\n";
    let reason = urdf_reason(xacro);
    assert!(
        reason.contains("unexpanded xacro")
            && reason.contains("line 3")
            && reason.contains("run xacro first"),
        "{reason}"
    );
    let expression = shipped_with(r#"<mass value="1"/>"#, r#"<mass value="${m}"/>"#, false);
    assert!(urdf_reason(&expression).contains("unexpanded xacro"));
    // A comment that mentions xacro is not xacro.
    let commented = shipped_with(
        "<robot ",
        "<!-- from <xacro:arm> with ${l} -->\n<robot ",
        false,
    );
    assert!(load(&commented).is_ok());
    let shipped = std::fs::read_to_string(manifest("robots/planar_3link.urdf")).unwrap();
    let reason = urdf_reason(&shipped[..shipped.len() / 2]);
    assert!(
        reason.starts_with("truncated XML") && reason.contains("<robot>"),
        "{reason}"
    );
    let reason = urdf_reason(
        "<robot name=\"r\">\n  <link name=\"a\"/>\n  <joint name=\"j\"><parent link=\"a\"/>\n",
    );
    assert!(
        reason.contains("<robot> > <joint>") && reason.contains("line 3"),
        "{reason}"
    );
    let reason = urdf_reason("<robot name=\"r\">\n<link name=\"a\" x=1/></robot>");
    assert!(reason.contains("line 2, column"), "{reason}");
    let reason = urdf_reason("<robot name=\"r\"><link name=\"a\"></joint></robot>");
    assert!(reason.contains("</joint> closes <link>"), "{reason}");
}

/// Found by `tests/fuzz_urdf.rs`: each joint moves mass, yet two coincident joints with a
/// massless link between them are one degree of freedom; the analytic backend then failed at
/// its first step with "mass matrix not positive definite".
#[test]
fn rejects_coincident_joints_around_a_massless_link() {
    let text = format!(
        r#"<robot name="t"><link name="base"/>{}{}{}<link name="hub"/>{}{}</robot>"#,
        joint("j1", "revolute", "base", "l1", AXIS_Z),
        link("l1"),
        joint(
            "j2",
            "continuous",
            "l1",
            "hub",
            r#"<origin xyz="1 0 0"/><axis xyz="0 0 1"/>"#
        ),
        joint("j3", "continuous", "hub", "l3", r#"<axis xyz="0 0 1"/>"#),
        link("l3"),
    );
    expect(
        load(&text),
        |e| matches!(e, Error::SingularMassMatrix { joint, links } if joint == "j3" && links == &["hub"]),
    );
    // With an offset between the joints the massless hub is fine.
    let offset = text.replace(
        r#"<parent link="hub"/><child link="l3"/><axis"#,
        r#"<parent link="hub"/><child link="l3"/><origin xyz="0.2 0 0"/><axis"#,
    );
    assert!(load(&offset).is_ok());
}

#[test]
fn endless_or_huge_files_are_refused_not_read_forever() {
    // /dev/zero is valid UTF-8 without end: it used to be read until memory ran out.
    if std::path::Path::new("/dev/zero").exists() {
        expect(
            PlanarChain::from_urdf_file("/dev/zero"),
            |e| matches!(e, Error::Urdf { reason, .. } if reason.contains("not a URDF")),
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let binary = dir.path().join("mesh.stl");
    std::fs::write(&binary, [0xff_u8, 0xfe, 0x00, 0x80]).unwrap();
    expect(PlanarChain::from_urdf_file(&binary), |e| {
        matches!(e, Error::Urdf { .. })
    });
}
