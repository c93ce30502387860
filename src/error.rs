//! The crate's one error type.
use thiserror::Error;

use crate::math::StopReason;

/// Every fallible operation of the crate returns this error.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is out of its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name as it appears in the config or on the command line.
        name: &'static str,
        /// The offending value.
        value: String,
        /// What the valid range is.
        reason: String,
    },

    // --- learning ---
    /// An input of the wrong size or shape: a slice of the wrong length (e.g. a joint vector
    /// without one entry per DoF), a matrix of the wrong shape, DMP weights that are not
    /// joints × basis functions.
    #[error("shape mismatch in {what}: expected {expected}, found {found}")]
    ShapeMismatch {
        /// What was being built, combined or passed (an argument's name where there is one).
        what: &'static str,
        /// The expected size or shape.
        expected: String,
        /// The size or shape found.
        found: String,
    },
    /// A NaN or infinity where a finite number is required.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where it was found.
        what: &'static str,
    },
    /// A reward of the batch is NaN or infinite.
    #[error("reward of sample {index} is {value}: rewards must be finite")]
    NonFiniteReward {
        /// Index of the sample in the batch.
        index: usize,
        /// The reward found.
        value: f64,
    },
    /// A covariance without a Cholesky factor.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// A bound that no distribution can meet on this batch (e.g. a KL bound ε ≥ log N).
    #[error("infeasible bound `{name}` = {value}: {reason}")]
    InfeasibleBound {
        /// The bound's name (`epsilon`, `alpha`, …).
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it cannot be met.
        reason: String,
    },
    /// A dual optimisation that did not produce a usable solution.
    #[error("the {dual} dual did not converge: {reason}")]
    DualFailed {
        /// Which dual (`reps`, `hireps`, `lhireps option 3`, `gating`).
        dual: String,
        /// Why: the solver's stop reason and where it stopped, or the bound that stayed out of reach.
        reason: DualFailure,
    },
    /// A learner applied to a policy it does not handle.
    #[error("{learner} cannot update this policy: {reason}")]
    UnsupportedPolicy {
        /// The learner.
        learner: &'static str,
        /// Why.
        reason: String,
    },

    /// A task worker panicked during an earlier evaluation, so its state cannot be trusted.
    #[error("a `{task}` worker panicked during an earlier evaluation; the run cannot continue")]
    WorkerPanicked {
        /// The task whose worker panicked.
        task: String,
    },

    // --- experiment ---
    /// Reading or writing a file or directory (results, figures) failed.
    #[error("i/o error on {path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A results file or one of its parts could not be (de)serialised.
    #[error("could not (de)serialise {what}: {reason}")]
    Serialization {
        /// What was being written or read.
        what: String,
        /// The serialiser's message.
        reason: String,
    },

    /// A results directory holds results made with other settings: resuming would mix them,
    /// starting over would destroy them.
    #[error(
        "{dir} holds results made with other settings: `{setting}` was {old}, now {new}; \
         nothing was changed (choose another output directory, or delete this one to start over)"
    )]
    ResultsMismatch {
        /// The results directory.
        dir: String,
        /// The first setting that differs (a dotted path into `run.json`, e.g. `config.seed`).
        setting: String,
        /// Its value in the directory's `run.json`.
        old: String,
        /// Its value in this run.
        new: String,
    },

    /// Some configurations of a `reproduce` run failed; the others were written.
    #[error(
        "{failed} configuration(s) failed (listed above and in REPRODUCTION.md); the others were \
         written, and the finished trials of the failed ones are kept: fix the cause and run \
         the same command with --resume"
    )]
    ConfigurationsFailed {
        /// How many configurations failed.
        failed: usize,
    },

    /// A `reproduce` grid ran but its record could not be written; the configurations that had
    /// failed are listed so that their reasons are not lost with it.
    #[error(
        "the {task} grid's record could not be written ({cause}); configurations that failed: {}",
        if failed.is_empty() { "none".to_string() } else {
            failed.iter().map(|(c, e)| format!("{c}: {e}")).collect::<Vec<_>>().join("; ")
        }
    )]
    GridIncomplete {
        /// `gaussian` or `reach`.
        task: &'static str,
        /// Why the record was not written.
        cause: String,
        /// The configurations that failed (`<task>/<algo>-k<K>`, error).
        failed: Vec<(String, String)>,
    },

    /// A results file that exists but cannot be read back (truncated, edited by hand, of
    /// another format).
    #[error("results file `{path}` cannot be read: {reason}")]
    ResultsFile {
        /// The file.
        path: String,
        /// What is wrong with it, and how to recover.
        reason: String,
    },

    /// A task file (JSON or TOML) that cannot be read or does not describe a task: unknown keys,
    /// wrong types, an unknown extension.
    #[error("task file `{path}`: {reason}")]
    TaskFile {
        /// The file.
        path: String,
        /// What is wrong with it, as the parser reported it (line and column where it gives them).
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
    /// A moving joint's axis is zero, not finite or absurdly large.
    #[error("joint `{joint}` has an invalid axis {axis:?} (it must be finite, non-zero and at most 1e6 per component)")]
    InvalidAxis {
        /// The joint's name.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A joint origin with a non-finite or absurdly large value.
    #[error("joint `{joint}` has an invalid <origin>: {reason}")]
    InvalidOrigin {
        /// The joint's name.
        joint: String,
        /// Which value is wrong.
        reason: String,
    },
    /// Two links or two joints of one URDF share a name.
    #[error("the URDF has two {what}s named `{name}`: names must be unique")]
    DuplicateName {
        /// `link` or `joint`.
        what: &'static str,
        /// The repeated name.
        name: String,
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
    #[error("joint `{joint}` moves links {links:?} with {problem} (massless DoF): give them an <inertial> with mass > 0 away from the axis")]
    MasslessDof {
        /// The joint's name.
        joint: String,
        /// The URDF links the joint moves (all of them lack mass, or all their mass is on the axis).
        links: Vec<String>,
        /// `no mass` or `no inertia about its axis`.
        problem: &'static str,
    },
    /// A task's start pose lies outside a joint's position limits for some context.
    #[error("the start angle of joint `{joint}` ranges over [{}, {}] (start pose + context range), outside its limits [{}, {}]", start[0], start[1], limits[0], limits[1])]
    StartOutsideLimits {
        /// The joint's name.
        joint: String,
        /// The lowest and highest start angle over the context range (rad).
        start: [f64; 2],
        /// The joint's lower and upper limit (rad).
        limits: [f64; 2],
    },
    /// A task that cannot be learnt as configured (a via-point out of the arm's reach, a locked
    /// joint): refused before training; evaluating a trained policy on it is allowed.
    #[error("infeasible task: {problem}")]
    Infeasible {
        /// What is wrong, naming the via-point or the joint.
        problem: Infeasibility,
    },
    /// The mass matrix is singular at q = 0: a joint adds no motion independent of the joints
    /// before it (e.g. two coincident joints with massless links between them).
    #[error("the mass matrix is singular at q = 0: joint `{joint}` moves the arm like the joints before it; the links between it and its parent joint, {links:?}, have no mass or inertia (merge the joints or give the links mass)")]
    SingularMassMatrix {
        /// The joint whose degree of freedom is redundant.
        joint: String,
        /// The links of the body between it and the previous joint.
        links: Vec<String>,
    },
    /// A lock angle (`versatile damage --lock`) outside the joint's original limits.
    #[error(
        "cannot lock joint `{joint}` at {angle} rad: outside its limits [{lower}, {upper}] rad"
    )]
    LockOutsideLimits {
        /// The joint's name.
        joint: String,
        /// The angle asked for (rad).
        angle: f64,
        /// The joint's lower limit in the undamaged URDF (rad).
        lower: f64,
        /// The joint's upper limit in the undamaged URDF (rad).
        upper: f64,
    },
    /// A joint to weaken (`versatile damage --weaken`) has no effort limit.
    #[error("joint `{joint}` has no effort limit (its <limit effort> is {effort}; absent or 0 is read as unlimited): nothing to weaken; give it an effort limit first")]
    NoEffortLimit {
        /// The joint's name.
        joint: String,
        /// The effort the URDF gives (0 when absent).
        effort: f64,
    },
    /// A simulation step failed (a singular mass matrix, a rejected joint, a non-finite state).
    #[error("simulation failed: {reason}")]
    Simulation {
        /// What went wrong.
        reason: String,
    },
    /// A name (joint, link, frame) that the robot does not have.
    #[error("robot has no {what} named `{name}`")]
    UnknownName {
        /// `joint`, `link` or `frame`.
        what: &'static str,
        /// The name asked for.
        name: String,
    },

    // --- dmp ---
    /// A NaN or infinite DMP input (weight, start or goal), which would poison the whole trajectory.
    #[error("DMP `{what}`[{index}] is not finite: {value}")]
    DmpNonFinite {
        what: &'static str,
        index: usize,
        value: f64,
    },

    // --- plot ---
    /// An SVG could not be rasterised (only with the `png` feature).
    #[error("cannot render plot `{}` to PNG: {reason}", path.display())]
    PlotRender {
        path: std::path::PathBuf,
        reason: String,
    },
}

impl Error {
    /// Shorthand for [`Error::InvalidParameter`].
    pub fn invalid(
        name: &'static str,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self::InvalidParameter {
            name,
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    /// Whether this is an update that failed on its batch (a dual that did not converge, a bound
    /// the batch cannot meet, a refit that is not a valid Gaussian), which the run loop survives
    /// by keeping the old policy for that iteration.
    #[must_use]
    pub fn is_update_failure(&self) -> bool {
        matches!(
            self,
            Self::DualFailed { .. }
                | Self::InfeasibleBound { .. }
                | Self::NotPositiveDefinite { .. }
                | Self::NonFinite { .. }
        )
    }

    /// [`Error::ShapeMismatch`] for a slice of `found` entries where `expected` are needed.
    #[must_use]
    pub fn length(what: &'static str, expected: usize, found: usize) -> Self {
        Self::ShapeMismatch {
            what,
            expected: format!("{expected} entries"),
            found: format!("{found} entries"),
        }
    }

    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}

/// Why a dual solve gave no usable solution ([`Error::DualFailed`]).
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[non_exhaustive]
pub enum DualFailure {
    /// The dual is not finite where the solve starts.
    #[error("it is not finite at the starting point")]
    NotFiniteAtStart,
    /// The solver stopped short of the tolerance with a gradient too large to accept.
    #[error("{stop}, gradient {gradient_norm:.3e} after {iterations} iterations")]
    Unconverged {
        /// Why the solver stopped.
        stop: StopReason,
        /// The largest free gradient entry where it stopped.
        gradient_norm: f64,
        /// Newton iterations used.
        iterations: usize,
    },
    /// The entropy bound stayed out of reach within the KL bound however often κ was raised.
    #[error("the entropy bound could not be met after raising κ {raises} times (κ = {kappa:.4})")]
    EntropyBoundUnreachable {
        /// How often κ was raised.
        raises: usize,
        /// The last κ tried.
        kappa: f64,
    },
}

impl DualFailure {
    /// The failure of a solve that ended as `outcome` says.
    #[must_use]
    pub fn unconverged(outcome: &crate::math::NewtonOutcome) -> Self {
        Self::Unconverged {
            stop: outcome.stop,
            gradient_norm: outcome.gradient_norm,
            iterations: outcome.iterations,
        }
    }
}

/// Why a reaching task cannot be learnt as configured ([`Error::Infeasible`]).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum Infeasibility {
    /// A via-point candidate farther from the first joint than the arm's reach: the tip can
    /// never touch it.
    #[error(
        "via-point set {set} (step {step}), point {index} ({}, {}): {distance:.4} m from joint \
         `{joint}`, beyond the arm's reach of {reach:.4} m",
        point[0], point[1]
    )]
    UnreachablePoint {
        /// Index of the set in `via_points`.
        set: usize,
        /// The set's step.
        step: usize,
        /// Index of the point in its set.
        index: usize,
        /// The point (plane coordinates, m).
        point: [f64; 2],
        /// The first joint, from which distance and reach are measured.
        joint: String,
        /// The point's distance from the first joint (m).
        distance: f64,
        /// The arm's reach from the first joint (m).
        reach: f64,
    },
    /// A joint whose position limits are equal (a stuck joint of a damaged arm).
    #[error("joint `{joint}` is locked at {angle} rad (lower = upper): the task cannot move it")]
    LockedJoint {
        /// The joint's name.
        joint: String,
        /// Its lock angle (rad).
        angle: f64,
    },
}

/// Shorthand for `Result<T, versatile::Error>`.
pub type Result<T, E = Error> = std::result::Result<T, E>;
