//! The run loop's sampling pass: contexts and actions drawn from the policy, episodes evaluated
//! in parallel on a trial's pooled task workers, and the samples gathered into a learner's batch.

use nalgebra::{DMatrix, DVector};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::learner::Batch;
use crate::policy::{MixedOptions, Sampler};
use crate::task::{Evaluation, Task};
use crate::{Error, Result};

/// One iteration's new samples.
#[derive(Debug, Clone)]
pub(super) struct Samples {
    /// What the policy saw ([`Task::policy_context`]); the batch's contexts.
    pub(super) contexts: Vec<DVector<f64>>,
    pub(super) actions: Vec<DVector<f64>>,
    pub(super) options: Vec<usize>,
    pub(super) rewards: Vec<f64>,
    /// Each episode's behaviour descriptor, when the task gives them ([`gather_behaviours`]).
    pub(super) behaviours: Option<Vec<Vec<f64>>>,
}

/// Task workers kept for a whole trial (one per chunk of a batch), so that a simulator is built
/// once per trial and thread instead of once per rayon job and iteration.
pub(super) struct WorkerPool<W> {
    workers: Vec<std::sync::Mutex<Option<W>>>,
}

impl<W: Send> WorkerPool<W> {
    pub(super) fn new(size: usize) -> Self {
        Self {
            workers: (0..size.max(1))
                .map(|_| std::sync::Mutex::new(None))
                .collect(),
        }
    }
}

/// Refuses a policy context `x` of another length than the `first` one of its batch.
pub(super) fn check_policy_context_len<T: Task>(
    task: &T,
    first: Option<&DVector<f64>>,
    x: &DVector<f64>,
) -> Result<()> {
    match first.filter(|f| f.len() != x.len()) {
        Some(first) => Err(Error::invalid(
            "policy context",
            format!("{} values", x.len()),
            format!(
                "the {} task's policy_context must return as many values for every \
                 context (it returned {} before)",
                task.name(),
                first.len()
            ),
        )),
        None => Ok(()),
    }
}

/// `n` contexts drawn from a task and the policy's (option, action) for each.
pub(super) struct Drawn {
    /// The task's contexts: what [`Task::evaluate`] takes.
    pub(super) raw: Vec<DVector<f64>>,
    /// What the policy saw of them ([`Task::policy_context`]).
    pub(super) contexts: Vec<DVector<f64>>,
    pub(super) actions: Vec<DVector<f64>>,
    pub(super) options: Vec<usize>,
}

/// Draws `n` contexts and the policy's (option, action) for each from `rng`, in the run loop's
/// order: context, then option and action, sample by sample.
pub(super) fn draw_actions<T: Task>(
    task: &T,
    policy: &MixedOptions,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Drawn> {
    let mut drawn = Drawn {
        raw: Vec::with_capacity(n),
        contexts: Vec::with_capacity(n),
        actions: Vec::with_capacity(n),
        options: Vec::with_capacity(n),
    };
    let mut sampler = Sampler::new(policy);
    for _ in 0..n {
        let s = task.sample_context(rng);
        let x = task.policy_context(&s);
        check_policy_context_len(task, drawn.contexts.first(), &x)?;
        let (o, a) = sampler.sample(x.as_slice(), rng);
        drawn.raw.push(s);
        drawn.contexts.push(x);
        drawn.actions.push(a);
        drawn.options.push(o);
    }
    Ok(drawn)
}

/// Draws `n` samples ([`draw_actions`]), then evaluates the episodes on the pool's workers.
pub(super) fn draw<T: Task>(
    task: &T,
    policy: &MixedOptions,
    n: usize,
    rng: &mut ChaCha8Rng,
    pool: &WorkerPool<T::Worker>,
) -> Result<Samples> {
    let drawn = draw_actions(task, policy, n, rng)?;
    // The task evaluates the context it drew, not the policy's view of it.
    let outcomes = evaluate_on_pool(task, &drawn.raw, &drawn.actions, pool, |e| {
        (e.reward, e.behaviour)
    })?;
    let (rewards, behaviours): (Vec<f64>, Vec<Option<Vec<f64>>>) = outcomes.into_iter().unzip();
    Ok(Samples {
        contexts: drawn.contexts,
        actions: drawn.actions,
        options: drawn.options,
        rewards,
        behaviours: gather_behaviours(task, behaviours)?,
    })
}

/// The episodes' behaviour descriptors: `None` when the task gave none, all of them when it
/// gave one for every episode, each of one length.
///
/// # Errors
/// [`Error::InvalidParameter`] naming the task when it gave a descriptor for some episodes and
/// not for others, or descriptors of different lengths.
pub(super) fn gather_behaviours<T: Task>(
    task: &T,
    behaviours: Vec<Option<Vec<f64>>>,
) -> Result<Option<Vec<Vec<f64>>>> {
    let given = behaviours.iter().filter(|b| b.is_some()).count();
    if given == 0 {
        return Ok(None);
    }
    let width = behaviours.iter().flatten().next().map_or(0, Vec::len);
    let odd = behaviours
        .iter()
        .position(|b| b.as_ref().is_none_or(|b| b.len() != width || b.is_empty()));
    if let Some(i) = odd {
        return Err(Error::invalid(
            "behaviour descriptor",
            format!(
                "episode {i}: {}",
                behaviours[i]
                    .as_ref()
                    .map_or("none".to_string(), |b| format!("{} values", b.len()))
            ),
            format!(
                "the {} task must give a behaviour descriptor for every episode or for none, \
                 always of one non-zero length ({width} values for the first)",
                task.name()
            ),
        ));
    }
    Ok(Some(behaviours.into_iter().flatten().collect()))
}

/// Evaluates episode i on (`contexts[i]`, `actions[i]`) on the pool's workers and keeps
/// `keep(evaluation)` of each, in order.
pub(super) fn evaluate_on_pool<T: Task, O: Send>(
    task: &T,
    contexts: &[DVector<f64>],
    actions: &[DVector<f64>],
    pool: &WorkerPool<T::Worker>,
    keep: impl Fn(Evaluation) -> O + Sync,
) -> Result<Vec<O>> {
    // Episodes are deterministic given (s, a), so evaluating them in parallel keeps the bits.
    // One contiguous chunk per pooled worker; each chunk locks its own worker.
    let chunk = contexts.len().div_ceil(pool.workers.len()).max(1);
    Ok(contexts
        .par_chunks(chunk)
        .zip(actions.par_chunks(chunk))
        .zip(pool.workers.par_iter())
        .map(|((ss, aa), slot)| -> Result<Vec<O>> {
            let mut guard = slot.lock().map_err(|_| Error::WorkerPanicked {
                task: task.name().to_string(),
            })?;
            if guard.is_none() {
                *guard = Some(task.worker()?);
            }
            let worker = guard.as_mut().expect("just created");
            task.evaluate_batch(worker, ss, aa)
                .into_iter()
                .map(|e| e.map(&keep))
                .collect()
        })
        .collect::<Result<Vec<Vec<O>>>>()?
        .into_iter()
        .flatten()
        .collect())
}

/// The batch an update learns from: the fresh samples, after the previous iteration's when
/// there are some to reuse.
pub(super) fn iteration_batch(
    previous: Option<&Samples>,
    fresh: &Samples,
    action_dim: usize,
) -> Batch {
    match previous {
        Some(prev) => to_batch(&[prev, fresh], action_dim),
        None => to_batch(&[fresh], action_dim),
    }
}

fn to_batch(parts: &[&Samples], action_dim: usize) -> Batch {
    let n: usize = parts.iter().map(|p| p.rewards.len()).sum();
    // The policy's context dimension (the task's featurisation of its contexts).
    let context_dim = parts
        .iter()
        .find_map(|p| p.contexts.first())
        .map_or(0, DVector::len);
    // Behaviours only when every part has them, of one width (one task gives all or none).
    let width = parts
        .iter()
        .find_map(|p| p.behaviours.as_ref().and_then(|b| b.first()))
        .map(Vec::len);
    let behaviours = width.filter(|&w| {
        parts.iter().all(|p| {
            p.behaviours
                .as_ref()
                .is_some_and(|b| b.len() == p.rewards.len() && b.iter().all(|r| r.len() == w))
        })
    });
    let mut batch = Batch {
        contexts: DMatrix::zeros(n, context_dim),
        actions: DMatrix::zeros(n, action_dim),
        rewards: Vec::with_capacity(n),
        options: Vec::with_capacity(n),
        behaviours: behaviours.map(|w| DMatrix::zeros(n, w)),
    };
    let mut i = 0;
    for p in parts {
        for k in 0..p.rewards.len() {
            batch
                .contexts
                .row_mut(i)
                .copy_from(&p.contexts[k].transpose());
            batch
                .actions
                .row_mut(i)
                .copy_from(&p.actions[k].transpose());
            if let (Some(rows), Some(b)) = (batch.behaviours.as_mut(), p.behaviours.as_ref()) {
                rows.row_mut(i)
                    .iter_mut()
                    .zip(&b[k])
                    .for_each(|(r, v)| *r = *v);
            }
            i += 1;
        }
        batch.rewards.extend_from_slice(&p.rewards);
        batch.options.extend_from_slice(&p.options);
    }
    batch
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::{GaussianTask, GaussianTaskConfig};

    fn gaussian() -> GaussianTask {
        GaussianTask::new(GaussianTaskConfig::default()).unwrap()
    }

    fn samples(behaviours: Option<Vec<Vec<f64>>>, n: usize, offset: f64) -> Samples {
        Samples {
            contexts: vec![DVector::zeros(0); n],
            actions: (0..n)
                .map(|i| DVector::from_element(1, offset + i as f64))
                .collect(),
            options: vec![0; n],
            rewards: vec![0.0; n],
            behaviours,
        }
    }

    #[test]
    fn behaviours_are_gathered_for_all_episodes_or_none() {
        let task = gaussian();
        assert_eq!(gather_behaviours(&task, vec![None, None]).unwrap(), None);
        assert_eq!(
            gather_behaviours(&task, vec![Some(vec![1.0, 2.0]), Some(vec![3.0, 4.0])]).unwrap(),
            Some(vec![vec![1.0, 2.0], vec![3.0, 4.0]])
        );
        for (bad, found) in [
            (vec![Some(vec![1.0]), None], "episode 1: none"),
            (vec![None, Some(vec![1.0])], "episode 0: none"),
            (
                vec![Some(vec![1.0]), Some(vec![1.0, 2.0])],
                "episode 1: 2 values",
            ),
            (vec![Some(vec![]), Some(vec![])], "episode 0: 0 values"),
        ] {
            match gather_behaviours(&task, bad) {
                Err(Error::InvalidParameter {
                    name,
                    value,
                    reason,
                }) => {
                    assert_eq!(name, "behaviour descriptor");
                    assert_eq!(value, found);
                    assert!(reason.contains("gaussian task"), "{reason}");
                }
                other => panic!("{found}: {other:?}"),
            }
        }
    }

    #[test]
    fn the_batch_stacks_the_behaviours_in_sample_order() {
        let previous = samples(Some(vec![vec![1.0, 10.0], vec![2.0, 20.0]]), 2, 0.0);
        let fresh = samples(Some(vec![vec![3.0, 30.0]]), 1, 5.0);
        let b = iteration_batch(Some(&previous), &fresh, 1);
        let rows = b.behaviours.expect("every part has behaviours");
        assert_eq!(rows.shape(), (3, 2));
        assert_eq!(rows.column(0).as_slice(), &[1.0, 2.0, 3.0]);
        assert_eq!(rows.column(1).as_slice(), &[10.0, 20.0, 30.0]);
        assert_eq!(b.actions[(2, 0)], 5.0);
        // A part without behaviours (the ask–tell interface's): the batch has none.
        let told = samples(None, 2, 0.0);
        assert!(iteration_batch(Some(&told), &fresh, 1).behaviours.is_none());
    }
}
