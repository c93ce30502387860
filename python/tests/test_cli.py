"""Python and the command line agree: the same seed and settings give the same policy and the
same metrics, and a policy trained in Python is evaluated by `versatile eval`."""

import csv
import json
import pathlib
import subprocess

import numpy as np
import pytest

import versatile


# The repository root: the CLI's default URDF path (robots/planar_3link.urdf) is relative to it,
# so the tests pass wherever pytest is started from.
ROOT = pathlib.Path(__file__).resolve().parents[2]


def run_cli(cli, *args):
    done = subprocess.run([cli, *args], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.parametrize("algo, make", [
    ("lhireps-em", lambda c, s, lo, hi: versatile.LHiREPS(action_dim=1, options=5, variant="em", seed=s, init_mean_low=lo, init_mean_high=hi, init_std=c)),
    ("lhireps", lambda c, s, lo, hi: versatile.LHiREPS(action_dim=1, options=5, variant="non-em", seed=s, init_mean_low=lo, init_mean_high=hi, init_std=c)),
    ("hireps", lambda c, s, lo, hi: versatile.HiREPS(action_dim=1, options=5, seed=s, init_mean_low=lo, init_mean_high=hi, init_std=c)),
    ("lhireps-plus", lambda c, s, lo, hi: versatile.LHiREPSPlus(action_dim=1, options=5, seed=s, init_mean_low=lo, init_mean_high=hi, init_std=c)),
])
def test_python_and_the_cli_give_the_same_run(cli, tmp_path, algo, make):
    out = tmp_path / "run"
    iterations, samples, seed = 6, 80, 3
    run_cli(cli, "gaussian", "--algo", algo, "--options", "5", "--trials", "1",
            "--iterations", str(iterations), "--samples", str(samples), "--seed", str(seed),
            "--out", str(out), "--quiet")
    task_config = json.loads((out / "run.json").read_text())["task_config"]
    lo, hi = task_config["initial_mean_range"]
    opt = make(task_config["initial_std"], seed, lo, hi)
    task = versatile.GaussianTask()
    mean_rewards = []
    for _ in range(iterations):
        actions, _ = opt.ask(samples)
        rewards = task.evaluate(None, actions)
        mean_rewards.append(rewards.mean())
        opt.tell(actions, rewards)
    cli_policy = json.loads((out / "policies.json").read_text())[0]
    assert json.loads(opt.policy.to_json()) == cli_policy
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == list(range(iterations))
    # metrics.csv reports rewards divided by the task's maximum.
    np.testing.assert_allclose([float(r["mean_reward"]) for r in rows],
                               np.array(mean_rewards) / task.maximum, rtol=1e-12)
    final = json.loads((out / "summary.json").read_text())
    assert final  # the CLI's summary exists beside the policy it describes


def test_a_policy_trained_in_python_is_evaluated_by_the_cli(cli, tmp_path):
    env = versatile.ReachEnv(backend="analytic")
    opt = versatile.LHiREPS(action_dim=env.action_dim, context_dim=1, options=3, seed=5,
                            init_mean_low=-250, init_mean_high=250, init_std=100)
    for it in range(3):
        contexts = env.sample_contexts(40, seed=it)
        actions, _ = opt.ask(contexts)
        opt.tell(actions, env.evaluate(contexts, actions))
    policy_file = tmp_path / "policy.json"
    opt.save(str(policy_file))
    record = tmp_path / "eval.json"
    episodes = 4
    run_cli(cli, "eval", "--policy", str(policy_file), "--backend", "analytic",
            "--episodes", str(episodes), "--seed", "9", "--json", str(record))
    report = json.loads(record.read_text())
    options = report["options"]
    assert len(options) == 3
    # The CLI draws its M contexts from its own stream of --seed: the same draws in Python.
    contexts = env.sample_contexts(episodes, seed=9, stream=versatile.EVAL_CONTEXT_STREAM)
    means = opt.policy.means(contexts)
    probabilities = opt.policy.gating_probabilities(contexts).mean(axis=0)
    for o, option in enumerate(options):
        rewards = env.evaluate(contexts, np.ascontiguousarray(means[:, o, :]))
        assert option["mean_reward"] == pytest.approx(rewards.mean(), rel=1e-12)
        assert option["gating_probability"] == pytest.approx(probabilities[o], rel=1e-12)


def test_a_cli_policy_is_loaded_in_python(cli, tmp_path):
    out = tmp_path / "run"
    run_cli(cli, "gaussian", "--algo", "lhireps-em", "--options", "4", "--trials", "2",
            "--iterations", "3", "--samples", "40", "--out", str(out), "--quiet")
    second = versatile.load(str(out), trial=1)
    assert json.loads(second.to_json()) == json.loads((out / "policies.json").read_text())[1]
    with pytest.raises(ValueError, match="trial 2"):
        versatile.load(str(out / "policies.json"), trial=2)
