//! Loading a URDF into a [`PlanarChain`]. This module and its siblings `urdf_checks` and
//! `urdf_chain` are the only ones that touch `urdf_rs`.
//!
//! The loader runs in passes, each a function, in the order their errors are reported: `parse`
//! (the raw XML's omissions, urdf-rs, the numbers' ranges), `Tree::new` (one tree: links, a
//! single root, no loops), `moving_axes` (joint types and axes), the plane from the first
//! moving axis, `check_planarity` (tilts, parallel axes), then in `urdf_chain` the bodies and
//! joints (`build_chain`), the frames and the tip, and the notes about the whole robot.
//!
//! # What is mapped
//! - `revolute` and `continuous` joints whose axes (in the root frame at q = 0) are all parallel
//!   to one common axis. The plane normal `n` is that axis up to sign; the plane basis is chosen
//!   so that the plane is readable: if the plane contains the root's z axis (a vertical plane,
//!   e.g. rrbot turning about y), the plane's y is root z ("up") and the plane's x is root x
//!   projected (or root y if x is the normal); otherwise `n` points to +z and the plane's x is
//!   root x projected. Each joint keeps its URDF coordinate: `axis_sign = ±1` records whether
//!   its axis points along `n` or against it.
//! - Joint origins become plane poses (x, y, yaw about `n`); offsets along `n` are dropped and
//!   listed in [`PlanarChain::notes`].
//! - `fixed` joints are merged: the child link's mass properties are added to its parent body
//!   (parallel-axis theorem) and its frame is kept, by name, for forward kinematics.
//! - Inertials: mass, centre of mass projected into the plane, and the inertia about `n` through
//!   the centre of mass, `nᵀ R I Rᵀ n` with the inertial origin's rotation `R` (any rotation).
//! - `<limit>` lower/upper/effort/velocity, `<dynamics damping>` (friction is recorded only).
//! - The tip frame is the deepest link of the last body (e.g. a fixed `tip` link after the last
//!   joint); [`PlanarChain::set_tip_frame`] picks another. When nothing is fixed to the last
//!   moving link (a ROS arm ending in `wrist_link` with a 1 m visual cylinder and no tip link),
//!   that link's frame sits at its joint, not at the arm's end: if the link has visual (else
//!   collision) geometry, a frame `<link>_end` is added at the far end of it and made the tip,
//!   with a note. The far end is the candidate point farthest from the link origin in the
//!   plane: a cylinder's two end-cap centres (after the origin's rotation), a capsule's two
//!   extreme points along its axis, a box's corners, a sphere's centre moved by its radius away
//!   from the link origin; meshes have no known extent and are skipped.
//!
//! # What is rejected, with a typed [`Error`] naming the joint or link
//! An empty file, malformed or truncated XML (with the parser's line and column, or the element
//! left unclosed), a root element other than `<robot>`, and an unexpanded xacro file
//! (`<xacro:…>` elements or `${…}` expressions) ([`Error::Urdf`]); two links or two joints of
//! one name ([`Error::DuplicateName`]); a non-finite value or one beyond
//! [`MAX_URDF_MAGNITUDE`](super::urdf_checks::MAX_URDF_MAGNITUDE) in an origin
//! ([`Error::InvalidOrigin`]), an axis ([`Error::InvalidAxis`]), a limit or damping
//! ([`Error::InvalidLimit`]) or an inertial ([`Error::InvalidInertial`]); `floating`, `planar`,
//! `spherical`, `prismatic` joints and joints with `<mimic>` ([`Error::UnsupportedJoint`]); a
//! moving joint without `<axis>` ([`Error::MissingAxis`]: urdf-rs would silently default it to
//! x, so the raw XML is inspected) or with a zero axis ([`Error::InvalidAxis`]); axes not
//! parallel ([`Error::NonParallelAxis`]); an origin rotation that does not turn about `n`
//! ([`Error::TiltedOrigin`]); a `revolute` joint without `<limit>` ([`Error::MissingLimit`]) or
//! whose `<limit>` lacks `lower` or `upper` ([`Error::InvalidLimit`]: urdf-rs reads an omitted
//! bound as 0); lower > upper, negative effort, velocity or damping ([`Error::InvalidLimit`]);
//! negative mass or inertia ([`Error::InvalidInertial`]); unknown link names
//! ([`Error::UnknownLink`]); a link with several moving children ([`Error::BranchedChain`]); a
//! link with several parents or on a loop ([`Error::KinematicLoop`]); no root or several
//! ([`Error::RootCount`]); no moving joint ([`Error::NoMovingJoint`]); a joint that moves no
//! mass or no inertia ([`Error::MasslessDof`], naming the links it moves).
//!
//! # Limitations
//! - Serial chains of hinges only: no prismatic joints, no branches (a branch of *fixed* links is
//!   fine), no mimic joints, no closed loops.
//! - A revolute joint without `<limit>`, or with a `<limit>` missing `lower` or `upper`, is
//!   rejected rather than guessed. urdf-rs reads it, as URDF 1.0 says, as lower = upper = 0 (a
//!   frozen joint), which is almost never what the author meant; the author should write
//!   `continuous` or give limits. A `<limit>` with lower = upper
//!   is accepted (a deliberately locked joint).
//! - `effort = 0` and `velocity = 0` (also what urdf-rs reports for a `continuous` joint without
//!   `<limit>`) are read as "no limit" (`+inf`), with a note; a joint that must not be driven
//!   cannot be expressed.
//! - Velocity limits and `<dynamics friction>` are recorded but not enforced by the simulators;
//!   `<safety_controller>`, `<calibration>`, `<transmission>`, `<gazebo>`, visuals and
//!   collisions are ignored (but for the tip from geometry above).
//! - An origin rotation that flips the plane (180° about an in-plane axis) counts as a tilt and
//!   is rejected, even though the motion would stay planar; so is a fixed joint that tilts the
//!   whole arm: express the URDF so that the root frame contains the plane's normal unchanged.
//! - Mass-property offsets along `n` and joint offsets along `n` are dropped (they do not change
//!   planar dynamics about `n`; they do change the bearing loads, which are not modelled).
//! - The omission checks ([`super::urdf_checks`]) read the raw XML with the same parser urdf-rs
//!   uses (`RustyXML`) and only look at top-level `<joint>` elements of `<robot>`, as urdf-rs does.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Rotation3, Vector3};

use super::model::{PlanarChain, Plane};
use super::urdf_chain::{build_chain, frames_and_tip, whole_robot_notes};
use super::urdf_checks::{check_numbers, raw_joints, RawJoint};
use super::urdf_geometry::tip_from_geometry;
use crate::{Error, Result};

/// The largest URDF file read: 64 MB. Our choice, because the largest public robot
/// descriptions are a few MB, and a larger file is something else passed by mistake.
pub const MAX_URDF_BYTES: u64 = 64 << 20;

/// Two unit vectors closer than this (in cross-product norm) are parallel.
const PARALLEL_TOL: f64 = 1e-6;

impl PlanarChain {
    /// Loads a planar chain from a URDF file.
    ///
    /// # Errors
    /// See the [module documentation](self) for every rejection.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self> {
        use std::io::Read as _;
        let path = path.as_ref();
        let fail = |reason: String| Error::Urdf {
            path: path.display().to_string(),
            reason,
        };
        // Read at most one byte past the bound, so that `/dev/zero` or a mesh passed by
        // mistake is refused instead of read until memory runs out.
        let mut text = String::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_URDF_BYTES + 1).read_to_string(&mut text))
            .map_err(|e| {
                // A relative path is taken from the working directory, never from the source
                // tree the binary was built in: say which directory that was.
                let cwd = std::env::current_dir().map(|d| d.display().to_string());
                match cwd {
                    Ok(cwd) if path.is_relative() && e.kind() == std::io::ErrorKind::NotFound => {
                        fail(format!("{e} (relative to the working directory {cwd})"))
                    }
                    _ => fail(e.to_string()),
                }
            })?;
        if text.len() as u64 > MAX_URDF_BYTES {
            return Err(fail(format!(
                "larger than {} MB: not a URDF (a mesh or a log?)",
                MAX_URDF_BYTES >> 20
            )));
        }
        load(&text, &path.display().to_string())
    }

    /// Loads a planar chain from URDF text.
    ///
    /// # Errors
    /// See the [module documentation](self) for every rejection.
    pub fn from_urdf_str(text: &str) -> Result<Self> {
        load(text, "<string>")
    }
}

pub(super) fn rotation(rpy: [f64; 3]) -> Rotation3<f64> {
    // URDF: R = Rz(yaw) · Ry(pitch) · Rx(roll), which is nalgebra's convention too.
    Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2])
}

pub(super) fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The plane basis for a unit common axis `a` (see the module docs for the rule).
fn plane_for_axis(a: Vector3<f64>) -> Plane {
    let z = Vector3::z();
    let project = |w: Vector3<f64>, n: Vector3<f64>| w - n * w.dot(&n);
    let (u, v) = if a.dot(&z).abs() < PARALLEL_TOL {
        // Vertical plane: plane y = root z (up).
        let v = z;
        let mut u = project(Vector3::x(), a);
        if u.norm() < 0.5 {
            u = project(Vector3::y(), a);
        }
        (u.normalize(), v)
    } else {
        let n = if a.z > 0.0 { a } else { -a };
        let mut u = project(Vector3::x(), n);
        if u.norm() < 1e-3 {
            u = project(Vector3::y(), n);
        }
        let u = u.normalize();
        (u, n.cross(&u))
    };
    let n = u.cross(&v).normalize();
    Plane {
        normal: arr(&n),
        u: arr(&u),
        v: arr(&v),
    }
}

fn joint_kind_name(kind: &urdf_rs::JointType) -> &'static str {
    use urdf_rs::JointType as J;
    match kind {
        J::Revolute => "revolute",
        J::Continuous => "continuous",
        J::Prismatic => "prismatic",
        J::Fixed => "fixed",
        J::Floating => "floating",
        J::Planar => "planar",
        J::Spherical => "spherical",
    }
}

/// The topology: every link's parent joint, and the single root.
fn topology(robot: &urdf_rs::Robot) -> Result<(usize, Vec<Option<usize>>)> {
    let index: HashMap<&str, usize> = robot
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    for (j, joint) in robot.joints.iter().enumerate() {
        for name in [&joint.parent.link, &joint.child.link] {
            if !index.contains_key(name.as_str()) {
                return Err(Error::UnknownLink {
                    joint: joint.name.clone(),
                    link: name.clone(),
                });
            }
        }
        let child = index[joint.child.link.as_str()];
        if parent_joint[child].is_some() || joint.parent.link == joint.child.link {
            return Err(Error::KinematicLoop {
                link: joint.child.link.clone(),
            });
        }
        parent_joint[child] = Some(j);
    }
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&i| parent_joint[i].is_none())
        .collect();
    if roots.len() != 1 {
        return Err(Error::RootCount {
            roots: roots.iter().map(|&i| robot.links[i].name.clone()).collect(),
        });
    }
    Ok((roots[0], parent_joint))
}

/// The loader's passes, in the order their errors are reported.
pub(super) fn load(text: &str, path: &str) -> Result<PlanarChain> {
    let (raw, robot) = parse(text, path)?;
    let tree = Tree::new(&robot)?;
    let (moving, frame_rot) = moving_axes(&tree, &raw)?;
    let Some(&(_, common)) = moving.first() else {
        return Err(Error::NoMovingJoint {
            robot: robot.name.clone(),
        });
    };
    let plane = plane_for_axis(common);
    check_planarity(&tree, &plane, &moving, common)?;
    let mut notes = Vec::new();
    let chain = build_chain(&tree, &raw, &plane, &frame_rot, &mut notes)?;
    let (mut frames, mut tip) = frames_and_tip(&tree, &chain);
    let last = chain.bodies.len() - 1;
    let geometric_tip = chain.bodies[last].merged_links.is_empty()
        && tip_from_geometry(
            &robot.links[tree.link_index[chain.bodies[last].link.as_str()]],
            &plane,
            last,
            &mut frames,
            &mut tip,
            &mut notes,
        );
    whole_robot_notes(&robot, geometric_tip, &mut notes);
    PlanarChain::new(
        robot.name.clone(),
        plane,
        chain.bodies,
        chain.joints,
        frames,
        tip,
        notes,
    )
}

/// The raw XML's omissions (what urdf-rs would default silently), then urdf-rs's parse, then
/// the numbers' ranges.
fn parse(text: &str, path: &str) -> Result<(HashMap<String, RawJoint>, urdf_rs::Robot)> {
    let raw = raw_joints(text, path)?;
    let robot = urdf_rs::read_from_string(text).map_err(|e| Error::Urdf {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    check_numbers(&robot)?;
    Ok((raw, robot))
}

/// The kinematic tree of a URDF, checked to be one tree: the indices every later pass reads.
pub(super) struct Tree<'a> {
    pub(super) robot: &'a urdf_rs::Robot,
    /// Link index by name.
    pub(super) link_index: HashMap<&'a str, usize>,
    /// Each link's child joints.
    pub(super) children: Vec<Vec<usize>>,
    /// Each link's parent joint (`None` for the root only).
    parent_joint: Vec<Option<usize>>,
    pub(super) root: usize,
    /// Every link, breadth-first from the root.
    order: Vec<usize>,
}

impl<'a> Tree<'a> {
    /// The tree of `robot`.
    ///
    /// # Errors
    /// As [`topology`]; [`Error::KinematicLoop`] naming a link the root does not reach.
    fn new(robot: &'a urdf_rs::Robot) -> Result<Self> {
        let (root, parent_joint) = topology(robot)?;
        let link_index: HashMap<&str, usize> = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
        for (j, joint) in robot.joints.iter().enumerate() {
            children[link_index[joint.parent.link.as_str()]].push(j);
        }
        // Breadth-first order from the root; links never reached lie on a loop.
        let mut order = vec![root];
        let mut k = 0;
        while k < order.len() {
            for &j in &children[order[k]] {
                order.push(link_index[robot.joints[j].child.link.as_str()]);
            }
            k += 1;
        }
        if order.len() != robot.links.len() {
            let lost = (0..robot.links.len())
                .find(|i| !order.contains(i))
                .unwrap_or(0);
            return Err(Error::KinematicLoop {
                link: robot.links[lost].name.clone(),
            });
        }
        Ok(Self {
            robot,
            link_index,
            children,
            parent_joint,
            root,
            order,
        })
    }

    /// The child link of `joint`.
    pub(super) fn child(&self, joint: &urdf_rs::Joint) -> usize {
        self.link_index[joint.child.link.as_str()]
    }

    /// Every joint below the root in breadth-first order, with its child link.
    pub(super) fn joints_from_root(
        &self,
    ) -> impl Iterator<Item = (usize, &'a urdf_rs::Joint, usize)> + '_ {
        self.order[1..]
            .iter()
            .filter_map(|&link| self.parent_joint[link].map(|j| (link, &self.robot.joints[j], j)))
    }
}

/// A moving joint's index and its unit axis in the root frame at q = 0.
type MovingAxis = (usize, Vector3<f64>);

/// The moving joints (index and unit axis in the root frame at q = 0, root to tip) and every
/// link frame's rotation in the root frame at q = 0.
///
/// # Errors
/// [`Error::UnsupportedJoint`], [`Error::MissingAxis`], [`Error::InvalidAxis`].
fn moving_axes(
    tree: &Tree<'_>,
    raw: &HashMap<String, RawJoint>,
) -> Result<(Vec<MovingAxis>, Vec<Rotation3<f64>>)> {
    let mut moving = Vec::new();
    let mut frame_rot = vec![Rotation3::identity(); tree.robot.links.len()];
    for (link, joint, j) in tree.joints_from_root() {
        let parent = tree.link_index[joint.parent.link.as_str()];
        frame_rot[link] = frame_rot[parent] * rotation(joint.origin.rpy.0);
        let raw_joint = raw.get(&joint.name).copied().unwrap_or_default();
        use urdf_rs::JointType as J;
        match joint.joint_type {
            J::Fixed => continue,
            J::Revolute | J::Continuous if raw_joint.has_mimic => {
                return Err(Error::UnsupportedJoint {
                    joint: joint.name.clone(),
                    kind: format!("{} with <mimic>", joint_kind_name(&joint.joint_type)),
                })
            }
            J::Revolute | J::Continuous => {}
            ref other => {
                return Err(Error::UnsupportedJoint {
                    joint: joint.name.clone(),
                    kind: joint_kind_name(other).to_owned(),
                })
            }
        }
        if !raw_joint.has_axis {
            return Err(Error::MissingAxis {
                joint: joint.name.clone(),
            });
        }
        let axis = v3(joint.axis.xyz.0);
        if !axis.iter().all(|x| x.is_finite()) || axis.norm() < 1e-9 {
            return Err(Error::InvalidAxis {
                joint: joint.name.clone(),
                axis: joint.axis.xyz.0,
            });
        }
        moving.push((j, frame_rot[link] * axis.normalize()));
    }
    Ok((moving, frame_rot))
}

/// In root-to-tip order, so that a tilt is reported where it happens rather than as the
/// non-parallel axes it causes downstream: every origin must turn about n (so that n has the
/// same coordinates in every link frame), and every moving axis must be parallel to `common`.
///
/// # Errors
/// [`Error::TiltedOrigin`], [`Error::NonParallelAxis`].
fn check_planarity(
    tree: &Tree<'_>,
    plane: &Plane,
    moving: &[MovingAxis],
    common: Vector3<f64>,
) -> Result<()> {
    let n = v3(plane.normal);
    let moving_axis: HashMap<usize, Vector3<f64>> = moving.iter().copied().collect();
    for (_, joint, j) in tree.joints_from_root() {
        let r = rotation(joint.origin.rpy.0);
        if (r * n - n).norm() > PARALLEL_TOL {
            return Err(Error::TiltedOrigin {
                joint: joint.name.clone(),
                rpy: joint.origin.rpy.0,
            });
        }
        if let Some(axis) = moving_axis.get(&j) {
            if axis.cross(&common).norm() > PARALLEL_TOL {
                return Err(Error::NonParallelAxis {
                    joint: joint.name.clone(),
                    axis: arr(axis),
                    common: arr(&common),
                });
            }
        }
    }
    Ok(())
}
