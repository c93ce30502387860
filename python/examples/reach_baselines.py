"""LHiREPS against CMA-ES (pycma) and MAP-Elites (pyribs) on the planar arm, same episode budget.

Each prints its best reward and how many distinct via-point solutions it holds: the pairs
(candidate at step 50, candidate at step 100) that some solution's tip passes within 0.25 m
of, at the middle context. A baseline whose package is missing is skipped.

    pip install cma ribs    # optional
    python python/examples/reach_baselines.py [--budget 30000] [--backend analytic]
"""

import argparse
import itertools

import numpy as np

import versatile

parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("--budget", type=int, default=30_000, help="episodes per method")
parser.add_argument("--backend", default="analytic", choices=["analytic", "rapier"])
parser.add_argument("--seed", type=int, default=1)
args = parser.parse_args()

env = versatile.ReachEnv(backend=args.backend)
candidates = env.via_points            # per via-point step, its candidate positions
MIDDLE = np.zeros((1, env.context_dim))
WITHIN = 0.25


def solutions(actions):
    """The distinct (candidate per via-point step) combinations the actions' tips reach."""
    actions = np.atleast_2d(actions)
    out = env.evaluate(np.repeat(MIDDLE, len(actions), axis=0), np.ascontiguousarray(actions), terms=True)
    found = set()
    for tips in out["tips"]:
        combo = []
        for k, points in enumerate(candidates):
            d = [np.hypot(*(tips[k] - np.asarray(p))) for p in points]
            if min(d) > WITHIN:
                break
            combo.append(int(np.argmin(d)))
        else:
            found.add(tuple(combo))
    return found


def run_lhireps():
    opt = versatile.LHiREPS(action_dim=env.action_dim, context_dim=env.context_dim, options=10,
                            variant="em", seed=args.seed, init_mean_low=-250, init_mean_high=250,
                            init_std=100)
    best, used, it = -np.inf, 0, 0
    while used + 500 <= args.budget:
        contexts = env.sample_contexts(500, seed=args.seed * 100_000 + it)
        actions, _ = opt.ask(contexts)
        rewards = env.evaluate(contexts, actions)
        best = max(best, rewards.max())
        opt.tell(actions, rewards)
        used, it = used + 500, it + 1
    live = opt.policy.gating_probabilities(MIDDLE)[0] > 1e-3
    means = opt.policy.means(MIDDLE)[0][live]
    return best, solutions(means), used


def run_cma():
    import cma  # noqa: F401  (skipped when missing)

    es = cma.CMAEvolutionStrategy(np.zeros(env.action_dim), 100.0,
                                  {"seed": args.seed, "verbose": -9, "popsize": 50})
    best, used, it = -np.inf, 0, 0
    while used + es.popsize <= args.budget:
        xs = np.asarray(es.ask())
        contexts = env.sample_contexts(len(xs), seed=args.seed * 100_000 + it)
        rewards = env.evaluate(contexts, xs)
        best = max(best, rewards.max())
        es.tell(list(xs), list(-rewards))          # pycma minimises
        used, it = used + len(xs), it + 1
    return best, solutions(es.mean), used


def run_map_elites():
    from ribs.archives import GridArchive
    from ribs.emitters import GaussianEmitter
    from ribs.schedulers import Scheduler

    # Descriptors: the tip at the step-50 via-point (x, y).
    archive = GridArchive(solution_dim=env.action_dim, dims=[20, 20], ranges=[(-1.0, 2.0), (-1.0, 2.0)], seed=args.seed)
    emitters = [GaussianEmitter(archive, sigma=50.0, x0=np.zeros(env.action_dim), batch_size=50, seed=args.seed + e) for e in range(4)]
    scheduler = Scheduler(archive, emitters)
    best, used, it = -np.inf, 0, 0
    while used + 200 <= args.budget:
        xs = scheduler.ask()
        contexts = np.repeat(MIDDLE, len(xs), axis=0)
        out = env.evaluate(contexts, np.ascontiguousarray(xs), terms=True)
        best = max(best, out["reward"].max())
        scheduler.tell(out["reward"], out["tips"][:, 0, :])
        used, it = used + len(xs), it + 1
    elites = archive.data("solution")
    return best, solutions(elites), used


combos = list(itertools.product(*[range(len(c)) for c in candidates]))
print(f"{env!r}; {len(combos)} via-point combinations; budget {args.budget} episodes each\n")
for name, run in [("LHiREPS-EM K=10", run_lhireps), ("CMA-ES", run_cma), ("MAP-Elites", run_map_elites)]:
    try:
        best, found, used = run()
    except ImportError as error:
        print(f"{name:16s} skipped ({error.name} is not installed)")
        continue
    print(f"{name:16s} best reward {best:12.1f}   distinct solutions {len(found)} of {len(combos)}   ({used} episodes)")
