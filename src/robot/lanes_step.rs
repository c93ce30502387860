//! One analytic tracking step of four arms at once, on [`Lanes4`]: the operations of
//! [`super::AnalyticArm`]'s step (the feedforward and bias passes of `ChainDynamics::rnea_body`,
//! `mass_matrix_from_kinematics`, the implicit solve's system, `ldlt_body`, the integration),
//! one for one and in the same order, for a chain of `N` joints known at compile time so that
//! every quantity stays in a register.
//!
//! What the step does not do (see [`super::AnalyticLanes`]) it reports in [`GroupStep::slow`]
//! instead: those lanes' results are meaningless and the caller takes the one-arm step.

// Indexing keeps the parallel per-joint arrays readable, as in `dynamics`.
#![allow(clippy::needless_range_loop)]

use super::trig::sin_cos_lanes;
use crate::math::lanes::Lanes4;

/// Most joints the lanes step: 8. Our choice, because each size is compiled separately and the
/// chains we simulate have 2 to 7 joints; a longer chain takes the one-arm step in every lane.
pub(super) const MAX_LANE_DOF: usize = 8;

/// One joint and the body it moves, as the one-arm step sees them.
#[derive(Debug, Clone, Copy)]
pub(super) struct LaneJoint {
    /// The joint's origin in its parent (x, y, θ).
    pub origin: [f64; 3],
    pub sign: f64,
    pub mass: f64,
    pub com: [f64; 2],
    pub inertia: f64,
    pub damping: f64,
    pub effort: f64,
    /// The |q̇| bound of `AnalyticArm::integrate`.
    pub speed: f64,
    pub lower: f64,
    pub upper: f64,
}

/// The settings of a step shared by every lane.
#[derive(Debug, Clone, Copy)]
pub(super) struct LaneSettings {
    pub gravity: [f64; 2],
    pub dt: f64,
    pub kp: f64,
    pub kd: f64,
    pub feedforward: bool,
}

/// The inputs of one group: state and reference, per joint.
pub(super) struct GroupInput<V, const N: usize> {
    pub q: [V; N],
    pub qd: [V; N],
    pub q_r: [V; N],
    pub qd_r: [V; N],
    pub qdd_r: [V; N],
}

/// The outputs of one group: the new state and the applied torques, per joint, and the lanes
/// whose step the one-arm code must take.
pub(super) struct GroupStep<V: Lanes4, const N: usize> {
    pub q: [V; N],
    pub qd: [V; N],
    pub tau: [V; N],
    pub slow: V::Mask,
}

/// What the Newton–Euler forward pass leaves for the backward pass and the mass matrix.
struct Kinematics<V, const N: usize> {
    pos: [[V; 2]; N],
    com_world: [[V; 2]; N],
    alpha: [V; N],
    force: [[V; 2]; N],
}

/// Recursive Newton–Euler, as `ChainDynamics::rnea_body`: the joint torques, the kinematics and
/// whether every angle was in the trigonometry's fast range.
#[inline(always)]
fn rnea<V: Lanes4, const N: usize>(
    joints: &[LaneJoint; N],
    gravity: [f64; 2],
    q: &[V; N],
    qd: &[V; N],
    qdd: &[V; N],
) -> ([V; N], Kinematics<V, N>, V::Mask) {
    let zero = V::splat(0.0);
    let mut kin = Kinematics {
        pos: [[zero; 2]; N],
        com_world: [[zero; 2]; N],
        alpha: [zero; N],
        force: [[zero; 2]; N],
    };
    let mut fast = V::splat(0.0).eq(zero);
    let (mut x, mut y, mut theta) = (zero, zero, zero);
    let (mut s, mut c) = (zero, V::splat(1.0));
    let (mut omega, mut alpha) = (zero, zero);
    let mut acc = [V::splat(-gravity[0]), V::splat(-gravity[1])];
    for k in 0..N {
        let j = &joints[k];
        let (ox, oy) = (V::splat(j.origin[0]), V::splat(j.origin[1]));
        let sign = V::splat(j.sign);
        let d = [c * ox - s * oy, s * ox + c * oy];
        acc = [
            acc[0] - alpha * d[1] - omega * omega * d[0],
            acc[1] + alpha * d[0] - omega * omega * d[1],
        ];
        x = x + d[0];
        y = y + d[1];
        theta = theta + (V::splat(j.origin[2]) + sign * q[k]);
        let (sn, cs, in_range) = sin_cos_lanes(theta);
        (s, c) = (sn, cs);
        fast = fast & in_range;
        omega = omega + sign * qd[k];
        alpha = alpha + sign * qdd[k];
        let (cx, cy) = (V::splat(j.com[0]), V::splat(j.com[1]));
        let r = [c * cx - s * cy, s * cx + c * cy];
        let m = V::splat(j.mass);
        kin.pos[k] = [x, y];
        kin.com_world[k] = [x + r[0], y + r[1]];
        kin.alpha[k] = alpha;
        kin.force[k] = [
            m * (acc[0] - alpha * r[1] - omega * omega * r[0]),
            m * (acc[1] + alpha * r[0] - omega * omega * r[1]),
        ];
    }
    let mut tau = [zero; N];
    let mut force = [zero, zero];
    let mut moment = zero;
    let mut child = [zero, zero];
    for k in (0..N).rev() {
        let f = kin.force[k];
        let p = kin.pos[k];
        let r = [kin.com_world[k][0] - p[0], kin.com_world[k][1] - p[1]];
        let lever = if k + 1 < N {
            [child[0] - p[0], child[1] - p[1]]
        } else {
            [zero, zero]
        };
        moment = moment
            + (V::splat(joints[k].inertia) * kin.alpha[k]
                + (r[0] * f[1] - r[1] * f[0])
                + (lever[0] * force[1] - lever[1] * force[0]));
        force = [force[0] + f[0], force[1] + f[1]];
        tau[k] = V::splat(joints[k].sign) * moment;
        child = p;
    }
    (tau, kin, fast)
}

/// The mass matrix from the forward pass's kinematics, as `mass_matrix_from_kinematics`.
#[inline(always)]
fn mass_matrix<V: Lanes4, const N: usize>(
    joints: &[LaneJoint; N],
    kin: &Kinematics<V, N>,
) -> [[V; N]; N] {
    let zero = V::splat(0.0);
    let mut matrix = [[zero; N]; N];
    let (mut s_i, mut s_mc, mut s_m) = (zero, [zero, zero], 0.0);
    for j in (0..N).rev() {
        let c = kin.com_world[j];
        let m = V::splat(joints[j].mass);
        s_i = s_i + (V::splat(joints[j].inertia) + m * (c[0] * c[0] + c[1] * c[1]));
        s_mc = [s_mc[0] + m * c[0], s_mc[1] + m * c[1]];
        s_m += joints[j].mass;
        let pj = kin.pos[j];
        for i in 0..=j {
            let pi = kin.pos[i];
            let value = s_i - (pi[0] + pj[0]) * s_mc[0] - (pi[1] + pj[1]) * s_mc[1]
                + (pi[0] * pj[0] + pi[1] * pj[1]) * V::splat(s_m);
            let value = V::splat(joints[i].sign * joints[j].sign) * value;
            matrix[i][j] = value;
            matrix[j][i] = value;
        }
    }
    matrix
}

/// Solves `a x = b` as `ChainDynamics::ldlt_body`; which lanes' `a` was positive definite.
#[inline(always)]
fn ldlt<V: Lanes4, const N: usize>(a: &mut [[V; N]; N], b: &mut [V; N]) -> V::Mask {
    let zero = V::splat(0.0);
    let mut spd = zero.eq(zero);
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            let l = a[j][k];
            d = d - l * l * a[k][k];
        }
        spd = spd & d.gt(zero) & d.is_finite();
        a[j][j] = d;
        let inv = V::splat(1.0) / d;
        for i in j + 1..N {
            let mut s = a[j][i];
            for k in 0..j {
                s = s - a[i][k] * a[j][k] * a[k][k];
            }
            a[i][j] = s * inv;
        }
    }
    for i in 0..N {
        let mut s = b[i];
        for k in 0..i {
            s = s - a[i][k] * b[k];
        }
        b[i] = s;
    }
    for i in 0..N {
        b[i] = b[i] / a[i][i];
    }
    for i in (0..N).rev() {
        let mut s = b[i];
        for k in i + 1..N {
            s = s - a[k][i] * b[k];
        }
        b[i] = s;
    }
    spd
}

/// `controller::pd_torque` on lanes.
#[inline(always)]
fn pd_torque<V: Lanes4>(set: &LaneSettings, q_r: V, qd_r: V, q_new: V, qd_new: V) -> V {
    let dt = V::splat(set.dt);
    V::splat(set.kp) * (q_r + dt * qd_r - q_new) + V::splat(set.kd) * (qd_r - qd_new)
}

/// One tracking step of four lanes (see the module documentation).
#[inline(always)]
pub(super) fn step_group<V: Lanes4, const N: usize>(
    joints: &[LaneJoint; N],
    set: &LaneSettings,
    x: &GroupInput<V, N>,
) -> GroupStep<V, N> {
    let zero = V::splat(0.0);
    let dt = V::splat(set.dt);
    // Feedforward (controller::feedforward).
    let (mut ff, mut fast) = if set.feedforward {
        let (bias, _, fast) = rnea(joints, set.gravity, &x.q_r, &x.qd_r, &x.qdd_r);
        let mut ff = [zero; N];
        for i in 0..N {
            ff[i] = bias[i] + V::splat(joints[i].damping) * x.qd_r[i];
        }
        (ff, fast)
    } else {
        ([zero; N], zero.eq(zero))
    };
    let mut pd_max = [zero; N];
    for i in 0..N {
        let e = V::splat(joints[i].effort);
        ff[i] = ff[i].clamp(-e, e);
        pd_max[i] = (e - ff[i].abs()).max_zero();
    }
    // The implicit solve (Tracker::solve, first pass).
    let (bias, kin, in_range) = rnea(joints, set.gravity, &x.q, &x.qd, &[zero; N]);
    fast = fast & in_range;
    let mut system = mass_matrix(joints, &kin);
    let mut acc = [zero; N];
    let pd_diagonal = V::splat(set.dt * set.kd + set.dt * set.dt * set.kp);
    for i in 0..N {
        let damping = joints[i].damping;
        system[i][i] = system[i][i] + V::splat(set.dt * damping);
        acc[i] = ff[i] - bias[i] - V::splat(damping) * x.qd[i];
        system[i][i] = system[i][i] + pd_diagonal;
        acc[i] = acc[i]
            + (V::splat(set.kp) * (x.q_r[i] + dt * x.qd_r[i] - x.q[i] - dt * x.qd[i])
                + V::splat(set.kd) * (x.qd_r[i] - x.qd[i]));
    }
    let spd = ldlt(&mut system, &mut acc);
    let mut slow = !(fast & spd);
    let (mut q, mut qd, mut tau) = ([zero; N], [zero; N], [zero; N]);
    for i in 0..N {
        let j = &joints[i];
        // A PD torque beyond its bound re-solves with the bound: the one-arm step's business.
        let qd_new = x.qd[i] + dt * acc[i];
        let q_new = x.q[i] + dt * qd_new;
        let pd = pd_torque(set, x.q_r[i], x.qd_r[i], q_new, qd_new);
        slow = slow | pd.abs().gt(pd_max[i]);
        // Integrate (AnalyticArm::integrate): the speed bound, then the position.
        let speed = V::splat(j.speed);
        qd[i] = (x.qd[i] + dt * acc[i]).clamp(-speed, speed);
        q[i] = x.q[i] + dt * qd[i];
        slow = slow | q[i].lt(V::splat(j.lower)) | q[i].gt(V::splat(j.upper));
    }
    // check_finite_state's sums, in their order.
    let (mut sq, mut sqd) = (V::splat(-0.0), V::splat(-0.0));
    for i in 0..N {
        sq = sq + q[i];
        sqd = sqd + qd[i];
    }
    slow = slow | !(sq + sqd).is_finite();
    for i in 0..N {
        tau[i] = ff[i] + pd_torque(set, x.q_r[i], x.qd_r[i], q[i], qd[i]);
    }
    GroupStep { q, qd, tau, slow }
}
