//! Rigid-body dynamics of a [`PlanarChain`] in f64: recursive Newton–Euler inverse dynamics,
//! the joint-space mass matrix, and a semi-implicit Euler forward integrator.
//!
//! Everything works in the URDF's joint coordinates `q` (the plane angle of joint `i` is
//! `axis_sign_i · q_i`). The equations of motion are
//! `M(q) q̈ + C(q, q̇) q̇ + g(q) + D q̇ = τ`, with `D` the diagonal URDF damping.
//!
//! The hot-path methods reuse buffers allocated once in [`ChainDynamics::new`]: after
//! construction nothing allocates except the `*_owned` conveniences.

use nalgebra::DMatrix;

use super::model::{PlanarChain, PlanarPose};
use crate::{Error, Result};

/// 2-D cross product (the z component of a × b).
#[inline]
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Precomputed chain parameters and scratch buffers for the dynamics of one chain.
#[derive(Debug, Clone)]
pub struct ChainDynamics {
    n: usize,
    origin: Vec<PlanarPose>,
    sign: Vec<f64>,
    mass: Vec<f64>,
    com: Vec<[f64; 2]>,
    inertia: Vec<f64>,
    damping: Vec<f64>,
    // Scratch, indexed by moving body k = 0..n (body k follows joint k).
    pos: Vec<[f64; 2]>,
    theta: Vec<f64>,
    com_world: Vec<[f64; 2]>,
    alpha: Vec<f64>,
    acc_com: Vec<[f64; 2]>,
    /// Row-major n × n matrix buffer (mass matrix, then the system being solved).
    matrix: Vec<f64>,
    /// Right-hand side / solution buffer.
    rhs: Vec<f64>,
    /// Bias forces buffer.
    bias: Vec<f64>,
    /// Always zero: the acceleration argument of bias-force evaluations.
    zeros: Vec<f64>,
}

impl ChainDynamics {
    /// Precomputes the dynamics of `chain`.
    #[must_use]
    pub fn new(chain: &PlanarChain) -> Self {
        let n = chain.dof();
        let joints = chain.joints();
        let bodies = &chain.bodies()[1..];
        Self {
            n,
            origin: joints.iter().map(|j| j.origin).collect(),
            sign: joints.iter().map(|j| j.axis_sign).collect(),
            mass: bodies.iter().map(|b| b.inertia.mass).collect(),
            com: bodies.iter().map(|b| b.inertia.com).collect(),
            inertia: bodies.iter().map(|b| b.inertia.inertia).collect(),
            damping: joints.iter().map(|j| j.damping).collect(),
            pos: vec![[0.0; 2]; n],
            theta: vec![0.0; n],
            com_world: vec![[0.0; 2]; n],
            alpha: vec![0.0; n],
            acc_com: vec![[0.0; 2]; n],
            matrix: vec![0.0; n * n],
            rhs: vec![0.0; n],
            bias: vec![0.0; n],
            zeros: vec![0.0; n],
        }
    }

    /// Number of degrees of freedom.
    #[must_use]
    pub fn dof(&self) -> usize {
        self.n
    }

    /// The URDF damping of each joint.
    #[must_use]
    pub fn damping(&self) -> &[f64] {
        &self.damping
    }

    fn check(&self, what: &'static str, x: &[f64]) -> Result<()> {
        if x.len() == self.n {
            Ok(())
        } else {
            Err(Error::length(what, self.n, x.len()))
        }
    }

    /// Joint positions, body angles and world centres of mass for `q`.
    // Indexing keeps the parallel per-joint arrays readable.
    #[allow(clippy::needless_range_loop)]
    fn kinematics(&mut self, q: &[f64]) {
        // One sin/cos per body: the parent's rotation places the joint, the body's own places
        // its centre of mass and, at the next joint, its child.
        let (mut x, mut y, mut theta) = (0.0, 0.0, 0.0);
        let (mut s, mut c) = (0.0, 1.0);
        for k in 0..self.n {
            let o = &self.origin[k];
            x += c * o.x - s * o.y;
            y += s * o.x + c * o.y;
            theta += o.theta + self.sign[k] * q[k];
            (s, c) = super::trig::sin_cos(theta);
            let com = self.com[k];
            self.pos[k] = [x, y];
            self.theta[k] = theta;
            self.com_world[k] = [x + c * com[0] - s * com[1], y + s * com[0] + c * com[1]];
        }
    }

    /// Recursive Newton–Euler: `tau = M q̈ + C q̇ + g` (no damping). Lengths are not checked.
    ///
    /// The forward pass does the kinematics too (one sin/cos per body) and leaves `pos`, `theta`
    /// and `com_world` for [`Self::mass_matrix_from_kinematics`].
    pub(crate) fn rnea_raw(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        gravity: [f64; 2],
        tau: &mut [f64],
    ) {
        // A constant n lets the compiler unroll the small loops (measured: a sizeable share of
        // an analytic step); other sizes take the same code with a run-time n.
        match self.n {
            2 => self.rnea_body(2, q, qd, qdd, gravity, tau),
            3 => self.rnea_body(3, q, qd, qdd, gravity, tau),
            5 => self.rnea_body(5, q, qd, qdd, gravity, tau),
            n => self.rnea_body(n, q, qd, qdd, gravity, tau),
        }
    }

    #[inline(always)]
    fn rnea_body(
        &mut self,
        n: usize,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        gravity: [f64; 2],
        tau: &mut [f64],
    ) {
        // Disjoint borrows of the parameter and scratch arrays, all cut to n so that the
        // compiler can drop the bounds checks.
        let Self {
            origin,
            sign,
            mass,
            com,
            inertia,
            pos,
            theta: theta_out,
            com_world,
            alpha: alpha_out,
            acc_com,
            ..
        } = self;
        let (origin, sign, mass, com, inertia) = (
            &origin[..n],
            &sign[..n],
            &mass[..n],
            &com[..n],
            &inertia[..n],
        );
        let (pos, theta_out, com_world) = (&mut pos[..n], &mut theta_out[..n], &mut com_world[..n]);
        let (alpha_out, force_out) = (&mut alpha_out[..n], &mut acc_com[..n]);
        let (q, qd, qdd, tau) = (&q[..n], &qd[..n], &qdd[..n], &mut tau[..n]);

        // Forward: the base accelerates against gravity; each body's joint acceleration follows
        // from its parent's rigid motion, its CoM acceleration from its own.
        let (mut x, mut y, mut theta) = (0.0, 0.0, 0.0);
        let (mut s, mut c) = (0.0, 1.0);
        let (mut omega, mut alpha) = (0.0, 0.0);
        let mut acc = [-gravity[0], -gravity[1]];
        for k in 0..n {
            let o = &origin[k];
            let d = [c * o.x - s * o.y, s * o.x + c * o.y];
            acc = [
                acc[0] - alpha * d[1] - omega * omega * d[0],
                acc[1] + alpha * d[0] - omega * omega * d[1],
            ];
            x += d[0];
            y += d[1];
            theta += o.theta + sign[k] * q[k];
            (s, c) = super::trig::sin_cos(theta);
            omega += sign[k] * qd[k];
            alpha += sign[k] * qdd[k];
            let r = [c * com[k][0] - s * com[k][1], s * com[k][0] + c * com[k][1]];
            pos[k] = [x, y];
            theta_out[k] = theta;
            com_world[k] = [x + r[0], y + r[1]];
            alpha_out[k] = alpha;
            force_out[k] = [
                mass[k] * (acc[0] - alpha * r[1] - omega * omega * r[0]),
                mass[k] * (acc[1] + alpha * r[0] - omega * omega * r[1]),
            ];
        }
        // Backward: force and moment about each joint of everything beyond it.
        let mut force = [0.0, 0.0];
        let mut moment = 0.0;
        let mut child = [0.0, 0.0];
        for k in (0..n).rev() {
            let f = force_out[k];
            let p = pos[k];
            let r = [com_world[k][0] - p[0], com_world[k][1] - p[1]];
            let lever = [child[0] - p[0], child[1] - p[1]];
            let lever = if k + 1 < n { lever } else { [0.0, 0.0] };
            moment += inertia[k] * alpha_out[k] + cross(r, f) + cross(lever, force);
            force = [force[0] + f[0], force[1] + f[1]];
            tau[k] = sign[k] * moment;
            child = p;
        }
    }

    /// Bias forces `C q̇ + g` into `out`. Lengths are not checked.
    pub(crate) fn bias_raw(&mut self, q: &[f64], qd: &[f64], gravity: [f64; 2], out: &mut [f64]) {
        // Taking the buffer out avoids borrowing `self` twice; it does not allocate.
        let zeros = std::mem::take(&mut self.zeros);
        self.rnea_raw(q, qd, &zeros, gravity, out);
        self.zeros = zeros;
    }

    /// Fills `self.matrix` with M(q) (row-major). Lengths are not checked.
    pub(crate) fn mass_matrix_raw(&mut self, q: &[f64]) {
        self.kinematics(q);
        self.mass_matrix_from_kinematics();
    }

    /// Fills `self.matrix` with M at the configuration of the last kinematics pass (the last
    /// `rnea_raw`, `bias_raw` or `mass_matrix_raw`): saves the trigonometry on the hot path.
    pub(crate) fn mass_matrix_from_kinematics(&mut self) {
        let n = self.n;
        // Suffix sums over the bodies moved by joint j: Σ (I + m c·c), Σ m c, Σ m.
        let (mut s_i, mut s_mc, mut s_m) = (0.0, [0.0, 0.0], 0.0);
        for j in (0..n).rev() {
            let c = self.com_world[j];
            let m = self.mass[j];
            s_i += self.inertia[j] + m * (c[0] * c[0] + c[1] * c[1]);
            s_mc = [s_mc[0] + m * c[0], s_mc[1] + m * c[1]];
            s_m += m;
            let pj = self.pos[j];
            for i in 0..=j {
                let pi = self.pos[i];
                // Σ_b [I_b + m_b (c_b − p_i)·(c_b − p_j)] over bodies b ≥ j.
                let value = s_i - (pi[0] + pj[0]) * s_mc[0] - (pi[1] + pj[1]) * s_mc[1]
                    + (pi[0] * pj[0] + pi[1] * pj[1]) * s_m;
                let value = self.sign[i] * self.sign[j] * value;
                self.matrix[i * n + j] = value;
                self.matrix[j * n + i] = value;
            }
        }
    }

    /// Solves `A x = b` in place for the symmetric positive definite row-major `a` (LDLᵀ without
    /// square roots, overwriting `a` with L and D and `b` with `x`). Returns false unless `a` is SPD.
    pub(crate) fn solve_spd(n: usize, a: &mut [f64], b: &mut [f64]) -> bool {
        // As in `rnea_raw`: constant sizes unroll.
        match n {
            2 => Self::ldlt_body(2, a, b),
            3 => Self::ldlt_body(3, a, b),
            5 => Self::ldlt_body(5, a, b),
            n => Self::ldlt_body(n, a, b),
        }
    }

    #[inline(always)]
    fn ldlt_body(n: usize, a: &mut [f64], b: &mut [f64]) -> bool {
        let (a, b) = (&mut a[..n * n], &mut b[..n]);
        // Column j: d_j on the diagonal, L_ij (i > j) below it; the upper triangle keeps A.
        for j in 0..n {
            let mut d = a[j * n + j];
            for k in 0..j {
                let l = a[j * n + k];
                d -= l * l * a[k * n + k];
            }
            if d <= 0.0 || !d.is_finite() {
                return false;
            }
            a[j * n + j] = d;
            let inv = 1.0 / d;
            for i in j + 1..n {
                let mut s = a[j * n + i]; // a_ij from the untouched upper triangle
                for k in 0..j {
                    s -= a[i * n + k] * a[j * n + k] * a[k * n + k];
                }
                a[i * n + j] = s * inv;
            }
        }
        for i in 0..n {
            let mut s = b[i];
            for k in 0..i {
                s -= a[i * n + k] * b[k];
            }
            b[i] = s;
        }
        for i in 0..n {
            b[i] /= a[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in i + 1..n {
                s -= a[k * n + i] * b[k];
            }
            b[i] = s;
        }
        true
    }

    /// The row-major matrix last filled by [`Self::mass_matrix_raw`].
    pub(crate) fn matrix(&self) -> &[f64] {
        &self.matrix
    }

    /// Inverse dynamics `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)` (without damping) into `tau`.
    /// `gravity` is the in-plane gravity ([`PlanarChain::gravity_in_plane`]).
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if a slice does not have one entry per DoF.
    pub fn inverse_dynamics(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        gravity: [f64; 2],
        tau: &mut [f64],
    ) -> Result<()> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        self.check("qdd", qdd)?;
        self.check("tau", tau)?;
        self.rnea_raw(q, qd, qdd, gravity, tau);
        Ok(())
    }

    /// Bias forces `C(q, q̇) q̇ + g(q)` (inverse dynamics at zero acceleration) into `out`.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if a slice does not have one entry per DoF.
    pub fn bias_forces(
        &mut self,
        q: &[f64],
        qd: &[f64],
        gravity: [f64; 2],
        out: &mut [f64],
    ) -> Result<()> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        self.check("out", out)?;
        self.bias_raw(q, qd, gravity, out);
        Ok(())
    }

    /// The joint-space mass matrix M(q).
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] if `q` does not have one entry per DoF.
    pub fn mass_matrix(&mut self, q: &[f64]) -> Result<DMatrix<f64>> {
        self.check("q", q)?;
        self.mass_matrix_raw(q);
        Ok(DMatrix::from_row_slice(self.n, self.n, &self.matrix))
    }

    /// Forward dynamics `q̈ = M⁻¹ (τ − C q̇ − g − D q̇)` into `qdd`.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for wrong lengths; [`Error::Simulation`] if M(q) is not positive definite.
    pub fn forward_dynamics(
        &mut self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        gravity: [f64; 2],
        qdd: &mut [f64],
    ) -> Result<()> {
        self.check("tau", tau)?;
        self.check("qdd", qdd)?;
        self.bias_forces(q, qd, gravity, qdd)?;
        for i in 0..self.n {
            qdd[i] = tau[i] - qdd[i] - self.damping[i] * qd[i];
        }
        self.mass_matrix_raw(q);
        if Self::solve_spd(self.n, &mut self.matrix, qdd) {
            Ok(())
        } else {
            Err(Error::Simulation {
                reason: "mass matrix not positive definite".into(),
            })
        }
    }

    /// One semi-implicit Euler step with joint torques `tau` held over the step:
    /// `q̈ = M⁻¹(τ − C − g − D q̇')`, `q̇' = q̇ + dt q̈`, `q' = q + dt q̇'`, where the damping uses the
    /// new velocity (implicit, so that large damping stays stable).
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for wrong lengths; [`Error::Simulation`] if M(q) is not positive definite.
    pub fn step_semi_implicit(
        &mut self,
        q: &mut [f64],
        qd: &mut [f64],
        tau: &[f64],
        gravity: [f64; 2],
        dt: f64,
    ) -> Result<()> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        self.check("tau", tau)?;
        let mut bias = std::mem::take(&mut self.bias);
        let mut acc = std::mem::take(&mut self.rhs);
        self.bias_raw(q, qd, gravity, &mut bias);
        self.mass_matrix_from_kinematics();
        let n = self.n;
        for i in 0..n {
            self.matrix[i * n + i] += dt * self.damping[i];
            acc[i] = tau[i] - bias[i] - self.damping[i] * qd[i];
        }
        let ok = Self::solve_spd(n, &mut self.matrix, &mut acc);
        if ok {
            for i in 0..n {
                qd[i] += dt * acc[i];
                q[i] += dt * qd[i];
            }
        }
        self.bias = bias;
        self.rhs = acc;
        if ok {
            Ok(())
        } else {
            Err(Error::Simulation {
                reason: "mass matrix not positive definite".into(),
            })
        }
    }
}
