"""Learning versatile solutions with policy search, from Python.

The learners (REPS, HiREPS, LHiREPS, LHiREPSPlus) follow the ask/tell convention of pycma, nevergrad and
pyribs — but **higher reward is better** here (pycma and nevergrad minimise)::

    import numpy as np, versatile
    task = versatile.GaussianTask()
    opt = versatile.LHiREPS(action_dim=1, context_dim=0, options=10, variant="em",
                            epsilon=0.5, seed=1, init_mean_low=-10, init_mean_high=10,
                            init_std=0.5)
    for it in range(70):
        actions, options = opt.ask(500)          # (500, 1) float64, (500,) int64
        rewards = task.evaluate(None, actions)   # (500,)
        report = opt.tell(actions, rewards)      # dict: kl, eta, xi, beta, live options, ...

Each ``tell`` learns from the told samples and, by default, the previous ``tell``'s samples as
well (``reuse_previous=True``: the thesis's 500 new + 500 reused samples, as the crate's run
loop does). The Rust core does the work; a batch of episodes on ``ReachEnv`` runs on every
core with the GIL released.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from ._core import GaussianTask, Policy, load

__version__: str = _core.__version__
#: The robots shipped with the package (the repository's robots/): URDFs and task files.
ROBOTS: pathlib.Path = pathlib.Path(__file__).resolve().parent / "robots"
#: The ChaCha8 stream of its --seed that ``versatile eval`` draws its contexts from.
EVAL_CONTEXT_STREAM: int = _core.EVAL_CONTEXT_STREAM

__all__ = [
    "REPS",
    "HiREPS",
    "LHiREPS",
    "LHiREPSPlus",
    "Policy",
    "ReachEnv",
    "GaussianTask",
    "load",
    "ROBOTS",
    "EVAL_CONTEXT_STREAM",
    "__version__",
]

ArrayLike = Union[np.ndarray, Sequence[float], Sequence[Sequence[float]]]


def _matrix(values: ArrayLike, columns: int, what: str) -> np.ndarray:
    """`values` as a C-contiguous float64 N x columns array (a 1-D array is N x 1 when
    columns == 1)."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 1 and columns == 1:
        array = array.reshape(-1, 1)
    if array.ndim != 2:
        raise ValueError(f"{what}: expected a 2-D array (N, {columns}), got shape {array.shape}")
    return np.ascontiguousarray(array)


def _bounds(value: Union[float, ArrayLike], dim: int, what: str) -> list:
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    if array.size == 1:
        array = np.full(dim, float(array[0]))
    if array.size != dim:
        raise ValueError(f"{what}: expected one value or {dim} (one per action dimension), got {array.size}")
    return [float(v) for v in array]


class ReachEnv(_core.ReachEnv):
    """The planar arm reaching via-points (thesis §5.2) as a batch environment.

    ``ReachEnv()`` is the crate's default task on the package's 3-link arm
    (``versatile.ROBOTS / "planar_3link.urdf"``); ``task`` is a task file (TOML/JSON, e.g.
    ``versatile.ROBOTS / "planar_2link.task.toml"``, whose relative ``urdf`` is taken from the
    file's directory), ``urdf`` and ``backend`` (``"rapier"`` or ``"analytic"``) replace its
    values. Relative paths you give are taken from the working directory.
    """

    def __new__(cls, urdf: Optional[Union[str, pathlib.Path]] = None,
                task: Optional[Union[str, pathlib.Path]] = None,
                backend: Optional[str] = None) -> "ReachEnv":
        if urdf is None and task is None:
            urdf = ROBOTS / "planar_3link.urdf"
        return super().__new__(
            cls,
            None if urdf is None else str(urdf),
            None if task is None else str(task),
            backend,
        )


class _AskTell:
    """A learner, its policy and its random stream (see the module's doc)."""

    _label = ""

    def __init__(
        self,
        settings: Dict[str, Any],
        *,
        action_dim: int,
        context_dim: int,
        options: int,
        seed: int,
        init_mean_low: Union[float, ArrayLike],
        init_mean_high: Union[float, ArrayLike],
        init_std: float,
        reuse_previous: bool,
        strict: bool,
        policy: Optional[Policy],
        option_features: Optional[str],
        gating_features: Optional[str],
    ) -> None:
        action_dim, context_dim, options = int(action_dim), int(context_dim), int(options)
        # Negative sizes cannot reach the Rust core's unsigned integers; it checks the rest.
        for name, value in [("action_dim", action_dim), ("context_dim", context_dim),
                            ("options", options), ("seed", int(seed))]:
            if value < 0:
                raise ValueError(f"invalid {name} = {value}: must not be negative")
        self._opt = _core.Optimizer(
            self._label,
            json.dumps(settings),
            options,
            action_dim,
            context_dim,
            int(seed),
            _bounds(init_mean_low, action_dim, "init_mean_low"),
            _bounds(init_mean_high, action_dim, "init_mean_high"),
            float(init_std),
            bool(reuse_previous),
            bool(strict),
            policy,
            option_features,
            gating_features,
        )
        self.action_dim = action_dim
        self.context_dim = context_dim
        self.options = options

    def ask(self, n_or_contexts: Union[int, ArrayLike]) -> Tuple[np.ndarray, np.ndarray]:
        """Draws actions: ``ask(n)`` for a learner without contexts, ``ask(contexts)`` with an
        (N, context_dim) array. Returns (actions (N, action_dim) float64, options (N,) int64)."""
        if isinstance(n_or_contexts, (int, np.integer)):
            n = int(n_or_contexts)
            if n < 0:
                raise ValueError(f"n: {n} is invalid: a number of samples")
            return self._opt.ask(n=n)
        return self._opt.ask(contexts=_matrix(n_or_contexts, self.context_dim, "contexts"))

    def tell(
        self,
        actions: ArrayLike,
        rewards: ArrayLike,
        contexts: Optional[ArrayLike] = None,
        options: Optional[ArrayLike] = None,
        behaviours: Optional[ArrayLike] = None,
    ) -> Dict[str, Any]:
        """Updates the policy from the rewards (higher is better) of ``actions``. Without
        ``contexts`` and ``options`` they are the last ``ask``'s. ``behaviours`` (N, d_b), one
        descriptor per episode (e.g. ``ReachEnv.evaluate(..., terms=True)["behaviours"]``), are
        read by LHiREPSPlus only. Returns the update's report:
        ``kl`` (realised by the sample weights), ``kl_policy``, ``eta`` / ``xi`` (per option),
        ``beta`` (the gating's entropy multiplier, LHiREPS), ``live_options``, ``warnings`` and
        the full ``report`` of the crate."""
        a = _matrix(actions, self.action_dim, "actions")
        r = np.ascontiguousarray(np.asarray(rewards, dtype=np.float64).reshape(-1))
        c = None if contexts is None else _matrix(contexts, self.context_dim, "contexts")
        o = None if options is None else np.ascontiguousarray(np.asarray(options, dtype=np.int64).reshape(-1))
        b = None
        if behaviours is not None:
            b = np.asarray(behaviours, dtype=np.float64)
            if b.ndim != 2:
                raise ValueError(f"behaviours: expected a 2-D array (N, d_b), got shape {b.shape}")
            b = np.ascontiguousarray(b)
        report = json.loads(self._opt.tell(a, r, c, o, b))
        gating = report.get("gating") or {}
        return {
            "kl": report["kl_weights"],
            "kl_policy": report["kl_policy"],
            "eta": [o["eta"] for o in report["options"]],
            "xi": [o["xi"] for o in report["options"]],
            "beta": gating.get("beta"),
            "kappa": report["kappa"],
            "live_options": report["live_options"],
            "option_probabilities": report["option_probabilities"],
            "dead_options": report["dead_options"],
            "warnings": report["warnings"],
            "updates": report["updates"],
            "report": report,
        }

    @property
    def policy(self) -> Policy:
        """The current policy (a copy): means, covariances and gating as numpy arrays."""
        return self._opt.policy

    @property
    def updates(self) -> int:
        """How many updates ``tell`` has made."""
        return self._opt.updates

    @property
    def settings(self) -> Dict[str, Any]:
        """The learner's configuration (the ``algorithm`` of the CLI's run.json)."""
        return json.loads(self._opt.settings)

    @property
    def label(self) -> str:
        """The learner's label, as in the CLI's ``--algo``."""
        return self._opt.label

    def save(self, path: str) -> None:
        """Writes the current policy's JSON (``versatile.load``, ``versatile eval``,
        ``versatile adapt`` read it)."""
        self._opt.policy.save(str(path))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(options={self.options}, action_dim={self.action_dim}, "
            f"context_dim={self.context_dim}, updates={self.updates})"
        )


class REPS(_AskTell):
    """Episodic contextual REPS (thesis §2.2): one Gaussian option, KL bound ``epsilon``."""

    _label = "reps"

    def __init__(
        self,
        action_dim: int,
        context_dim: int = 0,
        epsilon: float = 0.5,
        seed: int = 1,
        init_mean_low: Union[float, ArrayLike] = -1.0,
        init_mean_high: Union[float, ArrayLike] = 1.0,
        init_std: float = 1.0,
        reuse_previous: bool = True,
        strict: bool = False,
        policy: Optional[Policy] = None,
        option_features: Optional[str] = None,
        gating_features: Optional[str] = None,
        **settings: Any,
    ) -> None:
        settings = {"epsilon": float(epsilon), **settings}
        super().__init__(
            settings,
            action_dim=action_dim,
            context_dim=context_dim,
            options=1,
            seed=seed,
            init_mean_low=init_mean_low,
            init_mean_high=init_mean_high,
            init_std=init_std,
            reuse_previous=reuse_previous,
            strict=strict,
            policy=policy,
            option_features=option_features,
            gating_features=gating_features,
        )


class HiREPS(_AskTell):
    """HiREPS (thesis §2.3): K options, one KL bound ``epsilon``."""

    _label = "hireps"

    def __init__(
        self,
        action_dim: int,
        context_dim: int = 0,
        options: int = 10,
        epsilon: float = 0.5,
        seed: int = 1,
        init_mean_low: Union[float, ArrayLike] = -1.0,
        init_mean_high: Union[float, ArrayLike] = 1.0,
        init_std: float = 1.0,
        reuse_previous: bool = True,
        strict: bool = False,
        policy: Optional[Policy] = None,
        option_features: Optional[str] = None,
        gating_features: Optional[str] = None,
        **settings: Any,
    ) -> None:
        settings = {"epsilon": float(epsilon), **settings}
        super().__init__(
            settings,
            action_dim=action_dim,
            context_dim=context_dim,
            options=options,
            seed=seed,
            init_mean_low=init_mean_low,
            init_mean_high=init_mean_high,
            init_std=init_std,
            reuse_previous=reuse_previous,
            strict=strict,
            policy=policy,
            option_features=option_features,
            gating_features=gating_features,
        )


class LHiREPS(_AskTell):
    """LHiREPS (thesis §4): per-option steps under the responsibility-entropy bound, option
    reward estimation and a softmax gating under a KL and an entropy bound. ``variant`` is
    ``"em"`` or ``"non-em"``; ``epsilon`` bounds both the option and the gating steps unless
    ``option_epsilon`` / ``gating_epsilon`` are given. Further settings (``kappa``, ``alpha``,
    ``non_em_iterations`` …) are the fields of the crate's ``LHiRepsConfig``."""

    def __init__(
        self,
        action_dim: int,
        context_dim: int = 0,
        options: int = 10,
        variant: str = "em",
        epsilon: float = 0.5,
        seed: int = 1,
        init_mean_low: Union[float, ArrayLike] = -1.0,
        init_mean_high: Union[float, ArrayLike] = 1.0,
        init_std: float = 1.0,
        reuse_previous: bool = True,
        strict: bool = False,
        policy: Optional[Policy] = None,
        option_features: Optional[str] = None,
        gating_features: Optional[str] = None,
        **settings: Any,
    ) -> None:
        labels = {"em": "lhireps-em", "non-em": "lhireps"}
        if variant not in labels:
            raise ValueError(f"variant: {variant!r} is invalid: expected 'em' or 'non-em'")
        self._label = labels[variant]
        settings = {
            "option_epsilon": float(settings.pop("option_epsilon", epsilon)),
            "gating_epsilon": float(settings.pop("gating_epsilon", epsilon)),
            **settings,
        }
        super().__init__(
            settings,
            action_dim=action_dim,
            context_dim=context_dim,
            options=options,
            seed=seed,
            init_mean_low=init_mean_low,
            init_mean_high=init_mean_high,
            init_std=init_std,
            reuse_previous=reuse_previous,
            strict=strict,
            policy=policy,
            option_features=option_features,
            gating_features=gating_features,
        )


class LHiREPSPlus(_AskTell):
    """LHiREPS-plus (beyond the thesis; the repository's docs/lhireps-plus.md): the LHiREPS
    update (``variant`` ``"em"`` by default, or ``"non-em"``) followed by a birth–death step that
    re-initialises options sitting on a mode another option holds, and, on rewards that are
    costs (every reward ≤ 0), options whose mean cost stays far above the best option's.
    ``epsilon`` (or ``option_epsilon`` / ``gating_epsilon``) bounds its LHiREPS step, ``lhireps``
    (a dict) sets further LHiREPS settings (``kappa``, ``alpha`` …); other settings
    (``redundancy_threshold``, ``behaviour_radius``, ``dominated_ratio`` …) are the fields of the
    crate's ``LHiRepsPlusConfig``. Pass each episode's behaviour descriptor to
    ``tell(..., behaviours=...)`` to judge redundancy by what the options do (as the crate's run
    loop does on the reaching task with the tips at the via-point steps)."""

    _label = "lhireps-plus"

    def __init__(
        self,
        action_dim: int,
        context_dim: int = 0,
        options: int = 10,
        variant: str = "em",
        epsilon: float = 0.5,
        seed: int = 1,
        init_mean_low: Union[float, ArrayLike] = -1.0,
        init_mean_high: Union[float, ArrayLike] = 1.0,
        init_std: float = 1.0,
        reuse_previous: bool = True,
        strict: bool = False,
        policy: Optional[Policy] = None,
        option_features: Optional[str] = None,
        gating_features: Optional[str] = None,
        lhireps: Optional[Dict[str, Any]] = None,
        **settings: Any,
    ) -> None:
        if variant not in ("em", "non-em"):
            raise ValueError(f"variant: {variant!r} is invalid: expected 'em' or 'non-em'")
        if lhireps is not None and not isinstance(lhireps, dict):
            raise ValueError(f"lhireps: {lhireps!r} is invalid: expected a dict of LHiREPS settings")
        inner = {
            "variant": variant,
            "option_epsilon": float(settings.pop("option_epsilon", epsilon)),
            "gating_epsilon": float(settings.pop("gating_epsilon", epsilon)),
            **(lhireps or {}),
        }
        settings = {"lhireps": inner, **settings}
        super().__init__(
            settings,
            action_dim=action_dim,
            context_dim=context_dim,
            options=options,
            seed=seed,
            init_mean_low=init_mean_low,
            init_mean_high=init_mean_high,
            init_std=init_std,
            reuse_previous=reuse_previous,
            strict=strict,
            policy=policy,
            option_features=option_features,
            gating_features=gating_features,
        )
