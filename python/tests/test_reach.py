"""ReachEnv and GaussianTask as batch environments."""

import numpy as np
import pytest

import versatile


@pytest.fixture(scope="module")
def env():
    return versatile.ReachEnv(backend="analytic")


def test_the_default_arm(env):
    assert env.joints == 3
    assert env.action_dim == 15
    assert env.context_dim == 1
    assert env.via_point_steps == [50, 100]


def test_sample_contexts_are_seeded_and_in_range(env):
    a = env.sample_contexts(100, seed=4)
    assert a.shape == (100, 1) and a.dtype == np.float64
    np.testing.assert_array_equal(a, env.sample_contexts(100, seed=4))
    assert not np.array_equal(a, env.sample_contexts(100, seed=5))
    assert a.min() >= -0.5 and a.max() < 0.5


def test_evaluate_is_a_batch_of_rollouts(env):
    rng = np.random.default_rng(0)
    contexts = env.sample_contexts(8, seed=1)
    actions = rng.normal(0, 50, size=(8, env.action_dim))
    rewards = env.evaluate(contexts, actions)
    assert rewards.shape == (8,) and np.all(np.isfinite(rewards))
    np.testing.assert_array_equal(rewards, env.evaluate(contexts, actions))
    out = env.evaluate(contexts, actions, terms=True)
    np.testing.assert_array_equal(out["reward"], rewards)
    assert out["tips"].shape == (8, 2, 2) and out["behaviours"].shape == (8, 4)
    names = [k for k in out if k not in ("reward", "tips", "behaviours")]
    assert names, "the named reward terms"
    np.testing.assert_allclose(sum(out[k] for k in names), rewards, rtol=1e-12, atol=1e-9)
    one = env.rollout(contexts[3], actions[3])
    assert one["reward"] == rewards[3]
    assert one["joints"].shape == (101, 3) and one["tip"].shape == (101, 2)
    for k, step in enumerate(env.via_point_steps):
        np.testing.assert_array_equal(one["tip"][step], out["tips"][3, k])


def test_bad_batches_raise_value_error(env):
    contexts = env.sample_contexts(4, seed=1)
    with pytest.raises(ValueError, match="15 columns"):
        env.evaluate(contexts, np.zeros((4, 14)))
    with pytest.raises(ValueError, match="one context per action"):
        env.evaluate(contexts, np.zeros((3, 15)))
    with pytest.raises(ValueError, match="backend"):
        versatile.ReachEnv(backend="mujoco")
    with pytest.raises(ValueError):
        versatile.ReachEnv(urdf="no/such/arm.urdf")


def test_another_arm_just_works():
    env = versatile.ReachEnv(task=versatile.ROBOTS / "planar_2link.task.toml", backend="analytic")
    assert env.joints == 2 and env.action_dim == 10
    contexts = env.sample_contexts(3, seed=0)
    assert env.evaluate(contexts, np.zeros((3, 10))).shape == (3,)


def test_lhireps_improves_the_reach(env):
    opt = versatile.LHiREPS(action_dim=env.action_dim, context_dim=1, options=3, seed=2,
                            init_mean_low=-250, init_mean_high=250, init_std=100)
    first = None
    for it in range(6):
        contexts = env.sample_contexts(60, seed=it)
        actions, _ = opt.ask(contexts)
        rewards = env.evaluate(contexts, actions)
        first = rewards.mean() if first is None else first
        opt.tell(actions, rewards)
    contexts = env.sample_contexts(60, seed=100)
    actions, _ = opt.ask(contexts)
    assert env.evaluate(contexts, actions).mean() > first


def test_gaussian_task():
    task = versatile.GaussianTask()
    r = task.evaluate(None, np.array([[1.5], [-20.0]]))
    assert r[0] == pytest.approx(task.maximum, rel=1e-3) and r[1] < 1e-6
    with pytest.raises(ValueError, match="1 column"):
        task.evaluate(None, np.zeros((2, 2)))
    with pytest.raises(ValueError):
        versatile.GaussianTask(means=[0.0, 1.0], heights=[1.0])


def test_the_default_arm_is_found_from_any_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = versatile.ReachEnv(backend="analytic")
    assert env.joints == 3
    assert (versatile.ROBOTS / "planar_3link.urdf").read_text().startswith("<?xml")
    with pytest.raises(ValueError, match="working directory"):
        versatile.ReachEnv(urdf="robots/planar_3link.urdf")


def test_batched_rewards_equal_one_episode_at_a_time_on_rapier():
    env = versatile.ReachEnv(backend="rapier")
    rng = np.random.default_rng(1)
    contexts = env.sample_contexts(6, seed=2)
    actions = rng.normal(0, 50, size=(6, env.action_dim))
    rewards = env.evaluate(contexts, actions)
    singles = [env.rollout(contexts[i], actions[i])["reward"] for i in range(6)]
    np.testing.assert_array_equal(rewards, singles)


def plus_on_the_arm(env, learner, behaviours):
    """Five updates of `learner` on the arm, telling the episodes' behaviour descriptors when
    `behaviours`."""
    opt = learner(action_dim=env.action_dim, context_dim=1, options=5, seed=3,
                  init_mean_low=-250, init_mean_high=250, init_std=250)
    for it in range(5):
        contexts = env.sample_contexts(100, seed=it)
        actions, _ = opt.ask(contexts)
        done = env.evaluate(contexts, actions, terms=True)
        # The task's descriptor is the tips at the via-point steps, in rows.
        np.testing.assert_array_equal(done["behaviours"], done["tips"].reshape(len(actions), -1))
        opt.tell(actions, done["reward"], behaviours=done["behaviours"] if behaviours else None)
    return opt


def test_plus_reads_the_behaviours_and_the_other_learners_ignore_them(env):
    told = plus_on_the_arm(env, versatile.LHiREPSPlus, True)
    untold = plus_on_the_arm(env, versatile.LHiREPSPlus, False)
    assert told.policy.to_json() != untold.policy.to_json()
    assert told.settings["lhireps"]["variant"] == "em"
    em = [plus_on_the_arm(env, versatile.LHiREPS, b).policy.to_json() for b in (True, False)]
    assert em[0] == em[1]


def test_bad_behaviours_raise_and_leave_the_learner_unchanged(env):
    opt = versatile.LHiREPSPlus(action_dim=env.action_dim, context_dim=1, options=3, seed=0,
                                init_mean_low=-250, init_mean_high=250, init_std=250)
    before = opt.policy.to_json()
    contexts = env.sample_contexts(30, seed=0)
    actions, _ = opt.ask(contexts)
    done = env.evaluate(contexts, actions, terms=True)
    tips = done["behaviours"]
    assert tips.shape == (30, 2 * len(env.via_point_steps))
    bad = tips.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="descriptor 4"):
        opt.tell(actions, done["reward"], behaviours=bad)
    with pytest.raises(ValueError, match="behaviours"):
        opt.tell(actions, done["reward"], behaviours=tips[:-1])
    with pytest.raises(ValueError, match="behaviours"):
        opt.tell(actions, done["reward"], behaviours=tips[:, 0])
    assert opt.policy.to_json() == before and opt.updates == 0
    opt.tell(actions, done["reward"], behaviours=tips)
    assert opt.updates == 1

