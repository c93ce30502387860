//! Damaged arms as URDF files: [`damage_urdf`] applies a list of [`Damage`]s, in order, to URDF
//! text and returns plain URDF text that [`PlanarChain::from_urdf_str`] loads like any other
//! (checked before it is returned) and `versatile robot` inspects. `versatile damage IN.urdf -o
//! OUT.urdf --lock …` is the same call from the command line.
//!
//! The damages, each in the URDF's own terms (joint coordinates are the URDF's):
//! - [`Damage::Lock`] `JOINT=ANGLE`: a stuck joint. Its limits collapse to one angle (lower =
//!   upper = ANGLE); a `continuous` joint becomes `revolute`. The arm keeps its DoF count, so a
//!   policy trained on the intact arm still applies. ANGLE must lie within the joint's limits in
//!   the undamaged URDF ([`Error::LockOutsideLimits`]). Both simulators hold a joint with lower =
//!   upper rigidly when position limits are enforced (the default): rapier builds it as a fixed
//!   joint at that angle, the analytic backend clamps it and keeps its speed at zero.
//! - [`Damage::Offset`] `JOINT=RAD`: a joint whose zero position slipped. Its origin is turned
//!   by RAD about the joint's own axis (with the axis' sign), so the physical angle is q + RAD.
//!   The limits stay in joint coordinates: the whole joint, stops included, is mounted turned, so
//!   the stops move with the zero.
//! - [`Damage::ScaleLink`] `LINK=F`: a link F times as long. The origins of the joints whose
//!   parent is LINK (its children, moving or fixed), its centre of mass and the origins of its
//!   visuals and collisions are scaled by F about the link origin; the extent of its geometry
//!   along the link (a cylinder's or capsule's length, a box's or mesh's size along the axis
//!   that points along the link) by F; its inertia tensor by F² with the mass unchanged (a rod of
//!   the same mass, I ∝ m l²). "Along the link" is the direction of its farthest child joint
//!   origin, else of its centre of mass, else of the far end of its geometry.
//! - [`Damage::Weaken`] `JOINT=F`: a weaker motor: the effort limit × F. Both backends saturate
//!   the total joint torque at the effort limit. A joint without an effort limit (none given, or
//!   0, which the loader reads as unlimited) has nothing to weaken ([`Error::NoEffortLimit`]).
//! - [`Damage::Payload`] `LINK=KG`: a point mass at the link's end, the origin of its child joint
//!   (moving or fixed, e.g. the `tip` link; of several, the one farthest from the link origin),
//!   or, for a link with no child, the far end of its geometry (as for the tip frame, see
//!   [`super::urdf`]). It is combined into the link's `<inertial>` by the parallel-axis theorem:
//!   the mass adds, the centre of mass moves to the combined one, and the full inertia tensor is
//!   taken about it (in the inertial frame's orientation, which is kept).
//!
//! Several damages combine, applied in the order given: a payload after a scale-link sits at the
//! scaled end, a second lock of one joint replaces the first.
//!
//! # Errors
//! Every bad input is a typed error naming it: an unknown joint or link
//! ([`Error::UnknownName`]; a lock, offset or weaken of a fixed joint asks for a "moving joint"),
//! a factor F ≤ 0 or not finite, a mass ≤ 0 or not finite, an angle not finite
//! ([`Error::InvalidParameter`] named after the flag: `lock`, `offset`, `scale-link`, `weaken`,
//! `payload`), a lock angle outside the original limits ([`Error::LockOutsideLimits`]), a
//! weakened joint without an effort limit ([`Error::NoEffortLimit`]), a payload on a link whose
//! end is unknown (no child joint, no geometry: [`Error::InvalidParameter`]), an input the loader
//! rejects and a damage that makes the chain unloadable (the loader's own error, e.g. a scaled
//! origin beyond the loader's bound); [`Error::Serialization`] if urdf-rs cannot write the
//! result.
//!
//! # Limitations
//! - The output is what urdf-rs writes: the values of everything urdf-rs reads (links,
//!   inertials, visuals, collisions, joints, limits, dynamics, mimic, safety controller,
//!   calibration, materials) survive exactly, but XML comments, `<transmission>`, `<gazebo>` and
//!   any other element urdf-rs does not model are dropped, and every joint gets an explicit
//!   `<limit>` (a joint that had none gets `effort="0" velocity="0"`, which the loader reads as
//!   unlimited, with a note) and `<axis>`. Material textures are left out too (urdf-rs 0.10
//!   cannot write them; [`DamagedUrdf::dropped`] lists them). A comment near the top records
//!   the source, the damages applied and what was left out.
//! - Relative mesh file names are copied as they are: they resolve from the output's directory.
//! - A lock is a joint whose position limits are one angle: with position limits not enforced
//!   (`SimConfig::enforce_position_limits = false`) the simulators do not hold it. The analytic
//!   backend's `reset` puts the joint where it is told and clamps it at the first step; rapier
//!   ignores the start angle of a rigid joint.
//! - Scale-link scales the whole inertia tensor by F², also about the link's own axis (exact
//!   for a thin rod, whose inertia about its axis is zero; only the inertia about the plane
//!   normal matters for the planar dynamics). A sphere's radius is not scaled, nor geometry
//!   whose axes are all more than 5° off the link direction (the change line says so).
//! - The payload is a point mass: it adds no inertia of its own about its centre.
//! - An offset turns the joint's origin in 3-D about the joint axis; the origin's new rpy is
//!   recomputed from the rotation matrix (exact to rounding).

use nalgebra::{Rotation3, Unit};
use serde::{Deserialize, Serialize};

use super::damage_links::{add_payload, scale_link};
use super::model::PlanarChain;
use super::urdf::{load, rotation, v3};
use crate::{Error, Result};

/// One damage of a planar arm, in URDF terms (see the [module documentation](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Damage {
    /// A stuck joint: lower = upper = `angle` (rad, joint coordinates).
    Lock {
        /// The URDF joint name.
        joint: String,
        /// The angle it is stuck at (rad), within its original limits.
        angle: f64,
    },
    /// A joint whose zero slipped by `radians`: the physical angle is q + `radians`.
    Offset {
        /// The URDF joint name.
        joint: String,
        /// The shift of the zero position (rad).
        radians: f64,
    },
    /// A link `factor` times as long (same mass).
    ScaleLink {
        /// The URDF link name.
        link: String,
        /// The length factor (> 0).
        factor: f64,
    },
    /// A motor with `factor` times the effort limit.
    Weaken {
        /// The URDF joint name.
        joint: String,
        /// The effort factor (> 0).
        factor: f64,
    },
    /// A point mass at the end of a link.
    Payload {
        /// The URDF link name.
        link: String,
        /// The mass (kg, > 0).
        mass: f64,
    },
}

impl Damage {
    /// The command-line flag (without `--`) that gives this damage, also the parameter name in
    /// its errors.
    #[must_use]
    pub fn flag(&self) -> &'static str {
        match self {
            Self::Lock { .. } => "lock",
            Self::Offset { .. } => "offset",
            Self::ScaleLink { .. } => "scale-link",
            Self::Weaken { .. } => "weaken",
            Self::Payload { .. } => "payload",
        }
    }

    /// The joint or link it concerns.
    #[must_use]
    pub fn target(&self) -> &str {
        match self {
            Self::Lock { joint, .. } | Self::Offset { joint, .. } | Self::Weaken { joint, .. } => {
                joint
            }
            Self::ScaleLink { link, .. } | Self::Payload { link, .. } => link,
        }
    }

    /// Its number (angle, offset, factor or mass).
    #[must_use]
    pub fn value(&self) -> f64 {
        match *self {
            Self::Lock { angle: x, .. }
            | Self::Offset { radians: x, .. }
            | Self::ScaleLink { factor: x, .. }
            | Self::Weaken { factor: x, .. }
            | Self::Payload { mass: x, .. } => x,
        }
    }

    /// [`Error::InvalidParameter`] named after the flag, with `NAME=VALUE` as the value.
    fn invalid(&self, reason: impl Into<String>) -> Error {
        Error::invalid(
            self.flag(),
            format!("{}={}", self.target(), self.value()),
            reason,
        )
    }

    /// Checks the number: finite, and positive for a factor or a mass.
    fn check_value(&self) -> Result<()> {
        let x = self.value();
        let positive = matches!(
            self,
            Self::ScaleLink { .. } | Self::Weaken { .. } | Self::Payload { .. }
        );
        if !x.is_finite() {
            return Err(self.invalid("the value must be a finite number"));
        }
        if positive && x <= 0.0 {
            return Err(self.invalid(match self {
                Self::Payload { .. } => "the mass must be positive (kg)",
                _ => "the factor must be positive",
            }));
        }
        Ok(())
    }
}

impl std::fmt::Display for Damage {
    /// `lock joint2=0.5`: the flag (without `--`) and its argument.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}={}", self.flag(), self.target(), self.value())
    }
}

/// A damaged URDF and what it loads as.
#[derive(Debug, Clone)]
pub struct DamagedUrdf {
    /// The URDF text, with a comment near the top recording the source and the damages.
    pub urdf: String,
    /// The chain it loads as (loaded before it was returned).
    pub chain: PlanarChain,
    /// One line per damage, in the order applied: what it changed.
    pub changes: Vec<String>,
    /// What the output lacks besides comments and elements urdf-rs does not read: material
    /// textures, which urdf-rs cannot write (one line each).
    pub dropped: Vec<String>,
}

/// Applies `damages`, in order, to the URDF `text` (`source` names it in errors and in the
/// provenance comment, e.g. its path) and loads the result.
///
/// # Errors
/// See the [module documentation](self#errors).
pub fn damage_urdf(text: &str, source: &str, damages: &[Damage]) -> Result<DamagedUrdf> {
    // The loader's checks first: its errors name what is wrong with the input, and the
    // original limits and the plane come from the chain it builds.
    let original = load(text, source)?;
    let mut robot = urdf_rs::read_from_string(text).map_err(|e| Error::Urdf {
        path: source.to_owned(),
        reason: e.to_string(),
    })?;
    let mut changes = Vec::with_capacity(damages.len());
    for damage in damages {
        damage.check_value()?;
        let change = match damage {
            Damage::Lock { joint, angle } => lock(&mut robot, &original, joint, *angle)?,
            Damage::Offset { joint, radians } => offset(&mut robot, &original, joint, *radians)?,
            Damage::Weaken { joint, factor } => weaken(&mut robot, &original, joint, *factor)?,
            Damage::ScaleLink { link, factor } => {
                let i = link_index(&robot, link)?;
                scale_link(&mut robot, i, *factor, original.plane())
            }
            Damage::Payload { link, mass } => {
                let i = link_index(&robot, link)?;
                add_payload(&mut robot, i, *mass, original.plane()).ok_or_else(|| {
                    damage.invalid(format!(
                        "link `{link}` has no child joint and no visual or collision geometry: \
                         where its end is is unknown"
                    ))
                })?
            }
        };
        changes.push(format!("{damage}: {change}"));
    }
    let dropped = drop_textures(&mut robot);
    let body = urdf_rs::write_to_string(&robot).map_err(|e| Error::Serialization {
        what: format!("the damaged URDF of {source}"),
        reason: e.to_string(),
    })?;
    let urdf = format!(
        "<?xml version=\"1.0\"?>\n<!-- {} -->\n{body}\n",
        comment_safe(&provenance(source, damages, &dropped))
    );
    let chain = load(&urdf, &format!("{source} (damaged)"))?;
    Ok(DamagedUrdf {
        urdf,
        chain,
        changes,
        dropped,
    })
}

/// Removes every material texture (urdf-rs 0.10 cannot write one) and says which.
fn drop_textures(robot: &mut urdf_rs::Robot) -> Vec<String> {
    let mut dropped = Vec::new();
    let mut take = |material: &mut urdf_rs::Material, place: String| {
        if let Some(texture) = material.texture.take() {
            dropped.push(format!(
                "texture `{}` of material `{}`{place} (urdf-rs cannot write textures)",
                texture.filename, material.name
            ));
        }
    };
    for material in &mut robot.materials {
        take(material, String::new());
    }
    for link in &mut robot.links {
        for visual in &mut link.visual {
            if let Some(material) = &mut visual.material {
                take(material, format!(" in link `{}`", link.name));
            }
        }
    }
    dropped
}

/// The provenance comment's text.
fn provenance(source: &str, damages: &[Damage], dropped: &[String]) -> String {
    let list: Vec<String> = damages.iter().map(ToString::to_string).collect();
    let mut text = format!(
        "Damaged by versatile {} from {source}, damages applied in this order: {}. Comments, \
         <transmission> and <gazebo> elements of the original are not kept.",
        env!("CARGO_PKG_VERSION"),
        if list.is_empty() {
            "none".to_owned()
        } else {
            list.join("; ")
        }
    );
    if !dropped.is_empty() {
        text.push_str(&format!(" Also left out: {}.", dropped.join("; ")));
    }
    text
}

/// `text` made legal inside an XML comment (no `--`, not ending in `-`).
fn comment_safe(text: &str) -> String {
    let mut out = text.replace("--", "- -");
    while out.contains("--") {
        out = out.replace("--", "- -");
    }
    if out.ends_with('-') {
        out.push(' ');
    }
    out
}

fn link_index(robot: &urdf_rs::Robot, link: &str) -> Result<usize> {
    robot
        .links
        .iter()
        .position(|l| l.name == link)
        .ok_or_else(|| Error::UnknownName {
            what: "link",
            name: link.to_owned(),
        })
}

/// The URDF joint `name` and its planar counterpart in the undamaged chain.
///
/// # Errors
/// [`Error::UnknownName`]: `joint` if the URDF has none of that name, `moving joint` if it is
/// fixed.
fn moving_joint<'a>(
    robot: &'a mut urdf_rs::Robot,
    original: &'a PlanarChain,
    name: &str,
) -> Result<(&'a mut urdf_rs::Joint, &'a super::model::PlanarJoint)> {
    let unknown = |what| Error::UnknownName {
        what,
        name: name.to_owned(),
    };
    let joint = robot
        .joints
        .iter_mut()
        .find(|j| j.name == name)
        .ok_or_else(|| unknown("joint"))?;
    let planar = original
        .joints()
        .iter()
        .find(|j| j.name == name)
        .ok_or_else(|| unknown("moving joint"))?;
    Ok((joint, planar))
}

fn lock(
    robot: &mut urdf_rs::Robot,
    original: &PlanarChain,
    name: &str,
    angle: f64,
) -> Result<String> {
    let (joint, planar) = moving_joint(robot, original, name)?;
    let (lower, upper) = (planar.limits.lower, planar.limits.upper);
    if !(lower <= angle && angle <= upper) {
        return Err(Error::LockOutsideLimits {
            joint: name.to_owned(),
            angle,
            lower,
            upper,
        });
    }
    let was = if joint.joint_type == urdf_rs::JointType::Continuous {
        "continuous".to_owned()
    } else {
        format!("[{}, {}]", joint.limit.lower, joint.limit.upper)
    };
    joint.joint_type = urdf_rs::JointType::Revolute;
    joint.limit.lower = angle;
    joint.limit.upper = angle;
    Ok(format!(
        "limits {was} -> [{angle}, {angle}] rad (revolute, stuck)"
    ))
}

fn offset(
    robot: &mut urdf_rs::Robot,
    original: &PlanarChain,
    name: &str,
    radians: f64,
) -> Result<String> {
    let (joint, _) = moving_joint(robot, original, name)?;
    let axis = Unit::new_normalize(v3(joint.axis.xyz.0));
    let turned = rotation(joint.origin.rpy.0) * Rotation3::from_axis_angle(&axis, radians);
    let (roll, pitch, yaw) = turned.euler_angles();
    let was = joint.origin.rpy.0;
    joint.origin.rpy.0 = [roll, pitch, yaw];
    Ok(format!(
        "origin rpy {was:?} -> {:?}: the physical angle is q + {radians} rad (limits, in joint \
         coordinates, turn with it)",
        joint.origin.rpy.0
    ))
}

fn weaken(
    robot: &mut urdf_rs::Robot,
    original: &PlanarChain,
    name: &str,
    factor: f64,
) -> Result<String> {
    let (joint, _) = moving_joint(robot, original, name)?;
    let effort = joint.limit.effort;
    if !(effort.is_finite() && effort > 0.0) {
        return Err(Error::NoEffortLimit {
            joint: name.to_owned(),
            effort,
        });
    }
    joint.limit.effort = effort * factor;
    Ok(format!("effort {effort} -> {} N·m", joint.limit.effort))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_provenance_comment_is_legal_xml_whatever_the_names() {
        for text in ["a--b", "a---b", "----", "ends with -", "x-"] {
            let safe = comment_safe(text);
            assert!(
                !safe.contains("--") && !safe.ends_with('-'),
                "{text:?} -> {safe:?}"
            );
        }
        // A joint named with `--` still gives a URDF that loads.
        let urdf = r#"<robot name="r"><link name="base"/>
            <joint name="j--1" type="continuous"><parent link="base"/><child link="l"/>
              <axis xyz="0 0 1"/><limit effort="5" velocity="1"/></joint>
            <link name="l"><inertial><origin xyz="1 0 0"/><mass value="1"/>
              <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.1"/></inertial></link></robot>"#;
        let out = damage_urdf(
            urdf,
            "a--b.urdf",
            &[Damage::Weaken {
                joint: "j--1".into(),
                factor: 0.5,
            }],
        )
        .unwrap();
        assert_eq!(out.chain.joints()[0].limits.effort, 2.5);
        assert!(out.urdf.contains("weaken j- -1=0.5"), "{}", out.urdf);
    }

    #[test]
    fn textures_are_left_out_and_said_so_and_the_rest_is_kept() {
        let urdf = r#"<robot name="r"><material name="m"><texture filename="a.png"/></material>
            <link name="base"><visual><geometry><box size="1 1 1"/></geometry>
              <material name="m2"><color rgba="1 0 0 1"/><texture filename="b.png"/></material>
            </visual></link>
            <joint name="j1" type="continuous"><parent link="base"/><child link="l"/>
              <axis xyz="0 0 1"/><limit effort="5" velocity="1"/></joint>
            <link name="l"><inertial><origin xyz="1 0 0"/><mass value="1"/>
              <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0.1"/></inertial></link>
            </robot>"#;
        let out = damage_urdf(urdf, "t.urdf", &[]).unwrap();
        assert_eq!(out.dropped.len(), 2, "{:?}", out.dropped);
        assert!(out.dropped[0].contains("a.png") && out.dropped[1].contains("b.png"));
        assert!(
            out.urdf.contains("Also left out: texture `a.png`"),
            "{}",
            out.urdf
        );
        assert!(out.urdf.contains("rgba=\"1 0 0 1\""), "{}", out.urdf);
    }
}
