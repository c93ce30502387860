//! The plain planar chain model: what the loader produces and every other robot module reads.
//!
//! Conventions (see `robots/README.md`):
//! - The chain lives in a plane with unit normal `n` (the joints' common axis, up to sign) and
//!   in-plane basis `u`, `v` with `u × v = n`, all expressed in the URDF root frame.
//!   Plane coordinates of a 3-D vector `p` are `(p·u, p·v)`; angles are measured from `u` towards `v`.
//! - Body 0 is the fixed base (the root link and everything fixed to it). Joint `i` connects body
//!   `i` to body `i + 1`; its origin is a pose in body `i`'s frame.
//! - A joint coordinate `q_i` is the URDF's: the plane angle it adds is `axis_sign_i · q_i`, where
//!   `axis_sign_i = ±1` says whether the URDF axis points along `n` or against it.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// A pose in the plane: the position of a frame's origin and the angle of its x axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanarPose {
    /// Position along the plane's `u` axis (m).
    pub x: f64,
    /// Position along the plane's `v` axis (m).
    pub y: f64,
    /// Heading from `u` towards `v` (rad), not wrapped.
    pub theta: f64,
}

impl PlanarPose {
    /// The identity pose.
    pub const IDENTITY: Self = Self {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };

    /// A pose from its parts.
    #[must_use]
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// `self ∘ other`: `other` expressed in the frame `self`, taken to the outer frame.
    #[must_use]
    pub fn compose(&self, other: &Self) -> Self {
        let [x, y] = self.transform_point([other.x, other.y]);
        Self {
            x,
            y,
            theta: self.theta + other.theta,
        }
    }

    /// A point given in this frame, expressed in the outer frame.
    #[must_use]
    pub fn transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }

    /// The position as an array.
    #[must_use]
    pub fn position(&self) -> [f64; 2] {
        [self.x, self.y]
    }
}

/// Mass properties of one rigid body in the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanarInertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub com: [f64; 2],
    /// Moment of inertia about the plane normal through the centre of mass (kg·m²).
    pub inertia: f64,
}

impl PlanarInertia {
    /// The same mass properties expressed in an outer frame in which this body frame sits at `pose`.
    #[must_use]
    pub fn transformed(&self, pose: &PlanarPose) -> Self {
        Self {
            mass: self.mass,
            com: pose.transform_point(self.com),
            inertia: self.inertia,
        }
    }

    /// Two bodies rigidly joined, both expressed in the same frame (parallel-axis theorem).
    #[must_use]
    pub fn combined(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            // Two massless parts: keep any pure inertia (a massless body cannot have a CoM).
            return Self {
                mass: 0.0,
                com: self.com,
                inertia: self.inertia + other.inertia,
            };
        }
        let com = [
            (self.mass * self.com[0] + other.mass * other.com[0]) / mass,
            (self.mass * self.com[1] + other.mass * other.com[1]) / mass,
        ];
        let d2 = |p: [f64; 2]| (p[0] - com[0]).powi(2) + (p[1] - com[1]).powi(2);
        Self {
            mass,
            com,
            inertia: self.inertia
                + self.mass * d2(self.com)
                + other.inertia
                + other.mass * d2(other.com),
        }
    }
}

/// The kind of a moving joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum JointKind {
    /// A hinge with position limits.
    Revolute,
    /// A hinge without position limits.
    Continuous,
}

impl JointKind {
    /// The URDF type name.
    #[must_use]
    pub fn urdf_name(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Continuous => "continuous",
        }
    }
}

/// Limits of one joint, in the joint's own (URDF) coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// Lowest position (rad); `-inf` for a continuous joint.
    pub lower: f64,
    /// Highest position (rad); `+inf` for a continuous joint.
    pub upper: f64,
    /// Largest joint torque magnitude (N·m); `+inf` when the URDF gives none (or 0, see the loader).
    pub effort: f64,
    /// Largest speed (rad/s): a bound on |q̇| in the analytic backend (a numerical safeguard for
    /// extreme actions, never looser than one radian per step, see
    /// [`MAX_TURN_PER_STEP`](super::analytic::MAX_TURN_PER_STEP)); not enforced by the Rapier backend.
    pub velocity: f64,
}

impl JointLimits {
    /// No limit at all.
    pub const UNLIMITED: Self = Self {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
        effort: f64::INFINITY,
        velocity: f64::INFINITY,
    };

    /// Whether the position range is bounded on either side.
    #[must_use]
    pub fn has_position_limits(&self) -> bool {
        self.lower.is_finite() || self.upper.is_finite()
    }
}

/// One moving joint of the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanarJoint {
    /// The URDF joint name.
    pub name: String,
    /// Revolute or continuous.
    pub kind: JointKind,
    /// The URDF parent link (may be a link merged into the parent body).
    pub parent_link: String,
    /// The URDF child link (the head of the child body).
    pub child_link: String,
    /// The joint frame in the parent body's frame at q = 0.
    pub origin: PlanarPose,
    /// +1 when the URDF axis points along the plane normal, −1 when against it.
    pub axis_sign: f64,
    /// Position, effort and velocity limits.
    pub limits: JointLimits,
    /// Viscous damping (N·m·s/rad), from `<dynamics damping>`.
    pub damping: f64,
    /// Coulomb friction (N·m) from `<dynamics friction>`: recorded, not simulated.
    pub friction: f64,
}

/// One rigid body of the chain: a URDF link plus the links fixed to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanarBody {
    /// The head link, whose frame is the body frame.
    pub link: String,
    /// Links merged into this body through fixed joints, in URDF order.
    pub merged_links: Vec<String>,
    /// Combined mass properties in the body frame.
    pub inertia: PlanarInertia,
}

/// A named frame (one per URDF link, plus the loader's `<link>_end` tip frame where it adds one)
/// rigidly attached to a body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanarFrame {
    /// The URDF link name (or `<link>_end` for a tip frame placed from geometry).
    pub name: String,
    /// The body the link belongs to (0 = base).
    pub body: usize,
    /// The link frame in the body frame.
    pub pose: PlanarPose,
}

/// The plane of motion in the URDF root frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    /// Unit normal (the common joint axis, up to sign).
    pub normal: [f64; 3],
    /// First in-plane axis (plane x).
    pub u: [f64; 3],
    /// Second in-plane axis (plane y), `normal × u`.
    pub v: [f64; 3],
}

impl Plane {
    /// Plane coordinates of a 3-D vector; the component along the normal is dropped.
    #[must_use]
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        [dot3(p, self.u), dot3(p, self.v)]
    }

    /// The 3-D vector (root frame) of plane coordinates.
    #[must_use]
    pub fn lift(&self, p: [f64; 2]) -> [f64; 3] {
        [
            p[0] * self.u[0] + p[1] * self.v[0],
            p[0] * self.u[1] + p[1] * self.v[1],
            p[0] * self.u[2] + p[1] * self.v[2],
        ]
    }
}

pub(crate) fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A serial chain of revolute joints moving in one plane, loaded from a URDF.
///
/// Build it with [`PlanarChain::from_urdf_file`] or [`PlanarChain::from_urdf_str`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanarChain {
    name: String,
    plane: Plane,
    bodies: Vec<PlanarBody>,
    joints: Vec<PlanarJoint>,
    frames: Vec<PlanarFrame>,
    tip_frame: usize,
    notes: Vec<String>,
}

/// Below this, a mass or an inertia counts as zero.
const MASS_EPS: f64 = 1e-12;

impl PlanarChain {
    /// Assembles and checks a chain. `bodies.len()` must be `joints.len() + 1`.
    pub(crate) fn new(
        name: String,
        plane: Plane,
        bodies: Vec<PlanarBody>,
        joints: Vec<PlanarJoint>,
        frames: Vec<PlanarFrame>,
        tip_frame: usize,
        notes: Vec<String>,
    ) -> Result<Self> {
        if joints.is_empty() {
            return Err(Error::NoMovingJoint { robot: name });
        }
        if bodies.len() != joints.len() + 1 {
            return Err(Error::length("bodies", joints.len() + 1, bodies.len()));
        }
        let chain = Self {
            name,
            plane,
            bodies,
            joints,
            frames,
            tip_frame,
            notes,
        };
        chain.check_massless_dofs()?;
        chain.check_mass_matrix()?;
        Ok(chain)
    }

    /// Rejects a joint whose moving subtree has no mass, or no inertia about the joint axis at
    /// q = 0 (its mass-matrix diagonal would be zero). Checking q = 0 is enough for the subtree
    /// inertia: it can only vanish if all the subtree's mass sits on the axis in every pose.
    fn check_massless_dofs(&self) -> Result<()> {
        let zeros = vec![0.0; self.dof()];
        let poses = self.body_poses(&zeros)?;
        for (i, joint) in self.joints.iter().enumerate() {
            let axis = poses[i].compose(&joint.origin).position();
            let mut mass = 0.0;
            let mut inertia = 0.0;
            for (body, pose) in self.bodies.iter().zip(&poses).skip(i + 1) {
                let c = pose.transform_point(body.inertia.com);
                mass += body.inertia.mass;
                inertia += body.inertia.inertia
                    + body.inertia.mass * ((c[0] - axis[0]).powi(2) + (c[1] - axis[1]).powi(2));
            }
            if mass <= MASS_EPS || inertia <= MASS_EPS {
                return Err(Error::MasslessDof {
                    joint: joint.name.clone(),
                    links: self.bodies[i + 1..]
                        .iter()
                        .flat_map(|b| std::iter::once(&b.link).chain(&b.merged_links))
                        .cloned()
                        .collect(),
                    problem: if mass <= MASS_EPS {
                        "no mass"
                    } else {
                        "no inertia about its axis"
                    },
                });
            }
        }
        Ok(())
    }

    /// Rejects a mass matrix that is singular at q = 0 (an LDLᵀ pivot below `MASS_EPS` times
    /// its diagonal entry): the simulators could not solve for the accelerations. Each joint
    /// moving mass is not enough, e.g. two coincident joints with a massless body between them
    /// are one degree of freedom.
    fn check_mass_matrix(&self) -> Result<()> {
        let n = self.dof();
        let mut dynamics = super::dynamics::ChainDynamics::new(self);
        let m = dynamics.mass_matrix(&vec![0.0; n])?;
        let mut l = nalgebra::DMatrix::<f64>::zeros(n, n);
        let mut d = vec![0.0; n];
        for j in 0..n {
            d[j] = m[(j, j)] - (0..j).map(|k| l[(j, k)].powi(2) * d[k]).sum::<f64>();
            // NaN counts as singular too.
            let independent = d[j] > MASS_EPS * m[(j, j)].abs().max(MASS_EPS);
            if !independent {
                let body = &self.bodies[j];
                return Err(Error::SingularMassMatrix {
                    joint: self.joints[j].name.clone(),
                    links: std::iter::once(&body.link)
                        .chain(&body.merged_links)
                        .cloned()
                        .collect(),
                });
            }
            for i in j + 1..n {
                l[(i, j)] =
                    (m[(i, j)] - (0..j).map(|k| l[(i, k)] * l[(j, k)] * d[k]).sum::<f64>()) / d[j];
            }
        }
        Ok(())
    }

    /// The URDF robot name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of degrees of freedom (moving joints).
    #[must_use]
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The plane of motion.
    #[must_use]
    pub fn plane(&self) -> &Plane {
        &self.plane
    }

    /// The rigid bodies; `bodies()[0]` is the fixed base.
    #[must_use]
    pub fn bodies(&self) -> &[PlanarBody] {
        &self.bodies
    }

    /// The moving joints from the root to the tip.
    #[must_use]
    pub fn joints(&self) -> &[PlanarJoint] {
        &self.joints
    }

    /// One frame per URDF link, in URDF order, then the `<link>_end` tip frame if the loader
    /// placed the tip at the end of the last link's geometry (see [`super::urdf`]).
    #[must_use]
    pub fn frames(&self) -> &[PlanarFrame] {
        &self.frames
    }

    /// Index into [`Self::frames`] of the tip frame.
    #[must_use]
    pub fn tip_frame_index(&self) -> usize {
        self.tip_frame
    }

    /// The tip frame: the deepest link of the last body (a fixed child such as `tip` if any), or
    /// the end of the last link's geometry when nothing is fixed to it (see [`super::urdf`]).
    #[must_use]
    pub fn tip_frame(&self) -> &PlanarFrame {
        &self.frames[self.tip_frame]
    }

    /// Index of the frame of URDF link `name`.
    #[must_use]
    pub fn frame_index(&self, name: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.name == name)
    }

    /// What the loader merged, dropped or assumed, in plain words.
    #[must_use]
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// Makes another frame the tip (e.g. a sensor link).
    ///
    /// # Errors
    /// [`Error::UnknownName`] if the chain has no frame of that name.
    pub fn set_tip_frame(&mut self, name: &str) -> Result<()> {
        self.tip_frame = self.frame_index(name).ok_or_else(|| Error::UnknownName {
            what: "frame",
            name: name.to_owned(),
        })?;
        Ok(())
    }

    /// Replaces the limits of joint `name` (e.g. to model a damaged or weakened joint).
    ///
    /// # Errors
    /// [`Error::UnknownName`] for an unknown joint, [`Error::InvalidLimit`] for inconsistent limits.
    pub fn set_joint_limits(&mut self, name: &str, limits: JointLimits) -> Result<()> {
        let joint = self
            .joints
            .iter_mut()
            .find(|j| j.name == name)
            .ok_or_else(|| Error::UnknownName {
                what: "joint",
                name: name.to_owned(),
            })?;
        check_limits(name, &limits)?;
        joint.limits = limits;
        Ok(())
    }

    /// World gravity (a 3-D vector in the URDF root frame) projected into the plane.
    ///
    /// The component along the normal is carried by the joints' bearings and does no work.
    #[must_use]
    pub fn gravity_in_plane(&self, gravity_world: [f64; 3]) -> [f64; 2] {
        self.plane.project(gravity_world)
    }

    /// The URDF damping of every joint, in joint order.
    #[must_use]
    pub fn damping(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.damping).collect()
    }
}

/// Checks limits for consistency.
pub(crate) fn check_limits(joint: &str, limits: &JointLimits) -> Result<()> {
    let bad = |reason: String| {
        Err(Error::InvalidLimit {
            joint: joint.to_owned(),
            reason,
        })
    };
    if limits.lower.is_nan() || limits.upper.is_nan() {
        return bad("a position limit is not a number".into());
    }
    if limits.lower > limits.upper {
        return bad(format!(
            "lower {} is above upper {}",
            limits.lower, limits.upper
        ));
    }
    if limits.effort.is_nan() || limits.effort < 0.0 {
        return bad(format!(
            "effort {} is negative or not a number",
            limits.effort
        ));
    }
    if limits.velocity.is_nan() || limits.velocity < 0.0 {
        return bad(format!(
            "velocity {} is negative or not a number",
            limits.velocity
        ));
    }
    Ok(())
}
