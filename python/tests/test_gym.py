"""The Gymnasium wrapper: one step is one whole episode."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from versatile.gym import ReachEpisodeEnv  # noqa: E402


def test_one_step_is_one_episode():
    env = ReachEpisodeEnv(backend="analytic")
    observation, info = env.reset(seed=3)
    assert env.observation_space.contains(observation)
    assert env.action_space.shape == (15,)
    action = np.zeros(15)
    again, reward, terminated, truncated, info = env.step(action)
    assert terminated and not truncated
    np.testing.assert_array_equal(again, observation)
    assert np.isfinite(reward)
    assert info["tips"].shape == (2, 2)
    # The same episode evaluated directly.
    assert reward == env.env.evaluate(observation.reshape(1, -1), action.reshape(1, -1))[0]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(action)
    # Seeded resets repeat.
    assert np.array_equal(env.reset(seed=3)[0], ReachEpisodeEnv(backend="analytic").reset(seed=3)[0])
