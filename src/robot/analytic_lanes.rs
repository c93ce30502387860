//! The analytic backend for a batch: episodes in lockstep lanes, [`GROUP`] at a time in one
//! AVX register per quantity where the CPU has AVX2 ([`crate::math::lanes`]; plain arrays
//! elsewhere). One analytic step is ~200 ns of short dependent chains (two Newton–Euler passes,
//! the mass matrix, an LDLᵀ solve) that a core cannot overlap within one episode; independent
//! lanes fill the vector units instead.
//!
//! **Same bits as one arm**: every lane performs the scalar step's operations in the scalar
//! step's order ([`super::lanes_step`]: [`super::AnalyticArm`], [`super::dynamics`], the fdlibm
//! `sin_cos` of [`super::trig`] with the quadrant picked by selects), and neither Rust nor the
//! lanes fuse a multiply and an add, so a lane's result is the one-arm result bit for bit. What
//! the lanes do not do — a PD torque at its effort bound, a joint past a position limit, a
//! locked joint, an angle beyond the trigonometry's fast range, a mass matrix that is not
//! positive definite, a non-finite state, a chain of more than eight joints (`MAX_LANE_DOF`) — sends
//! the lane's whole step, from its state before the step, to the one-arm
//! [`super::AnalyticArm`], which gives that step's result (or its error) by definition.

// Indexing keeps the parallel per-joint and per-lane arrays readable, as in `dynamics`.
#![allow(clippy::needless_range_loop)]

use super::analytic::AnalyticArm;
use super::batch::{check_lanes, check_starts, check_step, ArmBatch};
use super::controller::JointReference;
use super::lanes_step::{step_group, GroupInput, LaneJoint, LaneSettings, MAX_LANE_DOF};
use super::model::PlanarChain;
use super::simulator::SimConfig;
use crate::math::lanes::{dispatch_lanes, Lanes4, WithLanes};
use crate::{Error, Result};

/// Lanes stepped together: 4, one AVX register of f64 per quantity.
pub const GROUP: usize = 4;

/// Many analytic arms stepped in lanes (see the module documentation).
pub struct AnalyticLanes {
    /// The one-arm step for the lanes the vector code does not take, and the chain's settings.
    arm: AnalyticArm,
    joints: Vec<LaneJoint>,
    gravity: [f64; 2],
    lanes: usize,
    started: usize,
    /// Lane-major state and torques: lane `l`'s joint `i` at `l * dof + i`.
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    time: f64,
    /// Per lane: the vector code could not take its last step.
    slow: Vec<bool>,
}

impl AnalyticLanes {
    /// `lanes` analytic arms of `chain`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad config or `lanes` outside 1..=[`super::MAX_LANES`].
    pub fn new(chain: &PlanarChain, config: &SimConfig, lanes: usize) -> Result<Self> {
        check_lanes(lanes)?;
        let arm = AnalyticArm::new(chain, config)?;
        let n = chain.dof();
        let bodies = &chain.bodies()[1..];
        let joints = (0..n)
            .map(|i| {
                let j = &chain.joints()[i];
                let b = &bodies[i].inertia;
                LaneJoint {
                    origin: [j.origin.x, j.origin.y, j.origin.theta],
                    sign: j.axis_sign,
                    mass: b.mass,
                    com: b.com,
                    inertia: b.inertia,
                    damping: j.damping,
                    effort: arm.tracker.effort[i],
                    speed: arm.speed[i],
                    lower: arm.lower[i],
                    upper: arm.upper[i],
                }
            })
            .collect();
        Ok(Self {
            gravity: chain.gravity_in_plane(config.gravity_world),
            arm,
            joints,
            lanes,
            started: 0,
            q: vec![0.0; lanes * n],
            qd: vec![0.0; lanes * n],
            tau: vec![0.0; lanes * n],
            time: 0.0,
            slow: vec![false; lanes],
        })
    }

    /// One step of every started, not failed lane by the vector code, marking in `self.slow` the
    /// lanes it could not take.
    fn step_lanes(&mut self, references: &[JointReference<'_>], failed: &[Option<Error>]) {
        let gains = self.arm.tracker.gains();
        let settings = LaneSettings {
            gravity: self.gravity,
            dt: self.arm.dt,
            kp: gains.kp,
            kd: gains.kd,
            feedforward: gains.feedforward,
        };
        dispatch_lanes(Groups {
            lanes: self,
            settings,
            references,
            failed,
        });
    }
}

/// The vector step of every group of lanes, generic over the lanes' implementation.
struct Groups<'a, 'r> {
    lanes: &'a mut AnalyticLanes,
    settings: LaneSettings,
    references: &'a [JointReference<'r>],
    failed: &'a [Option<Error>],
}

impl WithLanes for Groups<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn run<V: Lanes4>(self) {
        match self.lanes.joints.len() {
            1 => self.run_n::<V, 1>(),
            2 => self.run_n::<V, 2>(),
            3 => self.run_n::<V, 3>(),
            4 => self.run_n::<V, 4>(),
            5 => self.run_n::<V, 5>(),
            6 => self.run_n::<V, 6>(),
            7 => self.run_n::<V, 7>(),
            8 => self.run_n::<V, 8>(),
            n => {
                // No joints, or more than MAX_LANE_DOF: the one-arm step.
                debug_assert!(n == 0 || n > MAX_LANE_DOF);
                let started = self.lanes.started;
                self.lanes.slow[..started]
                    .iter_mut()
                    .for_each(|s| *s = true);
            }
        }
    }
}

impl<'r> Groups<'_, 'r> {
    #[inline(always)]
    fn run_n<V: Lanes4, const N: usize>(self) {
        let Self {
            lanes,
            settings,
            references,
            failed,
        } = self;
        let AnalyticLanes {
            joints,
            started,
            q: q_all,
            qd: qd_all,
            tau: tau_all,
            slow,
            ..
        } = lanes;
        let Ok(joints) = <&[LaneJoint; N]>::try_from(joints.as_slice()) else {
            return;
        };
        for first in (0..*started).step_by(GROUP) {
            let mut active = [false; GROUP];
            for l in 0..GROUP {
                active[l] = first + l < *started && failed[first + l].is_none();
            }
            // Idle lanes repeat an active lane's values (their results are dropped).
            let Some(pick) = (0..GROUP).find(|&l| active[l]) else {
                continue;
            };
            let mut lane = [first + pick; GROUP];
            for l in 0..GROUP {
                if active[l] {
                    lane[l] = first + l;
                }
            }
            // Lane by lane (plain loops: the compiler keeps them inline), then joint by joint.
            let mut gathered = [[[0.0; GROUP]; N]; 5];
            for l in 0..GROUP {
                let k = lane[l];
                let r = &references[k];
                let rows: [&[f64]; 5] = [
                    &q_all[k * N..(k + 1) * N],
                    &qd_all[k * N..(k + 1) * N],
                    &r.q[..N],
                    &r.qd[..N],
                    &r.qdd[..N],
                ];
                for (g, row) in gathered.iter_mut().zip(rows) {
                    for i in 0..N {
                        g[i][l] = row[i];
                    }
                }
            }
            let zero = V::splat(0.0);
            let mut input = GroupInput {
                q: [zero; N],
                qd: [zero; N],
                q_r: [zero; N],
                qd_r: [zero; N],
                qdd_r: [zero; N],
            };
            for i in 0..N {
                input.q[i] = V::from_array(gathered[0][i]);
                input.qd[i] = V::from_array(gathered[1][i]);
                input.q_r[i] = V::from_array(gathered[2][i]);
                input.qd_r[i] = V::from_array(gathered[3][i]);
                input.qdd_r[i] = V::from_array(gathered[4][i]);
            }
            let out = step_group(joints, &settings, &input);
            let lane_slow = V::mask_to_array(out.slow);
            let (mut q, mut qd, mut tau) =
                ([[0.0; GROUP]; N], [[0.0; GROUP]; N], [[0.0; GROUP]; N]);
            for i in 0..N {
                (q[i], qd[i], tau[i]) = (
                    out.q[i].to_array(),
                    out.qd[i].to_array(),
                    out.tau[i].to_array(),
                );
            }
            for l in 0..GROUP {
                if !active[l] {
                    continue;
                }
                let k = first + l;
                slow[k] = lane_slow[l];
                if lane_slow[l] {
                    continue;
                }
                let rows = (
                    &mut q_all[k * N..(k + 1) * N],
                    &mut qd_all[k * N..(k + 1) * N],
                    &mut tau_all[k * N..(k + 1) * N],
                );
                for i in 0..N {
                    rows.0[i] = q[i][l];
                    rows.1[i] = qd[i][l];
                    rows.2[i] = tau[i][l];
                }
            }
        }
    }
}

impl ArmBatch for AnalyticLanes {
    fn name(&self) -> &str {
        "analytic"
    }

    fn chain(&self) -> &PlanarChain {
        &self.arm.chain
    }

    fn lanes(&self) -> usize {
        self.lanes
    }

    fn reset(&mut self, q0: &[&[f64]], qd0: &[&[f64]]) -> Result<()> {
        let n = self.arm.chain.dof();
        check_starts(self.lanes, n, q0, qd0)?;
        for (l, (q, qd)) in q0.iter().zip(qd0).enumerate() {
            self.q[l * n..(l + 1) * n].copy_from_slice(q);
            self.qd[l * n..(l + 1) * n].copy_from_slice(qd);
        }
        self.tau.iter_mut().for_each(|t| *t = 0.0);
        self.time = 0.0;
        self.started = q0.len();
        Ok(())
    }

    fn step_tracking(
        &mut self,
        references: &[JointReference<'_>],
        failed: &mut [Option<Error>],
    ) -> Result<()> {
        let n = self.arm.chain.dof();
        check_step(self.started, n, references, failed)?;
        // A locked joint is held by impulses the lanes do not do: every lane takes the one-arm step.
        if self.arm.locked.contains(&true) {
            self.slow.iter_mut().for_each(|s| *s = true);
        } else {
            self.slow.iter_mut().for_each(|s| *s = false);
            self.step_lanes(references, failed);
        }
        for k in 0..self.started {
            if !self.slow[k] || failed[k].is_some() {
                continue;
            }
            let r = k * n..(k + 1) * n;
            self.arm
                .set_state(&self.q[r.clone()], &self.qd[r.clone()], self.time);
            match super::ArmSimulator::step_tracking(&mut self.arm, &references[k]) {
                Ok(()) => {
                    self.q[r.clone()].copy_from_slice(&self.arm.q);
                    self.qd[r.clone()].copy_from_slice(&self.arm.qd);
                    self.tau[r].copy_from_slice(&self.arm.tau);
                }
                Err(e) => failed[k] = Some(e),
            }
        }
        self.time += self.arm.dt;
        Ok(())
    }

    fn q(&self, lane: usize) -> &[f64] {
        let n = self.arm.chain.dof();
        &self.q[lane * n..(lane + 1) * n]
    }

    fn qd(&self, lane: usize) -> &[f64] {
        let n = self.arm.chain.dof();
        &self.qd[lane * n..(lane + 1) * n]
    }

    fn applied_torque(&self, lane: usize) -> &[f64] {
        let n = self.arm.chain.dof();
        &self.tau[lane * n..(lane + 1) * n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ordinary tracking step takes the vector code in every lane (no lane handed over).
    #[test]
    fn ordinary_steps_stay_in_the_lanes() {
        let chain = PlanarChain::from_urdf_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/robots/planar_3link.urdf"
        ))
        .unwrap();
        let lanes = 2 * GROUP + 1;
        let mut batch = AnalyticLanes::new(&chain, &SimConfig::default(), lanes).unwrap();
        let q0: Vec<[f64; 3]> = (0..lanes)
            .map(|l| [3.0 - 0.1 * l as f64, 0.1, 0.0])
            .collect();
        let starts: Vec<&[f64]> = q0.iter().map(|q| q.as_slice()).collect();
        let zeros = [0.0; 3];
        batch
            .reset(&starts, &vec![zeros.as_slice(); lanes])
            .unwrap();
        let refs: Vec<JointReference<'_>> = q0
            .iter()
            .map(|q| JointReference::new(q, &zeros, &zeros))
            .collect();
        let mut failed: Vec<Option<Error>> = (0..lanes).map(|_| None).collect();
        for _ in 0..10 {
            batch.step_tracking(&refs, &mut failed).unwrap();
            assert_eq!(batch.slow, vec![false; lanes]);
        }
        assert!(failed.iter().all(Option::is_none));
    }

    /// The portable lanes give the bits the dispatched (AVX2 here) lanes give.
    #[test]
    fn portable_and_dispatched_lanes_agree() {
        let chain = PlanarChain::from_urdf_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/robots/planar_5link.urdf"
        ))
        .unwrap();
        let config = SimConfig::default().with_gravity([0.0, -9.81, 0.0]);
        let lanes = GROUP + 2;
        let n = chain.dof();
        let mut batches = [(); 2].map(|()| AnalyticLanes::new(&chain, &config, lanes).unwrap());
        let q0: Vec<Vec<f64>> = (0..lanes)
            .map(|l| (0..n).map(|i| 0.3 * i as f64 - 0.07 * l as f64).collect())
            .collect();
        let starts: Vec<&[f64]> = q0.iter().map(Vec::as_slice).collect();
        let zeros = vec![0.0; n];
        let velocities = vec![zeros.as_slice(); lanes];
        let failed: Vec<Option<Error>> = (0..lanes).map(|_| None).collect();
        for b in &mut batches {
            b.reset(&starts, &velocities).unwrap();
        }
        let targets: Vec<Vec<f64>> = q0
            .iter()
            .map(|q| q.iter().map(|x| x + 0.2).collect())
            .collect();
        let refs: Vec<JointReference<'_>> = targets
            .iter()
            .map(|q| JointReference::new(q, &zeros, &zeros))
            .collect();
        for _ in 0..20 {
            let [a, b] = &mut batches;
            a.step_lanes(&refs, &failed);
            let gains = b.arm.tracker.gains();
            Groups {
                settings: LaneSettings {
                    gravity: b.gravity,
                    dt: b.arm.dt,
                    kp: gains.kp,
                    kd: gains.kd,
                    feedforward: gains.feedforward,
                },
                lanes: b,
                references: &refs,
                failed: &failed,
            }
            .run::<crate::math::lanes::Array4>();
            let bits = |x: &AnalyticLanes| -> Vec<u64> {
                x.q.iter()
                    .chain(&x.qd)
                    .chain(&x.tau)
                    .map(|v| v.to_bits())
                    .collect()
            };
            assert_eq!(bits(a), bits(b));
            assert_eq!(a.slow, b.slow);
            assert_eq!(a.slow, vec![false; lanes]);
        }
    }
}
