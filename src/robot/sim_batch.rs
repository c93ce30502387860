//! The rapier2d backend for a batch: one rapier world holding one arm per lane, stepped by one
//! `PhysicsPipeline::step` (a step costs a fixed ≈ 1.4 µs plus ≈ 1.75 µs per arm, so the fixed
//! part is shared by the lanes; see `benches/episodes.rs`).
//!
//! Every arm is built exactly as [`super::RapierArm`] builds its one (same bodies, joints,
//! motors, limits, locked joints, damping; [`super::sim`]), each with its own fixed base, and
//! lane `l` gives the bits of one arm alone. Two things keep it so:
//! - **every base at the origin**: an arm elsewhere has other f32 world coordinates, and their
//!   rounding changes its trajectory (by 4e-5 rad over an episode, measured with bases a metre
//!   apart), so the arms overlap in space;
//! - **no colliders**: they would not change the arms (each arm has none in the one-arm world
//!   either), but overlapping arms with colliders make the broad phase test every pair, a cost
//!   that grows with the square of the lanes (0.56× the speed at 256 arms, measured).
//!
//! A lane that fails (a non-finite state) is parked: its motors and torques are switched off and
//! its bodies and multibody restored from the q = 0 snapshot, so that it stays finite while the
//! other lanes go on. Lanes past the started ones rest at q = 0 without motors.

use rapier2d::prelude::{IntegrationParameters, PhysicsPipeline};

use super::batch::{check_lanes, check_starts, check_step, ArmBatch};
use super::controller::{pd_torque, JointReference, Tracker};
use super::model::PlanarChain;
use super::sim_arm::{integration_parameters, ArmHandles, World};
use super::simulator::{check_finite_state, SimConfig};
use crate::{Error, Result};

/// The default number of arms per rapier world: 32. Our choice, from `cargo bench --bench
/// episodes` on the 3-link arm: per-core episodes/s rise steeply up to 16 arms and flatten
/// between 32 and 64, and a batch larger than a worker's share of an iteration's episodes
/// only steps idle arms.
pub const DEFAULT_RAPIER_LANES: usize = 32;

/// Many rapier arms in one world (see the module documentation).
pub struct RapierBatch {
    chain: PlanarChain,
    tracker: Tracker,
    dt: f64,
    gravity: [f64; 2],
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    world: World,
    snapshot: World,
    arms: Vec<ArmHandles>,
    /// Lane-major state and torques: lane `l`'s joint `i` at `l * dof + i`.
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    ff: Vec<f64>,
    pd_max: Vec<f64>,
    time: f64,
    started: usize,
}

impl RapierBatch {
    /// `lanes` rapier arms of `chain` in one world, at rest at q = 0.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad config or `lanes` outside 1..=[`super::MAX_LANES`];
    /// [`Error::Simulation`] if rapier rejects a joint.
    pub fn new(chain: &PlanarChain, config: &SimConfig, lanes: usize) -> Result<Self> {
        config.validate()?;
        check_lanes(lanes)?;
        let n = chain.dof();
        let mut world = World::new();
        let arms = (0..lanes)
            .map(|_| ArmHandles::insert(&mut world, chain, config))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            chain: chain.clone(),
            tracker: Tracker::new(chain, config)?,
            dt: config.dt,
            gravity: chain.gravity_in_plane(config.gravity_world),
            pipeline: PhysicsPipeline::new(),
            params: integration_parameters(config),
            snapshot: world.clone(),
            world,
            arms,
            q: vec![0.0; lanes * n],
            qd: vec![0.0; lanes * n],
            tau: vec![0.0; lanes * n],
            ff: vec![0.0; lanes * n],
            pd_max: vec![0.0; lanes * n],
            time: 0.0,
            started: 0,
        })
    }

    /// Switches lane `l`'s motors and torques off and restores its bodies from the snapshot.
    fn park(&mut self, l: usize) -> Result<()> {
        let n = self.chain.dof();
        let zeros = vec![0.0; n];
        let arm = &self.arms[l];
        arm.actuate(&mut self.world, &self.tracker.gains(), &zeros, &zeros, None)?;
        arm.restore(&mut self.world, &self.snapshot)
    }
}

impl ArmBatch for RapierBatch {
    fn name(&self) -> &str {
        "rapier"
    }

    fn chain(&self) -> &PlanarChain {
        &self.chain
    }

    fn lanes(&self) -> usize {
        self.arms.len()
    }

    fn reset(&mut self, q0: &[&[f64]], qd0: &[&[f64]]) -> Result<()> {
        let n = self.chain.dof();
        check_starts(self.arms.len(), n, q0, qd0)?;
        self.world.clone_from(&self.snapshot);
        self.time = 0.0;
        self.started = 0;
        for (l, (q, qd)) in q0.iter().zip(qd0).enumerate() {
            self.arms[l].set_start(&mut self.world, q, qd)?;
        }
        self.tau.iter_mut().for_each(|t| *t = 0.0);
        for l in 0..q0.len() {
            let r = l * n..(l + 1) * n;
            self.arms[l].read_state(
                &self.world,
                &mut self.q[r.clone()],
                &mut self.qd[r.clone()],
            )?;
            check_finite_state(&self.q[r.clone()], &self.qd[r], self.time)?;
        }
        self.started = q0.len();
        Ok(())
    }

    fn step_tracking(
        &mut self,
        references: &[JointReference<'_>],
        failed: &mut [Option<Error>],
    ) -> Result<()> {
        let n = self.chain.dof();
        check_step(self.started, n, references, failed)?;
        let gains = self.tracker.gains();
        for (l, (reference, f)) in references.iter().zip(failed.iter()).enumerate() {
            if f.is_some() {
                continue;
            }
            let r = l * n..(l + 1) * n;
            self.tracker.feedforward(reference);
            self.ff[r.clone()].copy_from_slice(&self.tracker.ff);
            self.pd_max[r].copy_from_slice(&self.tracker.pd_max);
            self.arms[l].actuate(
                &mut self.world,
                &gains,
                &self.tracker.ff,
                &self.tracker.pd_max,
                Some((reference.q, reference.qd)),
            )?;
        }
        self.world
            .step(&mut self.pipeline, &self.params, self.gravity);
        self.time += self.dt;
        for (l, (reference, f)) in references.iter().zip(failed.iter_mut()).enumerate() {
            if f.is_some() {
                continue;
            }
            let r = l * n..(l + 1) * n;
            let (q, qd) = (&mut self.q[r.clone()], &mut self.qd[r.clone()]);
            let state = self.arms[l]
                .read_state(&self.world, q, qd)
                .and_then(|()| check_finite_state(q, qd, self.time));
            if let Err(e) = state {
                *f = Some(e);
                self.park(l)?;
                continue;
            }
            for i in 0..n {
                let k = l * n + i;
                let pd = pd_torque(
                    &gains,
                    self.dt,
                    reference.q[i],
                    reference.qd[i],
                    self.q[k],
                    self.qd[k],
                );
                let bound = self.pd_max[k];
                self.tau[k] = self.ff[k] + pd.clamp(-bound, bound);
            }
        }
        Ok(())
    }

    fn q(&self, lane: usize) -> &[f64] {
        let n = self.chain.dof();
        &self.q[lane * n..(lane + 1) * n]
    }

    fn qd(&self, lane: usize) -> &[f64] {
        let n = self.chain.dof();
        &self.qd[lane * n..(lane + 1) * n]
    }

    fn applied_torque(&self, lane: usize) -> &[f64] {
        let n = self.chain.dof();
        &self.tau[lane * n..(lane + 1) * n]
    }
}
