//! The URDF loader's later passes (see [`super::urdf`]): links grouped into bodies, moving
//! joints converted, link frames and the tip, and the notes about the whole robot.

use std::collections::HashMap;

use nalgebra::{Rotation3, Vector3};

use super::model::{
    check_limits, dot3, JointKind, JointLimits, PlanarBody, PlanarFrame, PlanarInertia,
    PlanarJoint, PlanarPose, Plane,
};
use super::urdf::{rotation, v3, Tree};
use super::urdf_checks::RawJoint;
use crate::{Error, Result};

/// Lengths below this (m) count as zero when reporting dropped offsets.
const OFFSET_TOL: f64 = 1e-12;

/// A joint origin as a plane pose (x, y, yaw about n); the offset along n is dropped.
fn planar_origin(joint: &urdf_rs::Joint, plane: &Plane) -> PlanarPose {
    let u = v3(plane.u);
    let r = rotation(joint.origin.rpy.0);
    let ru = r * u;
    let yaw = ru.dot(&v3(plane.v)).atan2(ru.dot(&u));
    let [x, y] = plane.project(joint.origin.xyz.0);
    PlanarPose::new(x, y, yaw)
}

/// The bodies and moving joints, root to tip, and where every link sits.
pub(super) struct BuiltChain {
    pub(super) bodies: Vec<PlanarBody>,
    pub(super) joints: Vec<PlanarJoint>,
    /// `place[link] = (body, pose of the link frame in the body frame)`.
    place: Vec<Option<(usize, PlanarPose)>>,
    /// The first link of the last body.
    last_head: usize,
}

/// Groups links into bodies: the root and its fixed descendants are body 0; each moving joint
/// starts a new body.
///
/// # Errors
/// [`Error::InvalidInertial`] from a body's links, [`Error::BranchedChain`], and the joints'
/// errors ([`planar_joint`]).
pub(super) fn build_chain(
    tree: &Tree<'_>,
    raw: &HashMap<String, RawJoint>,
    plane: &Plane,
    frame_rot: &[Rotation3<f64>],
    notes: &mut Vec<String>,
) -> Result<BuiltChain> {
    let robot = tree.robot;
    let mut chain = BuiltChain {
        bodies: Vec::new(),
        joints: Vec::new(),
        place: vec![None; robot.links.len()],
        last_head: tree.root,
    };
    let mut head = tree.root;
    loop {
        let (members, leaving) = gather_body(tree, plane, head, &mut chain, notes);
        let body = chain.bodies.len();
        let mut inertia = PlanarInertia::default();
        for &m in &members {
            let (_, pose) = chain.place[m].unwrap_or((body, PlanarPose::IDENTITY));
            let part = planar_inertia(&robot.links[m], plane)?.transformed(&pose);
            inertia = inertia.combined(&part);
        }
        chain.bodies.push(PlanarBody {
            link: robot.links[head].name.clone(),
            merged_links: members[1..]
                .iter()
                .map(|&m| robot.links[m].name.clone())
                .collect(),
            inertia,
        });
        match leaving.len() {
            0 => break,
            1 => {}
            _ => {
                return Err(Error::BranchedChain {
                    link: robot.links[head].name.clone(),
                    joints: leaving
                        .iter()
                        .map(|&(j, _)| robot.joints[j].name.clone())
                        .collect(),
                })
            }
        }
        let (j, parent_pose) = leaving[0];
        let joint = &robot.joints[j];
        let axis_world = frame_rot[tree.child(joint)] * v3(joint.axis.xyz.0).normalize();
        chain.joints.push(planar_joint(
            joint,
            raw,
            plane,
            parent_pose,
            axis_world,
            notes,
        )?);
        head = tree.child(joint);
        chain.last_head = head;
    }
    Ok(chain)
}

/// The links of the body that starts at `head` (head first, then its fixed descendants, each
/// placed in `chain.place` and noted as merged) and the moving joints that leave it, with the
/// pose of their parent link in the body frame.
fn gather_body(
    tree: &Tree<'_>,
    plane: &Plane,
    head: usize,
    chain: &mut BuiltChain,
    notes: &mut Vec<String>,
) -> (Vec<usize>, Vec<(usize, PlanarPose)>) {
    let robot = tree.robot;
    let body = chain.bodies.len();
    chain.place[head] = Some((body, PlanarPose::IDENTITY));
    let mut members = vec![head];
    let mut leaving = Vec::new();
    let mut k = 0;
    while k < members.len() {
        let link = members[k];
        let (_, pose) = chain.place[link].unwrap_or((body, PlanarPose::IDENTITY));
        for &j in &tree.children[link] {
            let joint = &robot.joints[j];
            let child = tree.child(joint);
            if joint.joint_type == urdf_rs::JointType::Fixed {
                chain.place[child] = Some((body, pose.compose(&planar_origin(joint, plane))));
                members.push(child);
                notes.push(format!(
                    "link `{}` merged into `{}` (fixed joint `{}`)",
                    joint.child.link, robot.links[head].name, joint.name
                ));
            } else {
                leaving.push((j, pose));
            }
        }
        k += 1;
    }
    (members, leaving)
}

/// A moving URDF joint as a [`PlanarJoint`]: kind, limits, damping, origin in its parent body's
/// frame (`parent_pose` is its parent link's pose there) and the sign of its root-frame axis
/// `axis_world` along the plane normal.
///
/// # Errors
/// As [`joint_limits`]; [`Error::InvalidLimit`] for a negative or non-finite damping.
fn planar_joint(
    joint: &urdf_rs::Joint,
    raw: &HashMap<String, RawJoint>,
    plane: &Plane,
    parent_pose: PlanarPose,
    axis_world: Vector3<f64>,
    notes: &mut Vec<String>,
) -> Result<PlanarJoint> {
    let kind = if joint.joint_type == urdf_rs::JointType::Revolute {
        JointKind::Revolute
    } else {
        JointKind::Continuous
    };
    let raw_joint = raw.get(&joint.name).copied().unwrap_or_default();
    let limits = joint_limits(joint, kind, raw_joint, notes)?;
    let (damping, friction) = joint
        .dynamics
        .as_ref()
        .map_or((0.0, 0.0), |d| (d.damping, d.friction));
    if !(damping.is_finite() && damping >= 0.0) {
        return Err(Error::InvalidLimit {
            joint: joint.name.clone(),
            reason: format!("damping {damping} is negative or not finite"),
        });
    }
    if friction != 0.0 {
        notes.push(format!(
            "joint `{}`: friction {friction} recorded, not simulated",
            joint.name
        ));
    }
    let along = dot3(joint.origin.xyz.0, plane.normal);
    if along.abs() > OFFSET_TOL {
        notes.push(format!(
            "joint `{}`: origin offset {along} m along the plane normal dropped",
            joint.name
        ));
    }
    Ok(PlanarJoint {
        name: joint.name.clone(),
        kind,
        parent_link: joint.parent.link.clone(),
        child_link: joint.child.link.clone(),
        origin: parent_pose.compose(&planar_origin(joint, plane)),
        axis_sign: if axis_world.dot(&v3(plane.normal)) >= 0.0 {
            1.0
        } else {
            -1.0
        },
        limits,
        damping,
        friction,
    })
}

/// One frame per URDF link, in URDF order, and the tip: the deepest link of the last body.
pub(super) fn frames_and_tip(tree: &Tree<'_>, chain: &BuiltChain) -> (Vec<PlanarFrame>, usize) {
    let robot = tree.robot;
    let mut frames = Vec::with_capacity(robot.links.len());
    let mut depth = vec![0usize; robot.links.len()];
    for (link, joint, _) in tree.joints_from_root() {
        depth[link] = depth[tree.link_index[joint.parent.link.as_str()]] + 1;
    }
    let last_body = chain.bodies.len() - 1;
    let mut tip: Option<usize> = None;
    for (i, link) in robot.links.iter().enumerate() {
        let (body, pose) = chain.place[i].unwrap_or((0, PlanarPose::IDENTITY));
        if body == last_body && tip.is_none_or(|t| depth[i] > depth[t]) {
            tip = Some(i);
        }
        frames.push(PlanarFrame {
            name: link.name.clone(),
            body,
            pose,
        });
    }
    (frames, tip.unwrap_or(chain.last_head))
}

/// The notes about the robot as a whole: massless links and what is ignored (the geometry but
/// for the tip frame, when `geometric_tip` says the loader placed it there).
pub(super) fn whole_robot_notes(
    robot: &urdf_rs::Robot,
    geometric_tip: bool,
    notes: &mut Vec<String>,
) {
    if robot.links.iter().any(|l| l.inertial.mass.value == 0.0) {
        let massless: Vec<&str> = robot
            .links
            .iter()
            .filter(|l| l.inertial.mass.value == 0.0)
            .map(|l| l.name.as_str())
            .collect();
        notes.push(format!("massless links: {}", massless.join(", ")));
    }
    notes.push(if geometric_tip {
        "visual and collision geometry (but for the tip frame), transmissions and gazebo tags \
         ignored"
            .into()
    } else {
        "visual and collision geometry, transmissions and gazebo tags ignored".into()
    });
}

/// Mass properties of one URDF link in its own frame, reduced to the plane.
fn planar_inertia(link: &urdf_rs::Link, plane: &Plane) -> Result<PlanarInertia> {
    let i = &link.inertial;
    let inertia = nalgebra::Matrix3::new(
        i.inertia.ixx,
        i.inertia.ixy,
        i.inertia.ixz,
        i.inertia.ixy,
        i.inertia.iyy,
        i.inertia.iyz,
        i.inertia.ixz,
        i.inertia.iyz,
        i.inertia.izz,
    );
    let r = rotation(i.origin.rpy.0);
    let n = v3(plane.normal);
    // The normal in the inertial frame is Rᵀ n; the inertia about it is nᵀ R I Rᵀ n.
    let n_in = r.inverse() * n;
    let i_n = n_in.dot(&(inertia * n_in));
    if i_n < -1e-12 {
        return Err(Error::InvalidInertial {
            link: link.name.clone(),
            reason: format!("inertia about the plane normal is negative ({i_n})"),
        });
    }
    Ok(PlanarInertia {
        mass: i.mass.value,
        com: plane.project(i.origin.xyz.0),
        inertia: i_n.max(0.0),
    })
}

/// Limits in the chain's convention; see "Limitations" in [`super::urdf`].
fn joint_limits(
    joint: &urdf_rs::Joint,
    kind: JointKind,
    raw: RawJoint,
    notes: &mut Vec<String>,
) -> Result<JointLimits> {
    let l = &joint.limit;
    let mut limits = match kind {
        JointKind::Revolute => {
            if !raw.has_limit {
                return Err(Error::MissingLimit {
                    joint: joint.name.clone(),
                });
            }
            // urdf-rs reads an omitted bound as 0: a silently frozen joint.
            for (attribute, present) in [("lower", raw.has_lower), ("upper", raw.has_upper)] {
                if !present {
                    return Err(Error::InvalidLimit {
                        joint: joint.name.clone(),
                        reason: format!(
                            "<limit> has no `{attribute}` attribute (URDF would read it as 0); \
                             give both bounds, or use type=\"continuous\""
                        ),
                    });
                }
            }
            JointLimits {
                lower: l.lower,
                upper: l.upper,
                effort: l.effort,
                velocity: l.velocity,
            }
        }
        JointKind::Continuous => {
            if raw.has_limit && (l.lower != 0.0 || l.upper != 0.0) && l.lower.is_finite() {
                notes.push(format!(
                    "joint `{}`: continuous, position limits [{}, {}] ignored",
                    joint.name, l.lower, l.upper
                ));
            }
            JointLimits {
                lower: f64::NEG_INFINITY,
                upper: f64::INFINITY,
                effort: if raw.has_limit { l.effort } else { 0.0 },
                velocity: if raw.has_limit { l.velocity } else { 0.0 },
            }
        }
    };
    if limits.effort == 0.0 {
        limits.effort = f64::INFINITY;
        if raw.has_limit {
            notes.push(format!(
                "joint `{}`: effort 0 read as unlimited",
                joint.name
            ));
        }
    }
    if limits.velocity == 0.0 {
        limits.velocity = f64::INFINITY;
    }
    check_limits(&joint.name, &limits)?;
    Ok(limits)
}
