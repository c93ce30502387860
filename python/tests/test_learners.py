"""The ask/tell learners: shapes, dtypes, errors, determinism, save/load."""

import json

import numpy as np
import pytest

import versatile


def gaussian_run(opt, task, iterations, samples):
    for _ in range(iterations):
        actions, _ = opt.ask(samples)
        opt.tell(actions, task.evaluate(None, actions))
    return opt


def test_version_is_the_crates():
    assert versatile.__version__.count(".") == 2


@pytest.mark.parametrize(
    "make",
    [
        lambda: versatile.REPS(action_dim=3, seed=2),
        lambda: versatile.HiREPS(action_dim=3, options=4, seed=2),
        lambda: versatile.LHiREPS(action_dim=3, options=4, variant="em", seed=2),
        lambda: versatile.LHiREPS(action_dim=3, options=4, variant="non-em", seed=2),
        lambda: versatile.LHiREPSPlus(action_dim=3, options=4, seed=2),
    ],
)
def test_ask_and_tell_shapes_and_dtypes(make):
    opt = make()
    actions, options = opt.ask(50)
    assert actions.shape == (50, 3) and actions.dtype == np.float64
    assert options.shape == (50,) and options.dtype == np.int64
    assert options.min() >= 0 and options.max() < opt.options
    rewards = -np.sum((actions - 0.3) ** 2, axis=1)
    report = opt.tell(actions, rewards)
    for key in ("kl", "kl_policy", "eta", "xi", "beta", "live_options", "warnings"):
        assert key in report
    assert len(report["eta"]) == opt.options
    assert 0 < report["live_options"] <= opt.options
    assert opt.updates == 1
    p = opt.policy
    assert p.biases.shape == (opt.options, 3)
    assert p.covariances.shape == (opt.options, 3, 3)
    assert p.gating_probabilities().shape == (opt.options,)
    assert abs(p.gating_probabilities().sum() - 1) < 1e-12
    assert np.all(np.isfinite(p.covariances))


def test_lhireps_finds_the_gaussian_tasks_best_mode():
    task = versatile.GaussianTask()
    opt = versatile.LHiREPS(action_dim=1, options=10, variant="em", seed=1,
                            init_mean_low=-10, init_mean_high=10, init_std=0.5)
    gaussian_run(opt, task, 25, 200)
    assert task.best_option_reward(opt.policy) > 0.95
    assert task.diversity(opt.policy) > task.diversity(versatile.REPS(action_dim=1).policy)


def test_the_same_seed_gives_the_same_bits_and_another_seed_does_not():
    task = versatile.GaussianTask()

    def run(seed):
        opt = versatile.LHiREPS(action_dim=1, options=5, seed=seed, init_mean_low=-10, init_mean_high=10)
        return gaussian_run(opt, task, 4, 60).policy.to_json()

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_contexts_go_in_rows_and_are_required():
    opt = versatile.LHiREPS(action_dim=2, context_dim=1, options=3, seed=0)
    contexts = np.linspace(-1, 1, 40).reshape(-1, 1)
    actions, options = opt.ask(contexts)
    assert actions.shape == (40, 2)
    rewards = -np.sum((actions - contexts) ** 2, axis=1)
    opt.tell(actions, rewards)
    assert opt.policy.means(contexts).shape == (40, 3, 2)
    assert opt.policy.gating_probabilities(contexts).shape == (40, 3)
    with pytest.raises(ValueError, match="contexts"):
        opt.ask(5)
    with pytest.raises(ValueError, match="columns"):
        opt.ask(np.zeros((4, 2)))


def test_telling_other_actions_needs_their_options():
    opt = versatile.HiREPS(action_dim=1, options=2, seed=0)
    actions, options = opt.ask(30)
    # The caller's own actions (e.g. clipped ones) with the options that drew them.
    clipped = np.clip(actions, -0.5, 0.5)
    opt.tell(clipped, -clipped[:, 0] ** 2)
    fresh = np.zeros((30, 1))
    with pytest.raises(ValueError, match="options"):
        opt.tell(fresh, np.zeros(30))
    opt.tell(fresh + np.linspace(0, 1, 30).reshape(-1, 1), np.linspace(0, 1, 30), options=np.zeros(30, dtype=np.int64))
    assert opt.updates == 2


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: versatile.LHiREPS(action_dim=1, options=0), "options"),
        (lambda: versatile.HiREPS(action_dim=1, options=-2), "options"),
        (lambda: versatile.LHiREPS(action_dim=1, variant="fast"), "variant"),
        (lambda: versatile.LHiREPS(action_dim=1, epsilon=-1), "epsilon"),
        (lambda: versatile.REPS(action_dim=1, epsilon=float("nan")), "epsilon"),
        (lambda: versatile.LHiREPS(action_dim=1, not_a_setting=3), "not_a_setting"),
        (lambda: versatile.REPS(action_dim=2, init_mean_low=[0, 0, 0]), "init_mean_low"),
        (lambda: versatile.REPS(action_dim=1, init_mean_low=1, init_mean_high=0), "low < high"),
        (lambda: versatile.REPS(action_dim=1, init_std=0), "init_std"),
        (lambda: versatile.REPS(action_dim=0), "action_dim"),
        (lambda: versatile.LHiREPSPlus(action_dim=1, variant="fast"), "variant"),
        (lambda: versatile.LHiREPSPlus(action_dim=1, dominated_ratio=0.5), "dominated_ratio"),
        (lambda: versatile.LHiREPSPlus(action_dim=1, lhireps={"kappa_typo": 1}), "kappa_typo"),
        (lambda: versatile.LHiREPSPlus(action_dim=1, lhireps="em"), "lhireps"),
        (lambda: versatile.LHiREPSPlus(action_dim=1, epsilon=0), "epsilon"),
    ],
)
def test_bad_settings_raise_value_error_naming_them(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_bad_rewards_raise_and_leave_the_learner_unchanged():
    opt = versatile.LHiREPS(action_dim=1, options=3, seed=0)
    before = opt.policy.to_json()
    actions, _ = opt.ask(20)
    rewards = -actions[:, 0] ** 2
    bad = rewards.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="reward 3"):
        opt.tell(actions, bad)
    with pytest.raises(ValueError, match="rewards"):
        opt.tell(actions, rewards[:-1])
    with pytest.raises(ValueError, match="action size"):
        opt.tell(np.zeros((20, 2)), rewards)
    assert opt.policy.to_json() == before and opt.updates == 0
    opt.tell(actions, rewards)
    assert opt.updates == 1


def test_save_and_load_round_trip(tmp_path):
    task = versatile.GaussianTask()
    opt = gaussian_run(versatile.LHiREPS(action_dim=1, options=4, seed=3, init_mean_low=-10, init_mean_high=10), task, 3, 50)
    path = tmp_path / "policy.json"
    opt.save(str(path))
    loaded = versatile.load(str(path))
    assert loaded.to_json() == opt.policy.to_json()
    np.testing.assert_array_equal(loaded.covariances, opt.policy.covariances)
    # A learner continues from a loaded policy.
    again = versatile.LHiREPS(action_dim=1, options=4, seed=3, policy=loaded)
    assert again.policy.to_json() == loaded.to_json()
    with pytest.raises(ValueError, match="starting policy"):
        versatile.LHiREPS(action_dim=1, options=5, policy=loaded)
    with pytest.raises(OSError):
        versatile.load(str(tmp_path / "missing.json"))
    (tmp_path / "bad.json").write_text(json.dumps({"options": 3}))
    with pytest.raises(ValueError, match="not a policy"):
        versatile.load(str(tmp_path / "bad.json"))


def test_without_reuse_each_update_sees_only_its_batch():
    task = versatile.GaussianTask()

    def run(reuse):
        opt = versatile.LHiREPS(action_dim=1, options=3, seed=4, reuse_previous=reuse, init_mean_low=-10, init_mean_high=10)
        return gaussian_run(opt, task, 2, 40).policy.to_json()

    assert run(True) != run(False)


def test_plus_settings_lay_over_the_defaults_field_by_field():
    opt = versatile.LHiREPSPlus(action_dim=1, options=3, epsilon=0.4, lhireps={"kappa": 0.3},
                                dominated_ratio=None, behaviour_radius=2.5)
    s = opt.settings
    assert opt.label == "lhireps-plus"
    assert s["lhireps"]["kappa"] == 0.3 and s["lhireps"]["variant"] == "em"
    assert s["lhireps"]["option_epsilon"] == 0.4 and s["lhireps"]["gating_epsilon"] == 0.4
    # The LHiREPS settings not given keep the crate's defaults.
    default = versatile.LHiREPSPlus(action_dim=1, options=3).settings
    for field in ("kappa_retries", "non_em_iterations", "fit"):
        assert s["lhireps"][field] == default["lhireps"][field]
    assert s["lhireps"]["kappa_retries"] == 20
    assert s["dominated_ratio"] is None and s["behaviour_radius"] == 2.5
    assert default["dominated_ratio"] == 5.0 and default["dominated_updates"] == 10
