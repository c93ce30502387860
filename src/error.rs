//! The crate's one error type.
use thiserror::Error;

/// Every fallible operation of the crate returns this error.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is out of its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        reason: String,
    },

    // --- robot ---
    /// The URDF could not be read or is not well-formed XML.
    #[error("cannot read URDF `{path}`: {reason}")]
    Urdf {
        /// The file, or `<string>` for inline text.
        path: String,
        /// What went wrong, as the parser reported it.
        reason: String,
    },
    /// A joint type the planar loader does not map (floating, planar, spherical, prismatic, mimic).
    #[error("joint `{joint}` has type `{kind}`, which the planar loader does not support")]
    UnsupportedJoint {
        /// The joint's name.
        joint: String,
        /// Its URDF type (or a description such as `revolute with <mimic>`).
        kind: String,
    },
    /// A moving joint's axis is not parallel to the common axis of the chain.
    #[error("joint `{joint}` turns about {axis:?} (root frame), not parallel to the chain's common axis {common:?}")]
    NonParallelAxis {
        /// The joint's name.
        joint: String,
        /// Its axis in the root frame at q = 0.
        axis: [f64; 3],
        /// The common axis fixed by the first moving joint.
        common: [f64; 3],
    },
    /// A moving joint has no `<axis>` element (urdf-rs would silently use x).
    #[error(
        "moving joint `{joint}` has no <axis> element (URDF would default it to x = (1, 0, 0))"
    )]
    MissingAxis {
        /// The joint's name.
        joint: String,
    },
    /// A moving joint's axis is zero or not finite.
    #[error("joint `{joint}` has an invalid axis {axis:?}")]
    InvalidAxis {
        /// The joint's name.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint origin rotation tilts the plane of motion (it does not turn about the common axis).
    #[error("joint `{joint}` has origin rpy {rpy:?}, which tilts the plane of motion")]
    TiltedOrigin {
        /// The joint's name.
        joint: String,
        /// The origin's roll, pitch, yaw.
        rpy: [f64; 3],
    },
    /// A revolute joint has no `<limit>` element.
    #[error("revolute joint `{joint}` has no <limit> element (use type=\"continuous\" for an unlimited joint)")]
    MissingLimit {
        /// The joint's name.
        joint: String,
    },
    /// A joint's limits are inconsistent (lower > upper, negative effort, not a number).
    #[error("joint `{joint}` has invalid limits: {reason}")]
    InvalidLimit {
        /// The joint's name.
        joint: String,
        /// Which value is wrong.
        reason: String,
    },
    /// A link's inertial block is not physical (negative or non-finite mass or inertia).
    #[error("link `{link}` has an invalid inertial: {reason}")]
    InvalidInertial {
        /// The link's name.
        link: String,
        /// Which value is wrong.
        reason: String,
    },
    /// A joint names a link that the URDF does not define.
    #[error("joint `{joint}` refers to unknown link `{link}`")]
    UnknownLink {
        /// The joint's name.
        joint: String,
        /// The missing link.
        link: String,
    },
    /// A link has more than one moving child: only serial chains are supported.
    #[error(
        "link `{link}` carries several moving joints {joints:?}; only serial chains are supported"
    )]
    BranchedChain {
        /// The link (or the fixed group headed by it) where the chain branches.
        link: String,
        /// The moving joints that leave it.
        joints: Vec<String>,
    },
    /// A link is the child of several joints, or the joints form a loop.
    #[error("link `{link}` is the child of several joints or lies on a loop")]
    KinematicLoop {
        /// The link.
        link: String,
    },
    /// The URDF has no root link or several.
    #[error("the URDF must have exactly one root link, found {roots:?}")]
    RootCount {
        /// The links that are no joint's child.
        roots: Vec<String>,
    },
    /// The URDF has no moving joint, so there is no plane of motion.
    #[error("robot `{robot}` has no moving joint")]
    NoMovingJoint {
        /// The robot's name.
        robot: String,
    },
    /// A joint moves a subtree without mass or without inertia about its axis (singular mass matrix).
    #[error(
        "joint `{joint}` moves links with no mass or no inertia about its axis (massless DoF)"
    )]
    MasslessDof {
        /// The joint's name.
        joint: String,
    },
    /// A simulation step failed (a singular mass matrix, a rejected joint, a non-finite state).
    #[error("simulation failed: {reason}")]
    Simulation {
        /// What went wrong.
        reason: String,
    },
    /// A slice handed to the robot code has the wrong length.
    #[error("`{what}` has {got} entries, expected {expected}")]
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// The expected length (usually the number of DoFs).
        expected: usize,
        /// The length received.
        got: usize,
    },
    /// A name (joint, link, frame) that the robot does not have.
    #[error("robot has no {what} named `{name}`")]
    UnknownName {
        /// `joint`, `link` or `frame`.
        what: &'static str,
        /// The name asked for.
        name: String,
    },
}

/// Shorthand for `Result<T, versatile::Error>`.
pub type Result<T, E = Error> = std::result::Result<T, E>;
