//! The multi-joint Dynamic Movement Primitive of the reaching task (docs/defaults.md).

use super::basis::BasisFunctions;
use super::canonical::CanonicalSystem;
use super::config::DmpConfig;
use super::trajectory::Trajectory;
use crate::{Error, Result};

/// A Dynamic Movement Primitive with one transformation system per joint:
///
/// τ²ÿ = α_z(β_z(g − y) − τẏ) + f(x),  f(x) = x · Σψᵢ(x)wᵢ / Σψᵢ(x),  x(t) = exp(−2t/τ),  τ = T,
///
/// integrated with semi-implicit Euler (ẏ += dt·ÿ; then y += dt·ẏ) from y(0) = y₀, ẏ(0) = 0.
/// All joints share the phase and the basis functions; each has its own weights. The action
/// vector is the weights, joint-major: joint 0's n weights, then joint 1's, and so on.
///
/// The phase is evaluated in closed form at each step time and the normalised basis activations
/// of every step are tabulated at construction, so a rollout costs one n-term dot product per
/// joint and step.
#[derive(Debug, Clone, PartialEq)]
pub struct Dmp {
    config: DmpConfig,
    joints: usize,
    canonical: CanonicalSystem,
    basis: BasisFunctions,
    /// x(tₖ) · ψᵢ(x(tₖ)) / Σⱼψⱼ(x(tₖ)) for k = 0..=steps (row-major, n per row), so that
    /// f at step k for weights w is the dot product of row k with w.
    forcing_table: Vec<f64>,
}

impl Dmp {
    /// A DMP for `joints` joints. Fails if `joints` is 0 or the configuration is invalid.
    pub fn new(joints: usize, config: DmpConfig) -> Result<Self> {
        if joints == 0 {
            return Err(Error::InvalidParameter {
                name: "joints",
                value: joints.to_string(),
                reason: "a DMP needs at least one joint".into(),
            });
        }
        config.validate()?;
        let canonical = CanonicalSystem::new(config.duration());
        let basis = BasisFunctions::new(config.basis_functions, config.dt, &canonical)?;
        let mut forcing_table = Vec::with_capacity((config.steps + 1) * basis.len());
        for step in 0..=config.steps {
            let x = canonical.phase(step as f64 * config.dt);
            forcing_table.extend(basis.normalized_activations(x).iter().map(|a| x * a));
        }
        Ok(Self {
            config,
            joints,
            canonical,
            basis,
            forcing_table,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &DmpConfig {
        &self.config
    }

    /// Number of joints.
    #[must_use]
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Length of the weight (action) vector: joints × basis functions.
    #[must_use]
    pub fn weight_count(&self) -> usize {
        self.joints * self.basis.len()
    }

    /// The phase x(t).
    #[must_use]
    pub fn canonical(&self) -> &CanonicalSystem {
        &self.canonical
    }

    /// The basis functions shared by all joints.
    #[must_use]
    pub fn basis(&self) -> &BasisFunctions {
        &self.basis
    }

    /// Rolls the DMP out from `y0` (at rest) towards `goal` with the joint-major `weights`.
    ///
    /// See [`Trajectory`] for which time each row refers to.
    pub fn rollout(&self, y0: &[f64], goal: &[f64], weights: &[f64]) -> Result<Trajectory> {
        let mut trajectory = Trajectory::new();
        self.rollout_into(y0, goal, weights, &mut trajectory)?;
        Ok(trajectory)
    }

    /// [`Dmp::rollout`] into an existing trajectory, reusing its buffers (no allocation once
    /// they have grown to size). On error `out` is left unchanged.
    pub fn rollout_into(
        &self,
        y0: &[f64],
        goal: &[f64],
        weights: &[f64],
        out: &mut Trajectory,
    ) -> Result<()> {
        self.check_inputs(y0, goal, weights)?;
        let DmpConfig {
            steps,
            dt,
            alpha_z,
            beta_z,
            ..
        } = self.config;
        let n = self.basis.len();
        let tau = self.canonical.tau();
        let inv_tau2 = 1.0 / (tau * tau);
        out.reshape(self.joints, steps, dt);
        let Trajectory {
            positions,
            velocities,
            accelerations,
            final_positions,
            final_velocities,
            final_accelerations,
            ..
        } = out;
        // The final-state buffers double as the running state (y, ẏ) of the integration.
        final_positions.copy_from_slice(y0);
        final_velocities.fill(0.0);
        let joint_weights = weights.chunks_exact(n);
        // ÿ of one joint at one step: the transformation system with the tabulated forcing.
        let acceleration = |row: &[f64], w: &[f64], goal: f64, y: f64, v: f64| {
            let forcing: f64 = row.iter().zip(w).map(|(a, w)| a * w).sum();
            (alpha_z * (beta_z * (goal - y) - tau * v) + forcing) * inv_tau2
        };
        let rows = self.forcing_table.chunks_exact(n);
        let out_rows = positions
            .chunks_exact_mut(self.joints)
            .zip(velocities.chunks_exact_mut(self.joints))
            .zip(accelerations.chunks_exact_mut(self.joints));
        // Rows 0..steps (the zip stops at the trajectory's last row); each joint's chain is
        // independent, so the joints' arithmetic is that of one joint at a time.
        for (row, ((p, vel), acc)) in rows.clone().zip(out_rows) {
            let state = final_positions.iter_mut().zip(final_velocities.iter_mut());
            for (j, ((y, v), w)) in state.zip(joint_weights.clone()).enumerate() {
                let a = acceleration(row, w, goal[j], *y, *v);
                (p[j], vel[j], acc[j]) = (*y, *v, a);
                // Semi-implicit (symplectic) Euler: the new velocity moves the position.
                *v += dt * a;
                *y += dt * *v;
            }
        }
        // The accelerations at t = T, from the final state.
        let last = rows.last().unwrap_or(&[]);
        for (j, w) in joint_weights.enumerate() {
            final_accelerations[j] =
                acceleration(last, w, goal[j], final_positions[j], final_velocities[j]);
        }
        Ok(())
    }

    fn check_inputs(&self, y0: &[f64], goal: &[f64], weights: &[f64]) -> Result<()> {
        for (what, values) in [("y0", y0), ("goal", goal)] {
            if values.len() != self.joints {
                return Err(Error::ShapeMismatch {
                    what,
                    expected: format!("{} entries (one per joint)", self.joints),
                    found: format!("{} entries", values.len()),
                });
            }
        }
        if weights.len() != self.weight_count() {
            return Err(Error::ShapeMismatch {
                what: "DMP weights",
                expected: format!(
                    "{} ({} joints × {} basis functions)",
                    self.weight_count(),
                    self.joints,
                    self.basis.len()
                ),
                found: weights.len().to_string(),
            });
        }
        for (what, values) in [("y0", y0), ("goal", goal), ("weights", weights)] {
            if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(Error::DmpNonFinite { what, index, value });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ω = sqrt(α_zβ_z)/τ of the default gains with τ = 1: 12.5 rad/s, critically damped.
    const OMEGA: f64 = 12.5;

    fn dmp(joints: usize, config: DmpConfig) -> Dmp {
        Dmp::new(joints, config).unwrap()
    }

    /// Unforced critically damped solution from rest: y(t) = g + (y₀ − g)(1 + ωt)e^{−ωt}.
    fn analytic(y0: f64, goal: f64, t: f64) -> f64 {
        goal + (y0 - goal) * (1.0 + OMEGA * t) * (-OMEGA * t).exp()
    }

    /// First-order error of semi-implicit Euler on this system, in units of (y₀ − g)·ω·dt, at
    /// s = ωt.
    ///
    /// Derivation: the Euler map M = I + dt·A + dt²·C (C = [[−ω², −2ω], [0, 0]]) is the exact flow
    /// of L = log(M)/dt = A + dt·(C − A²/2) + O(dt²). Its position obeys
    /// y'' + 2ω(1 + ωdt)y' + ω²(1 + ωdt)(y − g) = 0 with y'(0) = −(ω²dt/2)(y₀ − g). Linearising in
    /// a = ωdt around the exact solution u₀ = (1 + s)e^{−s} gives
    /// δu'' + 2δu' + δu = −a(1 − s)e^{−s}, δu(0) = 0, δu'(0) = −a/2, solved by
    /// δu = −a·e^{−s}(s/2 + s²/2 − s³/6). Its largest magnitude is 0.3112 (at s ≈ 1.155).
    fn euler_error_shape(s: f64) -> f64 {
        -(-s).exp() * (s / 2.0 + s * s / 2.0 - s.powi(3) / 6.0)
    }
    const EULER_ERROR_PEAK: f64 = 0.3112;

    /// Largest |numerical − analytic| of a zero-weight rollout with T = 1 and `steps` steps, and
    /// the largest deviation from the first-order error model, both divided by |y₀ − g|.
    fn zero_weight_errors(steps: usize) -> (f64, f64) {
        let config = DmpConfig {
            steps,
            dt: 1.0 / steps as f64,
            ..DmpConfig::default()
        };
        let (y0, goal) = (1.3, -0.7);
        let dmp = dmp(1, config);
        let trajectory = dmp.rollout(&[y0], &[goal], &[0.0; 5]).unwrap();
        let a = OMEGA * config.dt;
        let times = (0..steps).map(|k| trajectory.time(k)).chain([1.0]);
        let values = trajectory
            .joint_positions(0)
            .chain(trajectory.final_positions().iter().copied());
        let (mut max_error, mut max_remainder) = (0.0f64, 0.0f64);
        for (t, y) in times.zip(values) {
            let error = (y - analytic(y0, goal, t)) / (y0 - goal);
            let predicted = a * euler_error_shape(OMEGA * t);
            max_error = max_error.max(error.abs());
            max_remainder = max_remainder.max((error - predicted).abs());
        }
        (max_error, max_remainder)
    }

    #[test]
    fn spec_dmp_has_fifteen_weights_and_tau_equal_to_t() {
        let c = DmpConfig::default();
        let d = dmp(3, c);
        assert_eq!(d.weight_count(), 15);
        assert_eq!(d.canonical().tau(), c.duration());
    }

    #[test]
    fn zero_weights_match_the_critically_damped_solution_to_first_order() {
        // At dt = 0.01, a = ωdt = 0.125: the error must stay under the derived peak (plus the
        // second-order remainder), and follow the derived first-order shape up to O(a²). The
        // remainder coefficient is ≈ 0.11 (measured); 0.2 leaves room without hiding a wrong model.
        let a = OMEGA * 0.01;
        let (max_error, max_remainder) = zero_weight_errors(100);
        assert!(max_error <= (EULER_ERROR_PEAK + 0.2 * a) * a, "{max_error}");
        assert!(
            max_error >= 0.9 * EULER_ERROR_PEAK * a,
            "error model too pessimistic: {max_error}"
        );
        assert!(max_remainder <= 0.2 * a * a, "{max_remainder}");
    }

    #[test]
    fn euler_error_halves_with_dt() {
        let errors: Vec<(f64, f64)> = [100, 200, 400]
            .iter()
            .map(|&s| zero_weight_errors(s))
            .collect();
        for pair in errors.windows(2) {
            let ratio = pair[0].0 / pair[1].0;
            assert!((1.9..2.1).contains(&ratio), "first order: ratio {ratio}");
            let remainder_ratio = pair[0].1 / pair[1].1;
            assert!(
                (3.6..4.4).contains(&remainder_ratio),
                "second-order remainder: {remainder_ratio}"
            );
        }
    }

    #[test]
    fn rows_are_the_state_at_the_start_of_each_step() {
        let dmp = dmp(2, DmpConfig::default());
        let weights: Vec<f64> = (0..10).map(|i| 40.0 * (i as f64 - 4.5)).collect();
        let (y0, goal) = ([0.5, -1.0], [0.0, 2.0]);
        let t = dmp.rollout(&y0, &goal, &weights).unwrap();
        assert_eq!((t.joints(), t.steps(), t.dt()), (2, 100, 0.01));
        assert_eq!(t.positions_at(0), Some(&y0[..]));
        assert_eq!(t.velocities_at(0), Some(&[0.0, 0.0][..]));
        for j in 0..2 {
            // Row 0's acceleration: τ = 1, x(0) = 1.
            let f0 = dmp
                .basis()
                .forcing(1.0, &weights[j * 5..(j + 1) * 5])
                .unwrap();
            let expected = 25.0 * 6.25 * (goal[j] - y0[j]) + f0;
            assert!((t.accelerations_at(0).unwrap()[j] - expected).abs() < 1e-9);
            // Each row is the previous row advanced by one semi-implicit Euler step...
            for k in 0..99 {
                let (a, v, y) = (
                    t.accelerations()[k * 2 + j],
                    t.velocities()[k * 2 + j],
                    t.positions()[k * 2 + j],
                );
                let v_next = v + 0.01 * a;
                assert_eq!(t.velocities()[(k + 1) * 2 + j], v_next);
                assert_eq!(t.positions()[(k + 1) * 2 + j], y + 0.01 * v_next);
            }
            // ... and the final state is the last row advanced once more.
            let v_final = t.velocities()[99 * 2 + j] + 0.01 * t.accelerations()[99 * 2 + j];
            assert_eq!(t.final_velocities()[j], v_final);
            assert_eq!(
                t.final_positions()[j],
                t.positions()[99 * 2 + j] + 0.01 * v_final
            );
            // The final acceleration uses x(T) = e⁻².
            let f_end = dmp
                .basis()
                .forcing((-2.0f64).exp(), &weights[j * 5..(j + 1) * 5])
                .unwrap();
            let expected_end = 25.0
                * (6.25 * (goal[j] - t.final_positions()[j]) - t.final_velocities()[j])
                + f_end;
            assert!((t.final_accelerations()[j] - expected_end).abs() < 1e-9);
        }
    }

    #[test]
    fn at_rest_on_the_goal_stays_there() {
        let t = dmp(3, DmpConfig::default())
            .rollout(&[0.0; 3], &[0.0; 3], &[0.0; 15])
            .unwrap();
        assert!(t
            .positions()
            .iter()
            .chain(t.accelerations())
            .all(|&v| v == 0.0));
        assert_eq!(t.acceleration_penalty(), 0.0);
    }

    #[test]
    fn forcing_term_is_linear_in_the_weights() {
        // The rollout is an affine map of the weights: D(w) = rollout(w) − rollout(0) is linear.
        let dmp = dmp(2, DmpConfig::default());
        let (y0, goal) = ([3.0, 0.0], [0.0, 0.0]);
        let w1: Vec<f64> = (0..10).map(|i| 100.0 * (i as f64 * 0.7).sin()).collect();
        let w2: Vec<f64> = (0..10).map(|i| 250.0 * (i as f64 * 1.3).cos()).collect();
        let combined: Vec<f64> = w1.iter().zip(&w2).map(|(a, b)| 2.5 * a - 0.5 * b).collect();
        let base = dmp.rollout(&y0, &goal, &[0.0; 10]).unwrap();
        let deviation = |w: &[f64]| -> Vec<f64> {
            let t = dmp.rollout(&y0, &goal, w).unwrap();
            let rows = t
                .positions()
                .iter()
                .chain(t.velocities())
                .chain(t.accelerations());
            let base_rows = base
                .positions()
                .iter()
                .chain(base.velocities())
                .chain(base.accelerations());
            rows.zip(base_rows).map(|(a, b)| a - b).collect()
        };
        let (d1, d2, dc) = (deviation(&w1), deviation(&w2), deviation(&combined));
        let scale = dc.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 1.0, "the weights must move the trajectory");
        for ((a, b), c) in d1.iter().zip(&d2).zip(&dc) {
            assert!((2.5 * a - 0.5 * b - c).abs() <= 1e-10 * scale);
        }
    }

    #[test]
    fn weights_are_joint_major() {
        let config = DmpConfig::default();
        let three = dmp(3, config);
        let one = dmp(1, config);
        let weights: Vec<f64> = (0..15).map(|i| 30.0 * i as f64 - 200.0).collect();
        let (y0, goal) = ([0.4, 0.0, -0.2], [0.0, 1.0, 0.0]);
        let t = three.rollout(&y0, &goal, &weights).unwrap();
        for joint in 0..3 {
            // Joint j driven by weights[5j..5j+5] alone gives the same trajectory.
            let single = one
                .rollout(
                    &[y0[joint]],
                    &[goal[joint]],
                    &weights[joint * 5..joint * 5 + 5],
                )
                .unwrap();
            let column: Vec<f64> = t.joint_positions(joint).collect();
            assert_eq!(column, single.positions());
            assert_eq!(t.final_positions()[joint], single.final_positions()[0]);
        }
        // Weights of joint 1 only leave joints 0 and 2 on their unforced trajectory.
        let mut only_joint_1 = vec![0.0; 15];
        only_joint_1[5..10].fill(500.0);
        let forced = three.rollout(&y0, &goal, &only_joint_1).unwrap();
        let unforced = three.rollout(&y0, &goal, &[0.0; 15]).unwrap();
        for joint in [0, 2] {
            assert!(forced
                .joint_positions(joint)
                .eq(unforced.joint_positions(joint)));
        }
        assert!(!forced.joint_positions(1).eq(unforced.joint_positions(1)));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let dmp = dmp(3, DmpConfig::default());
        let zeros = [0.0; 3];
        match dmp.rollout(&zeros, &zeros, &[0.0; 14]) {
            Err(Error::ShapeMismatch {
                what: "DMP weights",
                expected,
                found,
            }) if expected == "15 (3 joints × 5 basis functions)" && found == "14" => {}
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            dmp.rollout(&[0.0; 2], &zeros, &[0.0; 15]),
            Err(Error::ShapeMismatch {
                what: "y0",
                expected,
                found,
            }) if expected.starts_with("3 entries") && found == "2 entries"
        ));
        assert!(matches!(
            dmp.rollout(&zeros, &[0.0; 4], &[0.0; 15]),
            Err(Error::ShapeMismatch {
                what: "goal",
                expected,
                found,
            }) if expected.starts_with("3 entries") && found == "4 entries"
        ));
        let mut weights = [0.0; 15];
        weights[7] = f64::NAN;
        assert!(matches!(
            dmp.rollout(&zeros, &zeros, &weights),
            Err(Error::DmpNonFinite {
                what: "weights",
                index: 7,
                ..
            })
        ));
        assert!(matches!(
            dmp.rollout(&zeros, &[0.0, f64::INFINITY, 0.0], &[0.0; 15]),
            Err(Error::DmpNonFinite {
                what: "goal",
                index: 1,
                ..
            })
        ));
        // The message names both counts.
        let message = dmp
            .rollout(&zeros, &zeros, &[0.0; 2])
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("expected 15") && message.contains("found 2"),
            "{message}"
        );
    }

    /// The rollout written one step and joint at a time, the arithmetic the trajectory is
    /// defined by: the fast loop must give its bits.
    fn rollout_one_at_a_time(dmp: &Dmp, y0: &[f64], goal: &[f64], weights: &[f64]) -> Trajectory {
        let c = dmp.config;
        let n = dmp.basis.len();
        let tau = dmp.canonical.tau();
        let inv_tau2 = 1.0 / (tau * tau);
        let mut out = Trajectory::new();
        out.reshape(dmp.joints, c.steps, c.dt);
        out.final_positions.copy_from_slice(y0);
        out.final_velocities.fill(0.0);
        for step in 0..=c.steps {
            let row = &dmp.forcing_table[step * n..(step + 1) * n];
            for joint in 0..dmp.joints {
                let w = &weights[joint * n..(joint + 1) * n];
                let forcing: f64 = row.iter().zip(w).map(|(a, w)| a * w).sum();
                let y = out.final_positions[joint];
                let v = out.final_velocities[joint];
                let a = (c.alpha_z * (c.beta_z * (goal[joint] - y) - tau * v) + forcing) * inv_tau2;
                if step == c.steps {
                    out.final_accelerations[joint] = a;
                    continue;
                }
                let index = step * dmp.joints + joint;
                out.positions[index] = y;
                out.velocities[index] = v;
                out.accelerations[index] = a;
                let v_next = v + c.dt * a;
                out.final_velocities[joint] = v_next;
                out.final_positions[joint] = y + c.dt * v_next;
            }
        }
        out
    }

    fn same_bits(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    #[test]
    fn rollout_has_the_bits_of_one_step_and_joint_at_a_time() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut out = Trajectory::new();
        for (joints, steps, basis_functions) in [(3, 100, 5), (1, 40, 1), (4, 60, 9)] {
            let config = DmpConfig {
                steps,
                basis_functions,
                ..DmpConfig::default()
            };
            let dmp = dmp(joints, config);
            for trial in 0..20 {
                let scale = [0.0, 1.0, 100.0][trial % 3];
                let y0: Vec<f64> = (0..joints).map(|_| rng.random_range(-2.0..2.0)).collect();
                // Zero goals and weights put signed zeros through every sum.
                let goal: Vec<f64> = if trial % 4 == 0 {
                    vec![-0.0; joints]
                } else {
                    (0..joints).map(|_| rng.random_range(-2.0..2.0)).collect()
                };
                let weights: Vec<f64> = (0..joints * basis_functions)
                    .map(|_| scale * rng.random_range(-1.0..1.0))
                    .collect();
                let want = rollout_one_at_a_time(&dmp, &y0, &goal, &weights);
                // Into a fresh trajectory and into one that held another rollout.
                let fresh = dmp.rollout(&y0, &goal, &weights).unwrap();
                dmp.rollout_into(&y0, &goal, &weights, &mut out).unwrap();
                for got in [&fresh, &out] {
                    assert_eq!((got.joints, got.steps), (joints, steps));
                    for (a, b) in [
                        (&got.positions, &want.positions),
                        (&got.velocities, &want.velocities),
                        (&got.accelerations, &want.accelerations),
                        (&got.final_positions, &want.final_positions),
                        (&got.final_velocities, &want.final_velocities),
                        (&got.final_accelerations, &want.final_accelerations),
                    ] {
                        assert!(
                            same_bits(a, b),
                            "joints {joints}, steps {steps}, trial {trial}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn rollout_into_reuses_buffers_and_keeps_them_on_error() {
        let dmp = dmp(3, DmpConfig::default());
        let mut out = Trajectory::new();
        dmp.rollout_into(&[1.0; 3], &[0.0; 3], &[10.0; 15], &mut out)
            .unwrap();
        let before = out.clone();
        let pointer = out.positions().as_ptr();
        dmp.rollout_into(&[1.0; 3], &[0.0; 3], &[10.0; 15], &mut out)
            .unwrap();
        assert_eq!(out.positions().as_ptr(), pointer, "no reallocation");
        assert_eq!(out, before);
        assert!(dmp
            .rollout_into(&[1.0; 3], &[0.0; 3], &[1.0; 2], &mut out)
            .is_err());
        assert_eq!(out, before);
        assert_eq!(out, dmp.rollout(&[1.0; 3], &[0.0; 3], &[10.0; 15]).unwrap());
    }

    #[test]
    fn construction_checks_joints_and_config() {
        assert!(Dmp::new(0, DmpConfig::default()).is_err());
        assert!(Dmp::new(
            2,
            DmpConfig {
                dt: -1.0,
                ..DmpConfig::default()
            }
        )
        .is_err());
        let gentle = DmpConfig {
            steps: 1,
            basis_functions: 1,
            alpha_z: 1.0,
            beta_z: 0.25,
            ..DmpConfig::default()
        };
        assert!(Dmp::new(1, gentle).is_ok());
    }
}
