//! Batched simulation: many episodes of one arm stepped in lockstep, each lane with its own
//! reference, and a per-lane failure mask so that one diverging arm does not spoil the others.
//!
//! [`ArmBatch`] is the interface the reaching task drives ([`crate::task::ReachTask`] evaluates
//! its episodes a batch at a time). [`ArmLoop`] implements it for any one-arm
//! [`ArmSimulator`]s by stepping them one after the other, so every user-written simulator works
//! unchanged; the built-in backends have their own: [`super::RapierBatch`] puts all lanes' arms
//! in one rapier world, and [`super::AnalyticLanes`] runs the analytic step over lanes laid out
//! for the compiler's vector units. Whatever the implementation, lane `l` of a batch must give
//! the bits one arm alone gives for the same start and references (tested in `tests/batch.rs`).

use super::analytic_lanes::AnalyticLanes;
use super::controller::JointReference;
use super::model::PlanarChain;
use super::sim_batch::{RapierBatch, DEFAULT_RAPIER_LANES};
use super::simulator::{ArmSimulator, Backend, SimConfig};
use crate::{Error, Result};

/// Most lanes in one batch: 256. Our choice, because one rapier world of 256 arms is already
/// slower per arm than one of 64 (measured), and a larger value only costs memory.
pub const MAX_LANES: usize = 256;

/// Many episodes of one arm stepped in lockstep: [`Self::reset`] starts up to [`Self::lanes`]
/// of them, [`Self::step_tracking`] steps them all by one step.
pub trait ArmBatch: Send {
    /// A short name for messages and records (the one-arm simulator's).
    fn name(&self) -> &str;
    /// The chain every lane simulates.
    fn chain(&self) -> &PlanarChain;
    /// How many episodes can run at once.
    fn lanes(&self) -> usize;
    /// Starts one episode per entry of `q0` (lane `l` at `(q0[l], qd0[l])`, time 0); lanes past
    /// `q0.len()` stay idle until the next reset.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for more starts than lanes, `q0` and `qd0` of different lengths
    /// or a start without one entry per DoF.
    fn reset(&mut self, q0: &[&[f64]], qd0: &[&[f64]]) -> Result<()>;
    /// One step of every started lane `l` tracking `references[l]`, except the lanes that have
    /// failed: `failed[l]` holds a lane's first error, the lane is not stepped any more and its
    /// state is unspecified. A lane whose step fails (a non-finite state, a mass matrix that is
    /// not positive definite: the one-arm simulator's error) gets its error here; the other
    /// lanes go on exactly as if it were not there.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] unless there is one reference and one mask entry per started
    /// lane, each reference with one entry per DoF (nothing is stepped then).
    fn step_tracking(
        &mut self,
        references: &[JointReference<'_>],
        failed: &mut [Option<Error>],
    ) -> Result<()>;
    /// Joint positions of lane `lane` (rad).
    ///
    /// # Panics
    /// For `lane >= self.lanes()`, as slice indexing does.
    fn q(&self, lane: usize) -> &[f64];
    /// Joint velocities of lane `lane` (rad/s).
    ///
    /// # Panics
    /// For `lane >= self.lanes()`.
    fn qd(&self, lane: usize) -> &[f64];
    /// Joint torques of lane `lane`'s last step (N·m).
    ///
    /// # Panics
    /// For `lane >= self.lanes()`.
    fn applied_torque(&self, lane: usize) -> &[f64];
    /// Tip position of lane `lane` in plane coordinates.
    ///
    /// # Panics
    /// For `lane >= self.lanes()`.
    fn tip_position(&self, lane: usize) -> [f64; 2] {
        self.chain()
            .tip_position(self.q(lane))
            .unwrap_or([f64::NAN, f64::NAN])
    }
}

/// Checks the shapes of a reset: at most `lanes` starts, as many velocities as positions, one
/// entry per DoF each.
pub(crate) fn check_starts(lanes: usize, dof: usize, q0: &[&[f64]], qd0: &[&[f64]]) -> Result<()> {
    if q0.len() > lanes {
        return Err(Error::length("batch starts", lanes, q0.len()));
    }
    if qd0.len() != q0.len() {
        return Err(Error::length("batch start velocities", q0.len(), qd0.len()));
    }
    for (what, xs) in [("q0", q0), ("qd0", qd0)] {
        if let Some(x) = xs.iter().find(|x| x.len() != dof) {
            return Err(Error::length(what, dof, x.len()));
        }
    }
    Ok(())
}

/// Checks the shapes of a step: one reference and one mask entry per started lane.
pub(crate) fn check_step(
    started: usize,
    dof: usize,
    references: &[JointReference<'_>],
    failed: &[Option<Error>],
) -> Result<()> {
    if references.len() != started {
        return Err(Error::length("batch references", started, references.len()));
    }
    if failed.len() != started {
        return Err(Error::length("batch failure mask", started, failed.len()));
    }
    references.iter().try_for_each(|r| r.check(dof))
}

/// [`ArmBatch`] for any one-arm simulators: lane `l` is simulator `l`, stepped in turn. The
/// default batch of a user-written simulator ([`super::SimulatorFactory::new`]).
pub struct ArmLoop {
    arms: Vec<Box<dyn ArmSimulator>>,
    started: usize,
}

impl ArmLoop {
    /// A batch of one lane per simulator.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for no simulators or more than [`MAX_LANES`];
    /// [`Error::ShapeMismatch`] if they do not all simulate the first one's DoFs.
    pub fn new(arms: Vec<Box<dyn ArmSimulator>>) -> Result<Self> {
        check_lanes(arms.len())?;
        let dof = arms[0].dof();
        if let Some(other) = arms.iter().find(|a| a.dof() != dof) {
            return Err(Error::length("batch simulator DoFs", dof, other.dof()));
        }
        Ok(Self { arms, started: 0 })
    }
}

/// `Ok` for 1..=[`MAX_LANES`] lanes.
pub(crate) fn check_lanes(lanes: usize) -> Result<()> {
    if (1..=MAX_LANES).contains(&lanes) {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: "lanes",
            value: lanes.to_string(),
            reason: format!("between 1 and {MAX_LANES}"),
        })
    }
}

impl ArmBatch for ArmLoop {
    fn name(&self) -> &str {
        self.arms[0].name()
    }

    fn chain(&self) -> &PlanarChain {
        self.arms[0].chain()
    }

    fn lanes(&self) -> usize {
        self.arms.len()
    }

    fn reset(&mut self, q0: &[&[f64]], qd0: &[&[f64]]) -> Result<()> {
        check_starts(self.arms.len(), self.arms[0].dof(), q0, qd0)?;
        for ((arm, q), qd) in self.arms.iter_mut().zip(q0).zip(qd0) {
            arm.reset(q, qd)?;
        }
        self.started = q0.len();
        Ok(())
    }

    fn step_tracking(
        &mut self,
        references: &[JointReference<'_>],
        failed: &mut [Option<Error>],
    ) -> Result<()> {
        check_step(self.started, self.arms[0].dof(), references, failed)?;
        for ((arm, r), f) in self.arms.iter_mut().zip(references).zip(failed) {
            if f.is_none() {
                if let Err(e) = arm.step_tracking(r) {
                    *f = Some(e);
                }
            }
        }
        Ok(())
    }

    fn q(&self, lane: usize) -> &[f64] {
        self.arms[lane].q()
    }

    fn qd(&self, lane: usize) -> &[f64] {
        self.arms[lane].qd()
    }

    fn applied_torque(&self, lane: usize) -> &[f64] {
        self.arms[lane].applied_torque()
    }

    fn tip_position(&self, lane: usize) -> [f64; 2] {
        self.arms[lane].tip_position()
    }
}

/// The default number of lanes of the analytic backend's batch: 32. Our choice, the fastest of
/// 8, 16, 32 and 64 in `cargo bench --bench episodes` (measured on a loaded 2-core machine).
pub const DEFAULT_ANALYTIC_LANES: usize = 32;

/// The built-in backend's batch for `config`: `config.lanes` (default: the backend's) arms.
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad config; [`Error::Simulation`] if rapier refuses the chain.
pub fn make_batch(chain: &PlanarChain, config: &SimConfig) -> Result<Box<dyn ArmBatch>> {
    config.validate()?;
    Ok(match config.backend {
        Backend::Rapier => Box::new(RapierBatch::new(
            chain,
            config,
            config.lanes.unwrap_or(DEFAULT_RAPIER_LANES),
        )?),
        Backend::Analytic => Box::new(AnalyticLanes::new(
            chain,
            config,
            config.lanes.unwrap_or(DEFAULT_ANALYTIC_LANES),
        )?),
    })
}
