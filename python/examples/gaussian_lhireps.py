"""LHiREPS (EM) on the Gaussian Task of thesis §5.1: ten options, 70 iterations of 500 samples.

    python python/examples/gaussian_lhireps.py
"""

import numpy as np

import versatile

task = versatile.GaussianTask()
opt = versatile.LHiREPS(action_dim=1, context_dim=0, options=10, variant="em", epsilon=0.5,
                        seed=1, init_mean_low=-10, init_mean_high=10, init_std=0.5)
for it in range(70):
    actions, options = opt.ask(500)             # (500, 1) float64, (500,) int64
    rewards = task.evaluate(None, actions)      # (500,): higher is better
    report = opt.tell(actions, rewards)
    if it % 10 == 9:
        print(f"iteration {it + 1:2d}: best option {task.best_option_reward(opt.policy):.3f}, "
              f"diversity {task.diversity(opt.policy):.3f}, live options {report['live_options']}, "
              f"KL {report['kl_policy']:.3f}")

policy = opt.policy
order = np.argsort(policy.biases[:, 0])
print("option means:", np.round(policy.biases[order, 0], 2))
print("option stds: ", np.round(np.sqrt(policy.covariances[order, 0, 0]), 3))
print("gating:      ", np.round(policy.gating_probabilities()[order], 3))
