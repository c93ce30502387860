use super::*;
use crate::{Error, Result};

fn problem() -> DualProblem {
    // 5 atoms, 2 multipliers, two groups of unequal size and weight.
    let base = vec![-0.3, -1.2, -0.7, -0.1, -2.0];
    let reward = vec![1.0, -0.5, 0.3, 2.0, 0.1];
    let design = vec![0.2, -1.0, 1.5, 0.3, -0.4, 0.8, 1.0, 0.1, 0.0, -2.0];
    DualProblem::single_group(0.4, vec![0.3, -0.2], base, reward, design)
        .unwrap()
        .with_ridge(vec![0.05, 0.0])
        .unwrap()
        .with_groups(vec![
            Group {
                start: 0,
                end: 2,
                weight: 0.3,
                log_norm: 0.1,
            },
            Group {
                start: 2,
                end: 5,
                weight: 0.7,
                log_norm: 3f64.ln(),
            },
        ])
        .unwrap()
}

#[test]
fn gradient_and_hessian_match_finite_differences() {
    let p = problem();
    let x = [0.8, 0.4, -0.3];
    let eval = |x: &[f64]| p.evaluate(x[0], &x[1..]).unwrap();
    let e = eval(&x);
    let h = 1e-6;
    for i in 0..3 {
        let mut xp = x;
        let mut xm = x;
        xp[i] += h;
        xm[i] -= h;
        let (fp, fm) = (eval(&xp), eval(&xm));
        let fd = (fp.value - fm.value) / (2.0 * h);
        assert!(
            (fd - e.gradient[i]).abs() < 1e-7,
            "grad {i}: {fd} vs {}",
            e.gradient[i]
        );
        for j in 0..3 {
            let fd = (fp.gradient[j] - fm.gradient[j]) / (2.0 * h);
            assert!(
                (fd - e.hessian[(i, j)]).abs() < 1e-6,
                "hess {i}{j}: {fd} vs {}",
                e.hessian[(i, j)]
            );
        }
    }
}

#[test]
fn small_groups_give_the_same_bits_split_in_two_tasks_or_not() {
    // 1,001 states × 7 options (above the split threshold, an odd count so the halves differ),
    // three multipliers, a state without mass and a lone massless atom.
    let (groups, k, m) = (1001, 7, 3);
    let n = groups * k;
    let f = |i: usize, a: f64| ((i as f64 * a).sin() * 1e4).fract();
    let mut base: Vec<f64> = (0..n).map(|i| f(i, 1.3) - 1.0).collect();
    base[11] = f64::NEG_INFINITY;
    for b in &mut base[600 * k..601 * k] {
        *b = f64::NEG_INFINITY;
    }
    let reward: Vec<f64> = (0..n).map(|i| 3.0 * f(i, 0.7)).collect();
    let design: Vec<f64> = (0..m * n).map(|i| f(i, 2.9)).collect();
    let group_list: Vec<Group> = (0..groups)
        .map(|g| Group {
            start: g * k,
            end: (g + 1) * k,
            weight: 1.0 / groups as f64,
            log_norm: 0.1,
        })
        .collect();
    let problem = DualProblem::single_group(0.4, vec![0.2, -0.1, 0.05], base, reward, design)
        .unwrap()
        .with_groups(group_list)
        .unwrap();
    assert!(problem.small_groups.is_some());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for (eta, v) in [
        (0.8, [0.4, -0.3, 0.1]),
        (0.05, [1.5, 0.2, -2.0]),
        (7.0, [0.0; 3]),
    ] {
        assert!(rayon::current_thread_index().is_none());
        let alone = problem.evaluate(eta, &v).unwrap();
        let split = pool.install(|| {
            assert!(rayon::current_thread_index().is_some());
            problem.evaluate(eta, &v).unwrap()
        });
        assert_eq!(alone.value.to_bits(), split.value.to_bits());
        for (a, b) in alone.gradient.iter().zip(split.gradient.iter()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        for (a, b) in alone.hessian.iter().zip(split.hessian.iter()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }
}

#[test]
fn small_groups_initial_eta_has_the_bits_of_the_group_by_group_loop() {
    let f = |i: usize, a: f64| ((i as f64 * a).sin() * 1e4).fract();
    for k in [2, 7, 15, 16] {
        let groups = 300;
        let n = groups * k;
        let mut base: Vec<f64> = (0..n).map(|i| 3.0 * f(i, 1.3) - 1.0).collect();
        base[1] = f64::NEG_INFINITY;
        for b in &mut base[40 * k..41 * k] {
            *b = f64::NEG_INFINITY;
        }
        // Rewards with exact zeros and negative zeros, so that the sums' starting values count.
        let reward: Vec<f64> = (0..n)
            .map(|i| match i % 5 {
                0 => 0.0,
                1 => -0.0,
                _ => 2.0 * f(i, 0.7),
            })
            .collect();
        let design: Vec<f64> = (0..2 * n).map(|i| f(i, 2.9)).collect();
        let group_list: Vec<Group> = (0..groups)
            .map(|g| Group {
                start: g * k,
                end: (g + 1) * k,
                weight: 1.0 / groups as f64 + 1e-4 * g as f64,
                log_norm: 0.0,
            })
            .collect();
        let problem = DualProblem::single_group(0.4, vec![0.2, -0.1], base, reward, design)
            .unwrap()
            .with_groups(group_list)
            .unwrap();
        let transposed = problem.small_groups.as_ref().unwrap();
        assert_eq!(transposed.sums_are_sequential(), k < 16);
        for v in [[0.0, 0.0], [-0.0, 0.0], [0.4, -0.3], [1.5, 2.0]] {
            let across = simd::dispatch(|| problem.small_groups_variance(transposed, &v));
            let by_group = problem.weighted_variance(&v);
            if k < 16 {
                assert_eq!(across.to_bits(), by_group.to_bits(), "K = {k}, v = {v:?}");
            }
            assert!((across - by_group).abs() <= 1e-12 * by_group.abs());
        }
    }
}

#[test]
fn many_small_groups_take_the_cross_group_path_with_the_same_result() {
    // 40 states × 5 options, two multipliers, atoms and one whole group without mass.
    let (groups, k) = (40, 5);
    let n = groups * k;
    let f = |i: usize, a: f64| ((i as f64 * a).sin() * 1e4).fract();
    let mut base: Vec<f64> = (0..n).map(|i| f(i, 1.3) - 1.0).collect();
    base[7] = f64::NEG_INFINITY;
    for b in &mut base[5 * k..6 * k] {
        *b = f64::NEG_INFINITY;
    }
    let reward: Vec<f64> = (0..n).map(|i| 2.0 * f(i, 0.7)).collect();
    let design: Vec<f64> = (0..2 * n).map(|i| f(i, 2.9)).collect();
    let group_list: Vec<Group> = (0..groups)
        .map(|g| Group {
            start: g * k,
            end: (g + 1) * k,
            weight: 1.0 / groups as f64 + 0.001 * g as f64,
            log_norm: 0.0,
        })
        .collect();
    let uniform = DualProblem::single_group(0.3, vec![0.2, -0.1], base, reward, design)
        .unwrap()
        .with_groups(group_list.clone())
        .unwrap();
    assert_eq!(uniform.uniform_small_groups(), Some(k));
    assert!(uniform.small_groups.is_some());
    // An empty trailing group changes nothing but sends the problem down the per-group path.
    let mut with_empty = group_list;
    with_empty.push(Group {
        start: n,
        end: n,
        weight: 1.0,
        log_norm: 0.0,
    });
    let general = uniform.clone().with_groups(with_empty).unwrap();
    assert_eq!(general.uniform_small_groups(), None);
    assert!(general.small_groups.is_none());
    for (eta, v) in [(0.8, [0.4, -0.3]), (0.05, [1.5, 0.2]), (7.0, [0.0, 0.0])] {
        let (a, b) = (
            uniform.evaluate(eta, &v).unwrap(),
            general.evaluate(eta, &v).unwrap(),
        );
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-10 * (1.0 + x.abs());
        assert!(close(a.value, b.value), "{} vs {}", a.value, b.value);
        for i in 0..3 {
            assert!(close(a.gradient[i], b.gradient[i]));
            for jj in 0..3 {
                assert!(close(a.hessian[(i, jj)], b.hessian[(i, jj)]), "h{i}{jj}");
            }
        }
    }
}

#[test]
fn more_than_four_multipliers_take_the_general_passes_correctly() {
    let (n, m) = (9, 5);
    let f = |i: usize, a: f64| ((i as f64 * a).sin() * 1e4).fract();
    let base: Vec<f64> = (0..n).map(|i| f(i, 0.9) - 0.5).collect();
    let reward: Vec<f64> = (0..n).map(|i| f(i, 1.7)).collect();
    let design: Vec<f64> = (0..n * m).map(|i| f(i, 2.3)).collect();
    let p = DualProblem::single_group(0.3, vec![0.1, -0.2, 0.05, 0.3, -0.1], base, reward, design)
        .unwrap();
    let x = [0.7, 0.2, -0.1, 0.3, 0.05, -0.4];
    let eval = |x: &[f64]| p.evaluate(x[0], &x[1..]).unwrap();
    let e = eval(&x);
    let h = 1e-6;
    for i in 0..=m {
        let (mut xp, mut xm) = (x, x);
        xp[i] += h;
        xm[i] -= h;
        let (fp, fm) = (eval(&xp), eval(&xm));
        assert!(
            ((fp.value - fm.value) / (2.0 * h) - e.gradient[i]).abs() < 1e-7,
            "g{i}"
        );
        for j in 0..=m {
            let fd = (fp.gradient[j] - fm.gradient[j]) / (2.0 * h);
            assert!((fd - e.hessian[(i, j)]).abs() < 1e-6, "h{i}{j}");
        }
    }
}

#[test]
fn eta_alone_has_the_right_derivatives() {
    // No multiplier besides η (REPS on a context-free task).
    let p = DualProblem::single_group(0.5, vec![], vec![0.0; 4], vec![1.0, -0.5, 0.3, 2.0], vec![])
        .unwrap();
    let e = p.evaluate(0.7, &[]).unwrap();
    let h = 1e-6;
    let (fp, fm) = (
        p.evaluate(0.7 + h, &[]).unwrap(),
        p.evaluate(0.7 - h, &[]).unwrap(),
    );
    assert!(((fp.value - fm.value) / (2.0 * h) - e.gradient[0]).abs() < 1e-7);
    assert!(((fp.gradient[0] - fm.gradient[0]) / (2.0 * h) - e.hessian[(0, 0)]).abs() < 1e-6);
    assert!(e.hessian[(0, 0)] > 0.0);
}

#[test]
fn eta_derivative_is_epsilon_minus_realised_kl() {
    let p = problem();
    let v = [0.4, -0.3];
    let e = p.evaluate(0.8, &v).unwrap();
    let w = p.weights(0.8, &v);
    assert!((e.gradient[0] - (p.epsilon() - p.realised_kl(&w))).abs() < 1e-12);
}

#[test]
fn initial_eta_is_the_gaussian_tilt_of_the_weighted_spread() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let sigma = 0.1;
    let n = 20_000;
    // The first half has spread σ; the second half, wider, has no base mass and must not count.
    let narrow = Normal::new(1.0, sigma).unwrap();
    let wide = Normal::new(0.0, 5.0).unwrap();
    let reward: Vec<f64> = (0..n)
        .map(|i| {
            if i < n / 2 {
                narrow.sample(&mut rng)
            } else {
                wide.sample(&mut rng)
            }
        })
        .collect();
    // Base masses of mean one, as the learners build them.
    let base: Vec<f64> = (0..n)
        .map(|i| {
            if i < n / 2 {
                2f64.ln()
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect();
    let epsilon = 0.05;
    let p = DualProblem::single_group(epsilon, vec![], base, reward, vec![]).unwrap();
    let expected = sigma / (2.0 * epsilon).sqrt();
    let start = p.initial_eta(&[]);
    assert!(
        (start / expected - 1.0).abs() < 0.03,
        "{start} vs {expected}"
    );
    // For Gaussian rewards the start is close to the dual's minimiser.
    let solved = crate::math::minimize(
        |x| {
            let e = p.evaluate(x[0], &[])?;
            Some((e.value, e.gradient, e.hessian))
        },
        &[start],
        &[true],
        crate::math::NewtonOptions::default(),
    )
    .unwrap();
    assert!(solved.converged());
    assert!(
        (solved.x[0] / start - 1.0).abs() < 0.15,
        "{:?} vs {start}",
        solved.x
    );
    // Offsets that do not vary give the neutral start.
    let flat = DualProblem::single_group(0.5, vec![], vec![0.0; 4], vec![2.0; 4], vec![]).unwrap();
    assert_eq!(flat.initial_eta(&[]), 1.0);
}

/// A valid problem's parts: 3 atoms, 1 multiplier.
fn parts() -> (f64, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    (
        0.5,
        vec![0.1],
        vec![0.0, -1.0, f64::NEG_INFINITY],
        vec![1.0, 2.0, 3.0],
        vec![0.5, -0.5, 0.0],
    )
}

fn build_with(
    change: impl FnOnce(&mut (f64, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)),
) -> Result<DualProblem> {
    let mut p = parts();
    change(&mut p);
    let (epsilon, linear, base, reward, design) = p;
    DualProblem::single_group(epsilon, linear, base, reward, design)
}

#[test]
fn a_valid_problem_is_built_and_an_atom_without_mass_is_allowed() {
    let p = build_with(|_| {}).unwrap();
    assert_eq!((p.atoms(), p.multipliers(), p.epsilon()), (3, 1, 0.5));
    assert_eq!(p.groups().len(), 1);
    assert_eq!(p.ridge(), &[0.0]);
}

#[test]
fn a_reward_count_other_than_the_atom_count_is_a_shape_error() {
    let err = build_with(|p| p.3.push(4.0)).unwrap_err();
    assert!(
        matches!(err, Error::ShapeMismatch { what, .. } if what.contains("reward")),
        "{err}"
    );
}

#[test]
fn a_design_not_atoms_by_multipliers_is_a_shape_error() {
    let err = build_with(|p| p.4.pop().map(drop).unwrap_or(())).unwrap_err();
    assert!(
        matches!(err, Error::ShapeMismatch { what, .. } if what.contains("design")),
        "{err}"
    );
    let columns =
        DualProblem::single_group_columns(0.5, vec![0.1], vec![0.0; 3], vec![0.0; 3], vec![0.0; 2]);
    assert!(matches!(columns, Err(Error::ShapeMismatch { .. })));
}

#[test]
fn a_kl_bound_that_is_not_positive_and_finite_is_an_invalid_parameter() {
    for epsilon in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        let err = build_with(|p| p.0 = epsilon).unwrap_err();
        assert!(
            matches!(
                err,
                Error::InvalidParameter {
                    name: "epsilon",
                    ..
                }
            ),
            "{err}"
        );
    }
}

#[test]
fn a_non_finite_reward_is_a_typed_error() {
    let err = build_with(|p| p.3[1] = f64::NAN).unwrap_err();
    assert!(
        matches!(err, Error::NonFinite { what } if what.contains("reward")),
        "{err}"
    );
}

#[test]
fn a_non_finite_design_entry_is_a_typed_error() {
    let err = build_with(|p| p.4[2] = f64::INFINITY).unwrap_err();
    assert!(
        matches!(err, Error::NonFinite { what } if what.contains("design")),
        "{err}"
    );
}

#[test]
fn a_non_finite_constant_term_is_a_typed_error() {
    let err = build_with(|p| p.1[0] = f64::NEG_INFINITY).unwrap_err();
    assert!(
        matches!(err, Error::NonFinite { what } if what.contains("linear")),
        "{err}"
    );
}

#[test]
fn a_base_mass_that_is_nan_or_plus_infinity_is_a_typed_error() {
    for bad in [f64::NAN, f64::INFINITY] {
        let err = build_with(|p| p.2[0] = bad).unwrap_err();
        assert!(
            matches!(err, Error::NonFinite { what } if what.contains("base")),
            "{err}"
        );
    }
}

#[test]
fn a_ridge_of_the_wrong_length_or_sign_is_rejected() {
    let p = build_with(|_| {}).unwrap();
    let err = p.clone().with_ridge(vec![0.0, 0.0]).unwrap_err();
    assert!(
        matches!(err, Error::ShapeMismatch { what, .. } if what.contains("ridge")),
        "{err}"
    );
    for bad in [-1e-9, f64::NAN] {
        let err = p.clone().with_ridge(vec![bad]).unwrap_err();
        assert!(
            matches!(
                err,
                Error::InvalidParameter {
                    name: "baseline_ridge",
                    ..
                }
            ),
            "{err}"
        );
    }
    assert_eq!(p.with_ridge(vec![0.25]).unwrap().ridge(), &[0.25]);
}

#[test]
fn groups_that_do_not_partition_the_atoms_are_rejected() {
    let p = build_with(|_| {}).unwrap();
    let group = |start, end| Group {
        start,
        end,
        weight: 0.5,
        log_norm: 0.0,
    };
    // A gap, an overlap, too few and too many atoms, a reversed range.
    for groups in [
        vec![group(0, 1), group(2, 3)],
        vec![group(0, 2), group(1, 3)],
        vec![group(0, 2)],
        vec![group(0, 2), group(2, 4)],
        vec![group(1, 0)],
    ] {
        let err = p.clone().with_groups(groups.clone()).unwrap_err();
        assert!(
            matches!(err, Error::ShapeMismatch { .. }),
            "{groups:?}: {err}"
        );
    }
    let err = p
        .clone()
        .with_groups(vec![Group {
            weight: f64::NAN,
            ..group(0, 3)
        }])
        .unwrap_err();
    assert!(matches!(err, Error::NonFinite { .. }), "{err}");
    let err = p
        .clone()
        .with_groups(vec![Group {
            weight: -0.1,
            ..group(0, 3)
        }])
        .unwrap_err();
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err}");
    assert!(p
        .with_groups(vec![group(0, 1), group(1, 3), group(3, 3)])
        .is_ok());
}

#[test]
fn a_constant_term_is_raised_only_in_range_and_finite() {
    let mut p = build_with(|_| {}).unwrap();
    p.add_to_linear(0, 0.4).unwrap();
    assert!((p.linear()[0] - 0.5).abs() < 1e-15);
    assert!(matches!(
        p.add_to_linear(1, 0.1),
        Err(Error::ShapeMismatch { .. })
    ));
    assert!(matches!(
        p.add_to_linear(0, f64::INFINITY),
        Err(Error::NonFinite { .. })
    ));
    assert!(
        (p.linear()[0] - 0.5).abs() < 1e-15,
        "a rejected raise leaves the term"
    );
}

/// The bits of a value, gradient and Hessian.
fn bits(e: &DualEvaluation) -> Vec<u64> {
    std::iter::once(e.value)
        .chain(e.gradient.iter().copied())
        .chain(e.hessian.iter().copied())
        .map(f64::to_bits)
        .collect()
}

#[test]
fn the_two_stages_give_the_bits_of_one_evaluation_on_every_path() {
    let f = |i: usize, a: f64| ((i as f64 * a).sin() * 1e4).fract();
    // 0 to 5 multipliers (the fused kernels and the general passes), 37 atoms in three groups
    // of unequal sizes (tails of every length), a massless atom and a massless group.
    let n = 37;
    let groups = vec![
        Group {
            start: 0,
            end: 13,
            weight: 0.2,
            log_norm: 0.3,
        },
        Group {
            start: 13,
            end: 18,
            weight: 0.3,
            log_norm: 0.0,
        },
        Group {
            start: 18,
            end: n,
            weight: 0.5,
            log_norm: 19f64.ln(),
        },
    ];
    let mut problems: Vec<DualProblem> = (0..=5)
        .map(|m| {
            let mut base: Vec<f64> = (0..n).map(|i| 3.0 * f(i, 0.9) - 1.0).collect();
            base[4] = f64::NEG_INFINITY;
            for b in &mut base[13..18] {
                *b = f64::NEG_INFINITY;
            }
            let reward: Vec<f64> = (0..n).map(|i| f(i, 1.7)).collect();
            let design: Vec<f64> = (0..n * m).map(|i| f(i, 2.3)).collect();
            let linear = (0..m).map(|a| 0.1 * a as f64 - 0.2).collect();
            DualProblem::single_group(0.3, linear, base, reward, design)
                .unwrap()
                .with_ridge(vec![0.01; m])
                .unwrap()
                .with_groups(groups.clone())
                .unwrap()
        })
        .collect();
    // And the small-groups path (the exact gating dual), which evaluates in one stage.
    problems.push(problem_of_small_groups());
    for p in &problems {
        let m = p.multipliers();
        for eta in [1e-3, 0.4, 20.0] {
            let v: Vec<f64> = (0..m).map(|a| 0.3 - 0.2 * a as f64).collect();
            let one = p.evaluate(eta, &v).unwrap();
            let value = p.evaluate_value(eta, &v).unwrap();
            assert_eq!(
                value.value().to_bits(),
                one.value.to_bits(),
                "m = {m}, η = {eta}"
            );
            assert_eq!(bits(&p.finish(value)), bits(&one), "m = {m}, η = {eta}");
        }
    }
    // A value that is not finite is `None` at the first stage too.
    let p = &problems[1];
    assert!(p.evaluate(1e-300, &[1e300]).is_none());
    assert!(p.evaluate_value(1e-300, &[1e300]).is_none());
}

/// 40 states × 3 options, one multiplier: the exact gating dual's layout.
fn problem_of_small_groups() -> DualProblem {
    let (groups, k) = (40, 3);
    let n = groups * k;
    let f = |i: usize, a: f64| ((i as f64 * a).sin() * 1e4).fract();
    let base: Vec<f64> = (0..n).map(|i| f(i, 1.3) - 1.0).collect();
    let reward: Vec<f64> = (0..n).map(|i| 2.0 * f(i, 0.7)).collect();
    let design: Vec<f64> = (0..n).map(|i| f(i, 2.9)).collect();
    let p = DualProblem::single_group(0.3, vec![0.2], base, reward, design)
        .unwrap()
        .with_groups(
            (0..groups)
                .map(|g| Group {
                    start: g * k,
                    end: (g + 1) * k,
                    weight: 1.0 / groups as f64,
                    log_norm: 0.0,
                })
                .collect(),
        )
        .unwrap();
    assert!(p.small_groups.is_some());
    p
}
