//! LHiREPS-plus (beyond the thesis): the LHiREPS update (EM option step by default) followed by a
//! birth–death step that moves options off modes another option already holds.
//!
//! After the LHiREPS step has produced the new policy π', with K options, each option o is
//! compared under its covariance floored at Σ₀,o, the covariance it is re-initialised with
//! ([`LHiRepsPlusConfig::respawn_std`]; by default the one option o had in the first policy of
//! the trial): Σ̃_o = the Loewner maximum of Σ_o and Σ₀,o ([`plus_rule::floored_covariance`]).
//! Without the floor, converged options are so narrow that no two of them ever look alike.
//!
//! 1. **Live** options have a gating share E_s π'(o|s) ≥ 0.1/K over the batch's contexts and a
//!    step that was not dead; the others are surplus.
//! 2. **Score**: the old responsibilities' mean reward Σᵢ q(o|sᵢ,aᵢ) Rᵢ / Σᵢ q(o|sᵢ,aᵢ). An
//!    option whose score is within 10⁻⁶ of the batch's reward range above its worst reward holds
//!    no mode (its step would follow the entropy term alone, away from every option) and is
//!    surplus.
//! 3. **Redundancy**: in decreasing score, an option is kept unless its symmetric KL
//!    E_s [KL(õ‖k̃) + KL(k̃‖õ)] to an already kept option k is below
//!    `redundancy_threshold` · d (d the action dimension; with equal floored covariances this is
//!    the squared Mahalanobis gap of the means): then it is surplus — the worse of the two.
//!    **Dominated**: on a batch of costs (every reward ≤ 0), a kept option whose score is below
//!    `dominated_ratio` times the best option's (mean cost more than that many times the best's)
//!    for `dominated_updates` updates in a row is surplus too ([`plus_rule::dominated_cost`]);
//!    it is re-initialised with its respawn covariance scaled by `dominated_respawn_scale`², so
//!    that it starts near its sample instead of over the whole initial spread.
//! 4. **Archive**: the learner keeps the `archive_size` best samples (s, a, R) of the batches of
//!    the trial that no kept option explains, where option k explains (s, a) when
//!    (a − μ_k(s))ᵀ Σ̃_k⁻¹ (a − μ_k(s)) ≤ `explained_radius`² · d.
//! 5. **Birth**: each surplus option, in index order, is re-initialised at the best archived
//!    sample (s*, a*) that no kept option explains — mean μ(s*) = a* with the initial gain, bias
//!    a* − G₀φ₁(s*), covariance Σ₀,o — and its gating row is set so that π(o|s) = 1/K with the
//!    other rows unchanged ([`plus_rule::uniform_share_row`]); it then counts as kept. When no
//!    archived sample is unexplained, the mean at the batch's mean features is drawn uniformly
//!    from the bounding box of the batch's actions, with a ChaCha8 stream seeded from the bits of
//!    the batch's rewards and the update count ([`plus_rule::batch_seed`]): deterministic for a
//!    run's seed.
//!
//! **Behaviour.** When the batch carries behaviour descriptors ([`Batch::behaviours`], b ∈ ℝ^d_b;
//! the reaching task's tips at the via-point steps), steps 3–5 judge what options *do*
//! ([`super::plus_behaviour`]): each option's fit is the Gaussian of the batch's behaviours
//! weighted by its old responsibilities, its covariance floored at
//! diag(`behaviour_floor`² · v), v each coordinate's variance over the trial's first batch.
//! Redundant: symmetric KL of two fits below `behaviour_redundancy` · d_b. Explained: a sample's
//! behaviour within Mahalanobis² `behaviour_radius`² · d_b of a kept option's fit (a
//! re-initialised option counts as a fit at its sample's behaviour with the floor as
//! covariance). With `diverse_archive` (off by default), a sample is archived, from the best
//! down, only when no better archived one, as a fit at the floor around it, explains it, so
//! that near copies of one good episode cannot crowd out the other places the batches have
//! seen. With no unexplained sample a surplus option is left as the LHiREPS step
//! made it: a uniform draw in weight space says nothing about where it lands in behaviour.
//!
//! KL bounds: every option step and the gating step are LHiREPS's, within their bounds. When an
//! option step's realised KL exceeds ε_o by more than 0.1 % (η at its floor on an option whose
//! samples' rewards are all but equal, the entropy term dominating), the LHiREPS step is redone
//! for every option with κ raised by 10 % (at least 0.01), up to `kappa_retries` times, with a
//! warning
//! (`options.csv` has each option's realised `kl_weights`, also the first step of a re-initialised
//! option). A re-initialisation is a jump outside any bound, by design: each one is a warning of
//! the iteration naming the option, why it was surplus, where it went and the jump's KL
//! E_s KL(new option ‖ old option), and the update's `kl_policy` is the KL of the whole update,
//! jumps included. With K = 1 nothing is ever surplus: the update is LHiREPS's.
//!
//! State: the archive and the initial covariances live in the trial's [`LearnerMemory`]
//! ([`Learner::update_with_memory`]); [`Learner::update`] without a memory treats the given
//! policy as the trial's first and the batch as the only one seen.

use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::plus_behaviour::{behaviour_floor, BehaviourFit, BehaviourJudge};
use super::plus_rule::{
    batch_seed, dominated_cost, floored, mahalanobis_sq, symmetric_kl, uniform_share_row,
};
use super::{
    policy_kl, Batch, LHiReps, LHiRepsConfig, LHiRepsPlusConfig, Learner, LearnerMemory,
    PreparedBatch, Update, UpdateReport,
};
use crate::policy::{LinearGaussian, MixedOptions, SoftmaxGating};
use crate::Result;

/// The LHiREPS-plus learner (label `lhireps-plus`; module documentation).
#[derive(Debug, Clone, Copy)]
pub struct LHiRepsPlus {
    config: LHiRepsPlusConfig,
}

/// An archived sample: context features, action, raw reward, behaviour (when the batch had one).
#[derive(Debug, Clone)]
struct Archived {
    features: Vec<f64>,
    action: DVector<f64>,
    reward: f64,
    behaviour: Option<Vec<f64>>,
}

/// What LHiREPS-plus keeps between the updates of a trial.
#[derive(Debug, Clone)]
struct PlusState {
    /// Per option: the gain and covariance it is re-initialised with.
    initial: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    archive: Vec<Archived>,
    updates: u64,
    /// The behaviour fits' floor, from the first batch with behaviours ([`behaviour_floor`]).
    behaviour_floor: Option<DMatrix<f64>>,
    /// Per option: for how many updates in a row it has been dominated.
    dominated_for: Vec<u32>,
}

impl PlusState {
    fn new(policy: &MixedOptions, config: &LHiRepsPlusConfig) -> Self {
        let initial: Vec<(DMatrix<f64>, DMatrix<f64>)> = policy
            .options()
            .iter()
            .map(|o| {
                let covariance = match config.respawn_std {
                    Some(s) => {
                        DMatrix::from_diagonal_element(o.action_dim(), o.action_dim(), s * s)
                    }
                    None => o.covariance().clone(),
                };
                (o.gain().clone(), covariance)
            })
            .collect();
        Self {
            dominated_for: vec![0; initial.len()],
            initial,
            archive: Vec::new(),
            updates: 0,
            behaviour_floor: None,
        }
    }

    /// Whether the state was made for a policy of this shape (a memory reused across runs is reset).
    fn fits(&self, policy: &MixedOptions) -> bool {
        self.initial.len() == policy.len()
            && self
                .initial
                .iter()
                .zip(policy.options())
                .all(|((g, _), o)| g.shape() == o.gain().shape())
    }
}

impl LHiRepsPlus {
    /// LHiREPS-plus with `config`.
    #[must_use]
    pub fn new(config: LHiRepsPlusConfig) -> Self {
        Self { config }
    }

    /// Options o whose sample (rows of `features`, `actions`) is explained by one of `kept`.
    fn explained(
        kept: &[LinearGaussian],
        features: &DMatrix<f64>,
        actions: &DMatrix<f64>,
        limit: f64,
    ) -> Vec<bool> {
        // One task per kept option; the or over options does not depend on their order.
        let distances: Vec<Vec<f64>> = kept
            .par_iter()
            .map(|option| mahalanobis_sq(option, features, actions))
            .collect();
        let mut out = vec![false; actions.nrows()];
        for distance in distances {
            for (e, m) in out.iter_mut().zip(distance) {
                *e |= m <= limit;
            }
        }
        out
    }

    /// The behaviour tests of this update when the batch has behaviours (the floor from the
    /// trial's first such batch, kept in `state`).
    fn behaviour_judge(
        &self,
        batch: &Batch,
        prepared: &PreparedBatch,
        state: &mut PlusState,
    ) -> Option<BehaviourJudge> {
        let behaviours = batch.behaviours.as_ref()?;
        if state
            .behaviour_floor
            .as_ref()
            .is_some_and(|f| f.nrows() != behaviours.ncols())
        {
            state.behaviour_floor = None;
        }
        let floor = state
            .behaviour_floor
            .get_or_insert_with(|| behaviour_floor(behaviours, self.config.behaviour_floor))
            .clone();
        Some(BehaviourJudge::new(
            behaviours,
            &prepared.responsibilities,
            floor,
            self.config.behaviour_redundancy,
            self.config.behaviour_radius,
        ))
    }

    /// The birth–death step on the LHiREPS step's policy `new` (module documentation).
    #[allow(clippy::too_many_lines)]
    fn birth_death(
        &self,
        new: &mut MixedOptions,
        batch: &Batch,
        prepared: &PreparedBatch,
        state: &mut PlusState,
        report: &mut UpdateReport,
    ) -> Result<()> {
        let k = new.len();
        let d = new.action_dim() as f64;
        let floors: Vec<LinearGaussian> = new
            .options()
            .par_iter()
            .zip(&state.initial)
            .map(|(o, (_, floor))| floored(o, floor))
            .collect::<Result<_>>()?;
        let features = &prepared.option_features;
        // 1. Live options.
        let log_gating = new
            .gating()
            .log_probabilities_batch(&prepared.gating_features);
        let live: Vec<bool> = (0..k)
            .map(|o| {
                let share = log_gating.column(o).iter().map(|l| l.exp()).sum::<f64>()
                    / prepared.n.max(1) as f64;
                share >= 0.1 / k as f64 && !report.options.get(o).is_some_and(|r| r.dead)
            })
            .collect();
        // 2. Scores.
        let score: Vec<f64> = (0..k)
            .map(|o| {
                let q = prepared.responsibilities.column(o);
                let mass = q.sum();
                if mass > 0.0 {
                    q.iter()
                        .zip(&batch.rewards)
                        .map(|(q, r)| q * r)
                        .sum::<f64>()
                        / mass
                } else {
                    f64::NEG_INFINITY
                }
            })
            .collect();
        // An option whose samples are as bad as the batch's worst holds no mode: its step has
        // no reward differences to follow (only the entropy term), so it would drift away.
        let (worst, best) = batch
            .rewards
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                (lo.min(*r), hi.max(*r))
            });
        let flat = |o: usize| score[o] - worst <= FLAT_SCORE * (best - worst);
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
        // With behaviours, redundancy and "explained" are judged by what the options did.
        let judge = self.behaviour_judge(batch, prepared, state);
        // 3. Redundancy, greedily from the best option down.
        let mut kept: Vec<usize> = Vec::with_capacity(k);
        // (option, why, whether it is dominated)
        let mut surplus: Vec<(usize, String, bool)> = Vec::new();
        let threshold = self.config.redundancy_threshold * d;
        let all_costs = batch.rewards.iter().all(|r| *r <= 0.0);
        for &o in &order {
            if !live[o] {
                surplus.push((o, "not live".into(), false));
                continue;
            }
            if flat(o) {
                surplus.push((o, "no better than the batch's worst sample".into(), false));
                continue;
            }
            let twin = match &judge {
                Some(judge) => judge.twin(o, &kept).map(|(j, kl)| (j, kl, "behaviour")),
                None => kept
                    .iter()
                    .map(|&j| (j, symmetric_kl(&floors[o], &floors[j], features)))
                    .find(|(_, kl)| *kl < threshold)
                    .map(|(j, kl)| (j, kl, "floored")),
            };
            if let Some((j, kl, what)) = twin {
                surplus.push((
                    o,
                    format!("redundant with option {j} ({what} symmetric KL {kl:.3})"),
                    false,
                ));
                continue;
            }
            // The best option is the first kept; the others are judged against it.
            let streak = &mut state.dominated_for[o];
            match (self.config.dominated_ratio, kept.first()) {
                (Some(ratio), Some(&b)) if dominated_cost(score[o], score[b], ratio, all_costs) => {
                    *streak += 1;
                    if *streak >= self.config.dominated_updates {
                        surplus.push((
                            o,
                            format!(
                                "dominated: mean cost {:.4}, more than {ratio} times option {b}'s {:.4}, for {streak} updates",
                                -score[o], -score[b]
                            ),
                            true,
                        ));
                        continue;
                    }
                }
                _ => *streak = 0,
            }
            kept.push(o);
        }
        // 4. The archive: the best samples seen that no kept option explains.
        let limit = self.config.explained_radius.powi(2) * d;
        let new_dim = new.action_dim();
        let kept_floors: Vec<LinearGaussian> = kept.iter().map(|&o| floors[o].clone()).collect();
        let kept_fits: Vec<BehaviourFit> =
            judge.as_ref().map_or_else(Vec::new, |j| j.fits_of(&kept));
        let mut candidates = std::mem::take(&mut state.archive);
        candidates.extend((0..batch.len()).map(|i| {
            Archived {
                features: features.row(i).iter().copied().collect(),
                action: batch.actions.row(i).transpose(),
                reward: batch.rewards[i],
                behaviour: batch
                    .behaviours
                    .as_ref()
                    .map(|b| b.row(i).iter().copied().collect()),
            }
        }));
        if judge.is_some() {
            // Judged by behaviour, a sample without one cannot be placed.
            candidates.retain(|c| c.behaviour.is_some());
        }
        candidates.sort_by(|a, b| b.reward.total_cmp(&a.reward));
        candidates.dedup_by(|a, b| {
            a.reward == b.reward && a.action == b.action && a.features == b.features
        });
        let explained_in = |archive: &[Archived],
                            kept_floors: &[LinearGaussian],
                            kept_fits: &[BehaviourFit]|
         -> Vec<bool> {
            match &judge {
                Some(judge) => archive
                    .iter()
                    .map(|c| {
                        c.behaviour
                            .as_ref()
                            .is_none_or(|b| judge.explains(kept_fits, b))
                    })
                    .collect(),
                None => {
                    let (cf, ca) = stack(archive, features.ncols(), new_dim);
                    Self::explained(kept_floors, &cf, &ca, limit)
                }
            }
        };
        let explained = explained_in(&candidates, &kept_floors, &kept_fits);
        let unexplained = candidates
            .into_iter()
            .zip(explained)
            .filter(|(_, e)| !e)
            .map(|(c, _)| c);
        state.archive = match &judge {
            // Every candidate has a behaviour here (retained above).
            Some(judge) if self.config.diverse_archive => judge.spaced(
                unexplained,
                |c| c.behaviour.as_deref().unwrap_or(&[]),
                self.config.archive_size,
            ),
            _ => unexplained.take(self.config.archive_size).collect(),
        };
        // 5. Births, in index order.
        surplus.sort_by_key(|(o, _, _)| *o);
        let mut rng: Option<ChaCha8Rng> = None;
        let mut uniform_box: Option<UniformBox> = None;
        // Which archived samples the kept options explain, kept up to date birth by birth: the
        // test is an "or" over the kept options, so a birth only adds its own.
        let mut explained = explained_in(&state.archive, &kept_floors, &kept_fits);
        for (o, why, dominated) in surplus {
            let (gain, covariance) = &state.initial[o];
            let (mean_features, action, origin) = match explained.iter().position(|e| !e) {
                Some(i) => {
                    let a = state.archive.remove(i);
                    explained.remove(i);
                    let origin = format!("the best unexplained sample (reward {:.4})", a.reward);
                    if let (Some(judge), Some(b)) = (&judge, &a.behaviour) {
                        let born_fit: Vec<BehaviourFit> = judge.fit_at(b).into_iter().collect();
                        for (e, c) in explained.iter_mut().zip(&state.archive) {
                            *e = *e
                                || c.behaviour
                                    .as_ref()
                                    .is_none_or(|b| judge.explains(&born_fit, b));
                        }
                    }
                    (DVector::from_vec(a.features), a.action, origin)
                }
                // Judged by behaviour, an option goes only where the batches saw something no
                // kept option does; with nowhere to go it stays (a uniform draw in weight space
                // lands anywhere in behaviour, docs/lhireps-plus.md).
                None if judge.is_some() => {
                    report.warnings.push(format!(
                        "option {o} left as it is: {why}, but no archived sample is unexplained"
                    ));
                    continue;
                }
                None => {
                    let rng = rng.get_or_insert_with(|| {
                        ChaCha8Rng::seed_from_u64(batch_seed(&batch.rewards, state.updates))
                    });
                    // The batch's action box and mean features, once per update: per birth
                    // they were about a quarter of what plus adds to an LHiREPS-EM update.
                    let UniformBox { ranges, mean } =
                        uniform_box.get_or_insert_with(|| UniformBox {
                            ranges: batch
                                .actions
                                .column_iter()
                                .map(|c| (c.min(), c.max()))
                                .collect(),
                            mean: DVector::from_iterator(
                                features.ncols(),
                                features.column_iter().map(|c| c.mean()),
                            ),
                        });
                    let action = DVector::from_iterator(
                        ranges.len(),
                        ranges.iter().map(|&(lo, hi)| {
                            if hi > lo {
                                rng.random_range(lo..hi)
                            } else {
                                lo
                            }
                        }),
                    );
                    (
                        mean.clone(),
                        action,
                        "a uniform draw (no unexplained sample)".into(),
                    )
                }
            };
            let bias = &action - gain * &mean_features;
            // A dominated option restarts near its sample, not over the whole initial spread.
            let scale = if dominated {
                self.config.dominated_respawn_scale
            } else {
                1.0
            };
            let born = LinearGaussian::new(bias, gain.clone(), covariance * (scale * scale))?;
            let jump = born
                .kl_terms(&new.options()[o])
                .at_batch(features)
                .iter()
                .sum::<f64>()
                / prepared.n.max(1) as f64;
            let share =
                match uniform_share_row(new.gating().parameters(), &prepared.gating_features, o) {
                    Some(row) => {
                        let mut parameters = new.gating().parameters().clone();
                        parameters.row_mut(o).copy_from(&row.transpose());
                        new.set_gating(SoftmaxGating::from_parameters(parameters)?)?;
                        "share 1/K"
                    }
                    None => "gating unchanged (no share fit)",
                };
            let at: Vec<String> = action.iter().take(4).map(|v| format!("{v:.3}")).collect();
            report.warnings.push(format!(
                "option {o} re-initialised: {why}; at {origin}, mean [{}{}], {share}; jump KL {jump:.3}",
                at.join(", "),
                if action.len() > 4 { ", …" } else { "" }
            ));
            // Later births test "explained" against it floored, as against every kept option:
            // a restart at Σ₀ is its own floor, a dominated one is narrower.
            if judge.is_none() {
                let born_floor = if dominated {
                    floored(&born, covariance)?
                } else {
                    born.clone()
                };
                let (cf, ca) = stack(&state.archive, features.ncols(), new_dim);
                let by_born = Self::explained(std::slice::from_ref(&born_floor), &cf, &ca, limit);
                for (e, b) in explained.iter_mut().zip(by_born) {
                    *e = *e || b;
                }
            }
            new.set_option(o, born)?;
            state.dominated_for[o] = 0;
        }
        state.updates += 1;
        Ok(())
    }
}

/// Where a birth without an unexplained sample lands: uniformly in the batch's action box, at
/// its mean features.
struct UniformBox {
    /// (min, max) of each action coordinate over the batch.
    ranges: Vec<(f64, f64)>,
    /// The batch's mean option features.
    mean: DVector<f64>,
}

/// Relative excess over the option bound ε at which the LHiREPS step is redone with κ raised.
const KL_TOLERANCE: f64 = 1e-3;

/// An option whose mean reward is within this fraction of the batch's reward range above the
/// batch's worst reward is surplus (our choice: far below any mode of either task, far above
/// rounding).
const FLAT_SCORE: f64 = 1e-6;

/// The archived samples' features and actions as matrices (rows in archive order).
fn stack(
    samples: &[Archived],
    feature_dim: usize,
    action_dim: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let f = DMatrix::from_fn(samples.len(), feature_dim, |i, j| samples[i].features[j]);
    let a = DMatrix::from_fn(samples.len(), action_dim, |i, j| samples[i].action[j]);
    (f, a)
}

impl Learner for LHiRepsPlus {
    fn name(&self) -> &'static str {
        "lhireps-plus"
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        self.update_with_memory(policy, batch, &mut LearnerMemory::default())
    }

    fn update_with_memory(
        &self,
        policy: &MixedOptions,
        batch: &Batch,
        memory: &mut LearnerMemory,
    ) -> Result<Update> {
        self.config.validate()?;
        super::on_pool(|| self.update_on_pool(policy, batch, memory))
    }
}

impl LHiRepsPlus {
    /// [`Learner::update_with_memory`] after the settings check, on a thread of rayon's pool.
    fn update_on_pool(
        &self,
        policy: &MixedOptions,
        batch: &Batch,
        memory: &mut LearnerMemory,
    ) -> Result<Update> {
        let inner = LHiReps::new(self.config.lhireps);
        super::gating_step::check_alpha(self.config.lhireps.alpha_for(policy.len()), policy.len())?;
        let prepared = PreparedBatch::new(policy, batch)?;
        let mut update = inner.update_prepared(policy, batch, &prepared)?;
        // A step whose weights exceed the KL bound (η at its floor on an option whose rewards are
        // all but equal, the entropy term dominating): redo the LHiREPS step with κ raised.
        let epsilon = self.config.lhireps.option_epsilon;
        let exceeds = |u: &Update| {
            u.report
                .options
                .iter()
                .any(|r| !r.dead && r.kl_weights > epsilon * (1.0 + KL_TOLERANCE))
        };
        let mut kappa = update.report.kappa;
        let mut raises = 0;
        while exceeds(&update) && raises < self.config.lhireps.kappa_retries {
            kappa += 0.1 * kappa.abs().max(0.1);
            raises += 1;
            let raised = LHiRepsConfig {
                kappa: Some(kappa),
                ..self.config.lhireps
            };
            update = LHiReps::new(raised).update_prepared(policy, batch, &prepared)?;
        }
        if raises > 0 {
            update.report.warnings.push(format!(
                "an option step exceeded ε = {epsilon}: κ raised {raises} times to {kappa:.4} for every option{}",
                if exceeds(&update) { "; the bound is still exceeded" } else { "" }
            ));
        }
        if policy.len() < 2 {
            return Ok(update);
        }
        let state = memory.get_or_insert_with(|| PlusState::new(policy, &self.config));
        if !state.fits(policy) {
            *state = PlusState::new(policy, &self.config);
        }
        self.birth_death(
            &mut update.policy,
            batch,
            &prepared,
            state,
            &mut update.report,
        )?;
        update.report.kl_policy = policy_kl(&update.policy, policy, &prepared);
        Ok(update)
    }
}
