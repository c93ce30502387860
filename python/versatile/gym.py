"""Gymnasium wrappers: one step is one whole episode (an episodic, contextual bandit).

``ReachEpisodeEnv`` observes the context (the start pose's offset), takes a DMP weight vector
as its action, runs the whole episode in Rust and ends: every ``step`` returns
``terminated=True``. Needs ``pip install gymnasium``.
"""

from __future__ import annotations

import json
from typing import Any, Dict, Optional, Tuple

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as error:  # pragma: no cover - exercised only without gymnasium
    raise ImportError(
        "versatile.gym needs gymnasium: pip install gymnasium (or versatile[gym])"
    ) from error

from . import ReachEnv


class ReachEpisodeEnv(gymnasium.Env):
    """The reaching task as a Gymnasium environment of one-step episodes.

    ``info`` of ``step`` holds the named reward terms and ``tips`` (the tip at each via-point
    step, via-point steps × 2), e.g. for quality-diversity descriptors.
    """

    metadata: Dict[str, Any] = {"render_modes": []}

    def __init__(self, urdf: Optional[str] = None, task: Optional[str] = None, backend: Optional[str] = None) -> None:
        super().__init__()
        self.env = ReachEnv(urdf=urdf, task=task, backend=backend)
        self.action_space = spaces.Box(-np.inf, np.inf, shape=(self.env.action_dim,), dtype=np.float64)
        config = json.loads(self.env.config)
        low, high = config["context_range"]
        self.observation_space = spaces.Box(low, high, shape=(self.env.context_dim,), dtype=np.float64)
        self._context: Optional[np.ndarray] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None) -> Tuple[np.ndarray, Dict[str, Any]]:
        super().reset(seed=seed)
        draw = int(self.np_random.integers(0, 2**63 - 1))
        self._context = self.env.sample_contexts(1, draw)[0]
        return self._context.copy(), {}

    def step(self, action: np.ndarray) -> Tuple[np.ndarray, float, bool, bool, Dict[str, Any]]:
        if self._context is None:
            raise RuntimeError("call reset() before step()")
        a = np.ascontiguousarray(np.asarray(action, dtype=np.float64).reshape(1, -1))
        out = self.env.evaluate(self._context.reshape(1, -1), a, terms=True)
        info = {k: v[0] for k, v in out.items() if k != "reward"}
        observation = self._context.copy()
        self._context = None
        return observation, float(out["reward"][0]), True, False, info
