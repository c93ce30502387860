//! The analytic backend for a batch: [`GROUP`] episodes in lockstep lanes, the step's arithmetic
//! laid out structure-of-arrays (one `[f64; GROUP]` per quantity) so that the compiler turns each
//! operation into vector instructions (AVX2 where the CPU has it, [`crate::math::simd`]'s
//! dispatch). One analytic step is ~200 ns of short dependent chains (two Newton–Euler passes,
//! the mass matrix, an LDLᵀ solve) that a core cannot overlap within one episode; independent
//! lanes fill the vector units instead.
//!
//! **Same bits as one arm**: every lane performs the scalar step's operations in the scalar
//! step's order ([`super::AnalyticArm`], [`super::dynamics`], the fdlibm `sin_cos` of
//! [`super::trig`] with the quadrant picked by selects), and Rust never fuses a multiply and an
//! add, so a lane's result is the one-arm result bit for bit. What the lanes do not do — a PD
//! torque at its effort bound, a joint past a position limit, a locked joint, an angle beyond
//! the trigonometry's fast range, a mass matrix that is not positive definite, a non-finite
//! state — sends the lane's whole step, from its state before the step, to the one-arm
//! [`super::AnalyticArm`], which gives that step's result (or its error) by definition.

// Indexing keeps the parallel per-joint and per-lane arrays readable, as in `dynamics`.
#![allow(clippy::needless_range_loop)]

use super::analytic::AnalyticArm;
use super::batch::{check_lanes, check_starts, check_step, ArmBatch};
use super::controller::{pd_torque, JointReference};
use super::model::PlanarChain;
use super::simulator::SimConfig;
use crate::{Error, Result};

/// Lanes stepped together: 4, one AVX2 register of f64 per quantity. Our choice, because the
/// Newton–Euler forward pass keeps about ten quantities live and sixteen registers hold ten
/// quantities of four lanes but not of eight.
pub const GROUP: usize = 4;

type V = [f64; GROUP];

#[inline(always)]
fn splat(x: f64) -> V {
    [x; GROUP]
}

/// Elementwise `f(a, b)`.
#[inline(always)]
fn zip(a: V, b: V, f: impl Fn(f64, f64) -> f64) -> V {
    let mut out = [0.0; GROUP];
    for l in 0..GROUP {
        out[l] = f(a[l], b[l]);
    }
    out
}

/// The lanes' `(sin x, cos x)` as [`super::trig::sin_cos`] computes them, and whether every lane
/// was in its fast range (else the caller hands those lanes to the one-arm step).
#[inline(always)]
fn sin_cos(x: V) -> (V, V, bool) {
    let mut ok = true;
    let (mut s, mut c) = ([0.0; GROUP], [0.0; GROUP]);
    for l in 0..GROUP {
        let (sl, cl, fast) = super::trig::sin_cos_fast(x[l]);
        s[l] = sl;
        c[l] = cl;
        ok &= fast;
    }
    (s, c, ok)
}

/// The chain's parameters, as [`super::ChainDynamics`] holds them.
struct Params {
    origin: Vec<[f64; 3]>,
    sign: Vec<f64>,
    mass: Vec<f64>,
    com: Vec<[f64; 2]>,
    inertia: Vec<f64>,
    damping: Vec<f64>,
}

/// Scratch of one group's passes, indexed by joint.
struct Scratch {
    pos: Vec<[V; 2]>,
    com_world: Vec<[V; 2]>,
    alpha: Vec<V>,
    force: Vec<[V; 2]>,
    /// Row-major n × n.
    matrix: Vec<V>,
    acc: Vec<V>,
    bias: Vec<V>,
    ff: Vec<V>,
    pd_max: Vec<V>,
    /// The gathered state and references, the new state, zeros (the bias pass's q̈).
    q: Vec<V>,
    qd: Vec<V>,
    q_r: Vec<V>,
    qd_r: Vec<V>,
    qdd_r: Vec<V>,
    new_q: Vec<V>,
    new_qd: Vec<V>,
    zeros: Vec<V>,
}

/// Many analytic arms stepped in lanes (see the module documentation).
pub struct AnalyticLanes {
    /// The one-arm step for the lanes the vector code does not take, and the chain's settings.
    arm: AnalyticArm,
    p: Params,
    gravity: [f64; 2],
    effort: Vec<f64>,
    lanes: usize,
    started: usize,
    /// Lane-major state and torques: lane `l`'s joint `i` at `l * dof + i`.
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    time: f64,
    scratch: Scratch,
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
        let p = Params {
            origin: chain
                .joints()
                .iter()
                .map(|j| [j.origin.x, j.origin.y, j.origin.theta])
                .collect(),
            sign: chain.joints().iter().map(|j| j.axis_sign).collect(),
            mass: bodies.iter().map(|b| b.inertia.mass).collect(),
            com: bodies.iter().map(|b| b.inertia.com).collect(),
            inertia: bodies.iter().map(|b| b.inertia.inertia).collect(),
            damping: chain.joints().iter().map(|j| j.damping).collect(),
        };
        let z = splat(0.0);
        Ok(Self {
            gravity: chain.gravity_in_plane(config.gravity_world),
            effort: arm.tracker.effort.clone(),
            arm,
            p,
            lanes,
            started: 0,
            q: vec![0.0; lanes * n],
            qd: vec![0.0; lanes * n],
            tau: vec![0.0; lanes * n],
            time: 0.0,
            scratch: Scratch {
                pos: vec![[z; 2]; n],
                com_world: vec![[z; 2]; n],
                alpha: vec![z; n],
                force: vec![[z; 2]; n],
                matrix: vec![z; n * n],
                acc: vec![z; n],
                bias: vec![z; n],
                ff: vec![z; n],
                pd_max: vec![z; n],
                q: vec![z; n],
                qd: vec![z; n],
                q_r: vec![z; n],
                qd_r: vec![z; n],
                qdd_r: vec![z; n],
                new_q: vec![z; n],
                new_qd: vec![z; n],
                zeros: vec![z; n],
            },
        })
    }

    /// One step of lanes `first..first + GROUP` (those below `self.started` and not failed) by the
    /// vector code; returns which lanes it could not take.
    #[inline(always)]
    fn step_group(
        &mut self,
        first: usize,
        references: &[JointReference<'_>],
        active: [bool; GROUP],
    ) -> [bool; GROUP] {
        let n = self.arm.chain.dof();
        let dt = self.arm.dt;
        let gains = self.arm.tracker.gains();
        let (kp, kd) = (gains.kp, gains.kd);
        // Gather: idle lanes repeat an active lane's values (their results are dropped).
        let Some(pick) = (0..GROUP).find(|&l| active[l]) else {
            return [false; GROUP];
        };
        let lane = |l: usize| if active[l] { first + l } else { first + pick };
        let Self {
            arm,
            p,
            gravity,
            effort,
            q: q_all,
            qd: qd_all,
            tau: tau_all,
            scratch,
            ..
        } = self;
        let (gravity, arm) = (*gravity, &*arm);
        // The gathered inputs leave the scratch for the passes, which write the rest of it.
        let mut q = std::mem::take(&mut scratch.q);
        let mut qd = std::mem::take(&mut scratch.qd);
        let mut q_r = std::mem::take(&mut scratch.q_r);
        let mut qd_r = std::mem::take(&mut scratch.qd_r);
        let mut qdd_r = std::mem::take(&mut scratch.qdd_r);
        let mut new_q = std::mem::take(&mut scratch.new_q);
        let mut new_qd = std::mem::take(&mut scratch.new_qd);
        let zeros = std::mem::take(&mut scratch.zeros);
        for i in 0..n {
            for l in 0..GROUP {
                let k = lane(l);
                let r = &references[k];
                q[i][l] = q_all[k * n + i];
                qd[i][l] = qd_all[k * n + i];
                q_r[i][l] = r.q[i];
                qd_r[i][l] = r.qd[i];
                qdd_r[i][l] = r.qdd[i];
            }
        }
        let mut ok = true;
        let sc = &mut *scratch;
        // Feedforward (controller::feedforward).
        if gains.feedforward {
            ok &= rnea(p, gravity, &q_r, &qd_r, &qdd_r, sc);
            for i in 0..n {
                let d = splat(p.damping[i]);
                sc.ff[i] = zip(sc.bias[i], zip(d, qd_r[i], |a, b| a * b), |a, b| a + b);
            }
        } else {
            sc.ff.iter_mut().for_each(|f| *f = splat(0.0));
        }
        for i in 0..n {
            let e = effort[i];
            for l in 0..GROUP {
                let f = sc.ff[i][l].clamp(-e, e);
                sc.ff[i][l] = f;
                sc.pd_max[i][l] = (e - f.abs()).max(0.0);
            }
        }
        // The implicit solve (Tracker::solve, first pass).
        ok &= rnea(p, gravity, &q, &qd, &zeros, sc);
        mass_matrix(p, sc, n);
        for i in 0..n {
            let damping = p.damping[i];
            let ii = i * n + i;
            for l in 0..GROUP {
                sc.matrix[ii][l] += dt * damping;
                sc.acc[i][l] = sc.ff[i][l] - sc.bias[i][l] - damping * qd[i][l];
                sc.matrix[ii][l] += dt * kd + dt * dt * kp;
                sc.acc[i][l] += kp * (q_r[i][l] + dt * qd_r[i][l] - q[i][l] - dt * qd[i][l])
                    + kd * (qd_r[i][l] - qd[i][l]);
            }
        }
        let spd = ldlt(n, &mut sc.matrix, &mut sc.acc);
        let mut slow = [false; GROUP];
        for l in 0..GROUP {
            slow[l] = !ok || !spd[l];
        }
        // A PD torque beyond its bound re-solves with the bound: the one-arm step's business.
        for i in 0..n {
            for l in 0..GROUP {
                let qd_new = qd[i][l] + dt * sc.acc[i][l];
                let q_new = q[i][l] + dt * qd_new;
                let tau = pd_torque(&gains, dt, q_r[i][l], qd_r[i][l], q_new, qd_new);
                slow[l] |= tau.abs() > sc.pd_max[i][l];
                // Integrate (AnalyticArm::integrate): the speed bound, then the position.
                let speed = arm.speed[i];
                let v = (qd[i][l] + dt * sc.acc[i][l]).clamp(-speed, speed);
                new_qd[i][l] = v;
                new_q[i][l] = q[i][l] + dt * v;
                slow[l] |= new_q[i][l] < arm.lower[i] || new_q[i][l] > arm.upper[i];
            }
        }
        for l in 0..GROUP {
            if !active[l] || slow[l] {
                continue;
            }
            // check_finite_state's sum, in its order.
            let sq: f64 = (0..n).map(|i| new_q[i][l]).sum();
            let sqd: f64 = (0..n).map(|i| new_qd[i][l]).sum();
            if !(sq + sqd).is_finite() {
                slow[l] = true;
                continue;
            }
            let k = first + l;
            let r = &references[k];
            for i in 0..n {
                q_all[k * n + i] = new_q[i][l];
                qd_all[k * n + i] = new_qd[i][l];
                let pd = pd_torque(&gains, dt, r.q[i], r.qd[i], new_q[i][l], new_qd[i][l]);
                tau_all[k * n + i] = sc.ff[i][l] + pd;
            }
        }
        (sc.q, sc.qd, sc.q_r, sc.qd_r, sc.qdd_r) = (q, qd, q_r, qd_r, qdd_r);
        (sc.new_q, sc.new_qd, sc.zeros) = (new_q, new_qd, zeros);
        slow
    }
}

/// Recursive Newton–Euler over the lanes, as `ChainDynamics::rnea_body` computes it: the
/// torques into `sc.bias` and the kinematics the mass matrix reads into `sc`. False if an angle left the
/// trigonometry's fast range in some lane.
#[inline(always)]
fn rnea(p: &Params, gravity: [f64; 2], q: &[V], qd: &[V], qdd: &[V], sc: &mut Scratch) -> bool {
    let n = q.len();
    let mut ok = true;
    let (mut x, mut y, mut theta) = (splat(0.0), splat(0.0), splat(0.0));
    let (mut s, mut c) = (splat(0.0), splat(1.0));
    let (mut omega, mut alpha) = (splat(0.0), splat(0.0));
    let mut acc = [splat(-gravity[0]), splat(-gravity[1])];
    for k in 0..n {
        let [ox, oy, ot] = p.origin[k];
        let sign = p.sign[k];
        let [cx, cy] = p.com[k];
        let m = p.mass[k];
        let mut r = [splat(0.0), splat(0.0)];
        let mut th = splat(0.0);
        for l in 0..GROUP {
            let d = [c[l] * ox - s[l] * oy, s[l] * ox + c[l] * oy];
            acc[0][l] = acc[0][l] - alpha[l] * d[1] - omega[l] * omega[l] * d[0];
            acc[1][l] = acc[1][l] + alpha[l] * d[0] - omega[l] * omega[l] * d[1];
            x[l] += d[0];
            y[l] += d[1];
            theta[l] += ot + sign * q[k][l];
            th[l] = theta[l];
        }
        let (sn, cs, fast) = sin_cos(th);
        ok &= fast;
        (s, c) = (sn, cs);
        for l in 0..GROUP {
            omega[l] += sign * qd[k][l];
            alpha[l] += sign * qdd[k][l];
            r[0][l] = c[l] * cx - s[l] * cy;
            r[1][l] = s[l] * cx + c[l] * cy;
        }
        for l in 0..GROUP {
            sc.pos[k][0][l] = x[l];
            sc.pos[k][1][l] = y[l];
            sc.com_world[k][0][l] = x[l] + r[0][l];
            sc.com_world[k][1][l] = y[l] + r[1][l];
            sc.alpha[k][l] = alpha[l];
            sc.force[k][0][l] =
                m * (acc[0][l] - alpha[l] * r[1][l] - omega[l] * omega[l] * r[0][l]);
            sc.force[k][1][l] =
                m * (acc[1][l] + alpha[l] * r[0][l] - omega[l] * omega[l] * r[1][l]);
        }
    }
    let mut force = [splat(0.0), splat(0.0)];
    let mut moment = splat(0.0);
    let mut child = [splat(0.0), splat(0.0)];
    for k in (0..n).rev() {
        let inertia = p.inertia[k];
        let sign = p.sign[k];
        for l in 0..GROUP {
            let f = [sc.force[k][0][l], sc.force[k][1][l]];
            let pk = [sc.pos[k][0][l], sc.pos[k][1][l]];
            let r = [sc.com_world[k][0][l] - pk[0], sc.com_world[k][1][l] - pk[1]];
            let lever = [child[0][l] - pk[0], child[1][l] - pk[1]];
            let lever = if k + 1 < n { lever } else { [0.0, 0.0] };
            let fo = [force[0][l], force[1][l]];
            moment[l] += inertia * sc.alpha[k][l]
                + (r[0] * f[1] - r[1] * f[0])
                + (lever[0] * fo[1] - lever[1] * fo[0]);
            force[0][l] = fo[0] + f[0];
            force[1][l] = fo[1] + f[1];
            sc.bias[k][l] = sign * moment[l];
            child[0][l] = pk[0];
            child[1][l] = pk[1];
        }
    }
    ok
}

/// The mass matrix from the last pass's kinematics, as `mass_matrix_from_kinematics`.
#[inline(always)]
fn mass_matrix(p: &Params, sc: &mut Scratch, n: usize) {
    let (mut s_i, mut s_mc0, mut s_mc1, mut s_m) = (splat(0.0), splat(0.0), splat(0.0), 0.0);
    for j in (0..n).rev() {
        let m = p.mass[j];
        let inertia = p.inertia[j];
        for l in 0..GROUP {
            let c = [sc.com_world[j][0][l], sc.com_world[j][1][l]];
            s_i[l] += inertia + m * (c[0] * c[0] + c[1] * c[1]);
            s_mc0[l] += m * c[0];
            s_mc1[l] += m * c[1];
        }
        s_m += m;
        for i in 0..=j {
            let sij = p.sign[i] * p.sign[j];
            for l in 0..GROUP {
                let pi = [sc.pos[i][0][l], sc.pos[i][1][l]];
                let pj = [sc.pos[j][0][l], sc.pos[j][1][l]];
                let value = s_i[l] - (pi[0] + pj[0]) * s_mc0[l] - (pi[1] + pj[1]) * s_mc1[l]
                    + (pi[0] * pj[0] + pi[1] * pj[1]) * s_m;
                let value = sij * value;
                sc.matrix[i * n + j][l] = value;
                sc.matrix[j * n + i][l] = value;
            }
        }
    }
}

/// LDLᵀ solve over the lanes, as `ChainDynamics::ldlt_body`; per lane whether `a` was SPD.
#[inline(always)]
fn ldlt(n: usize, a: &mut [V], b: &mut [V]) -> [bool; GROUP] {
    let mut spd = [true; GROUP];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            for l in 0..GROUP {
                let x = a[j * n + k][l];
                d[l] -= x * x * a[k * n + k][l];
            }
        }
        let mut inv = [0.0; GROUP];
        for l in 0..GROUP {
            spd[l] &= d[l] > 0.0 && d[l].is_finite();
            inv[l] = 1.0 / d[l];
        }
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[j * n + i];
            for k in 0..j {
                for l in 0..GROUP {
                    s[l] -= a[i * n + k][l] * a[j * n + k][l] * a[k * n + k][l];
                }
            }
            for l in 0..GROUP {
                a[i * n + j][l] = s[l] * inv[l];
            }
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            for l in 0..GROUP {
                s[l] -= a[i * n + k][l] * b[k][l];
            }
        }
        b[i] = s;
    }
    for i in 0..n {
        for l in 0..GROUP {
            b[i][l] /= a[i * n + i][l];
        }
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            for l in 0..GROUP {
                s[l] -= a[k * n + i][l] * b[k][l];
            }
        }
        b[i] = s;
    }
    spd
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
        let lanes_ok = !self.arm.locked.contains(&true);
        for first in (0..self.started).step_by(GROUP) {
            let mut active = [false; GROUP];
            for (l, a) in active.iter_mut().enumerate() {
                *a = first + l < self.started && failed[first + l].is_none();
            }
            let slow = if lanes_ok {
                crate::math::simd::dispatch(|| self.step_group(first, references, active))
            } else {
                active
            };
            for l in 0..GROUP {
                let k = first + l;
                if !(active[l] && slow[l]) {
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
        let mut lanes = AnalyticLanes::new(&chain, &SimConfig::default(), GROUP).unwrap();
        let q0: Vec<[f64; 3]> = (0..GROUP)
            .map(|l| [3.0 - 0.1 * l as f64, 0.1, 0.0])
            .collect();
        let starts: Vec<&[f64]> = q0.iter().map(|q| q.as_slice()).collect();
        let zeros = [0.0; 3];
        lanes.reset(&starts, &[zeros.as_slice(); GROUP]).unwrap();
        let refs: Vec<JointReference<'_>> = q0
            .iter()
            .map(|q| JointReference::new(q, &zeros, &zeros))
            .collect();
        for _ in 0..10 {
            let slow = lanes.step_group(0, &refs, [true; GROUP]);
            assert_eq!(slow, [false; GROUP]);
            lanes.time += lanes.arm.dt;
        }
    }
}
