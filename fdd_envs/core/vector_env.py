"""``FaultVectorEnv``: many copies of a sampled-plant env stepped in one numpy batch.

Copy ``i`` reset with seed ``s`` is the single env reset with seed ``s + i`` (the seeding
convention of Gymnasium's ``SyncVectorEnv``), sample for sample, episode after episode.
Autoreset follows Gymnasium's ``NEXT_STEP`` mode: the step after a copy's episode ends resets
that copy, ignores its action and returns reward 0.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from fdd_envs.core.config import check_int
from fdd_envs.core.env import PlantEnvSetup, check_labels, check_reset_options
from fdd_envs.core.faults import FaultSpec
from fdd_envs.core.simulation import StepResult


def copy_generators(seed: int | Sequence[int | None] | None, n: int) -> list[np.random.Generator]:
    """One generator per copy: copy ``i`` of seed ``s`` gets ``s + i`` (SyncVectorEnv's rule)."""

    def is_int(value: Any) -> bool:
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))

    if seed is None or is_int(seed):
        seeds = [None if seed is None else int(seed) + i for i in range(n)]
    elif isinstance(seed, (str, bytes)) or not isinstance(seed, Iterable):
        raise ValueError(f"seed must be an int, None or {n} of them (one per copy), got {seed!r}")
    else:
        seeds = list(seed)
        if len(seeds) != n or not all(s is None or is_int(s) for s in seeds):
            raise ValueError(f"seed must be an int, None or {n} of them (one per copy), got {seeds!r}")
    try:
        return [seeding.np_random(None if s is None else int(s))[0] for s in seeds]
    except gym.error.Error as exc:  # a negative seed
        raise ValueError(f"seed: {exc}") from None


def per_copy_faults(faults: Any, n: int) -> list[Any]:
    """``faults`` of a vector reset, per copy: one scenario for every copy, or one scenario (or
    ``None``: that copy draws) per copy. Iterables are read once, here: a generator would feed
    copy 0 alone, and a numpy array has no truth value."""
    if faults is None:
        return [None] * n
    if isinstance(faults, (str, bytes, Mapping, FaultSpec)) or not isinstance(faults, Iterable):
        return [faults] * n  # refused, with its message, where it is resolved
    items = list(faults)

    def scenario(f: Any) -> bool:
        return isinstance(f, Iterable) and not isinstance(f, (str, bytes, Mapping, FaultSpec))

    if items and all(f is None or scenario(f) for f in items):
        if len(items) != n:
            raise ValueError(f"faults per copy: need {n} scenarios, got {len(items)}")
        return [None if f is None else list(f) for f in items]
    return [items] * n


class FaultVectorEnv(PlantEnvSetup, VectorEnv):
    """Base of the sampled-plant vector envs."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **config: Any):
        self.num_envs = check_int("num_envs", num_envs, 1)
        self.single_observation_space, self.single_action_space = self._setup(render_mode, config, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._all = np.arange(self.num_envs)
        self._rngs: list[np.random.Generator] = []
        self._done = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every copy.

        Args:
            seed: an int ``s`` (copy ``i`` gets ``s + i``), one seed per copy, or ``None``.
            options: ``{"faults": scenario}`` for every copy, or ``{"faults": [scenario, ...]}``
                with one scenario per copy (``None`` in it: that copy draws its own). For this
                reset only: an autoreset takes the env's ``faults`` config or draws, as a reset
                without options would.
        """
        self._rngs = copy_generators(seed, self.num_envs)
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        faults = per_copy_faults(check_reset_options(options).get("faults"), self.num_envs)
        modes, in_effect = self._sim.start(self._rngs, faults)
        self._done[:] = False
        infos = self._infos(modes, in_effect)
        if self._sim.units is not None:
            infos["params"] = np.array([dict(p) for p in self._sim.unit_params], dtype=object)
        return self._sim.observation(), infos

    def step(self, actions: Any):
        if not self._rngs:
            raise RuntimeError("call reset() before step()")
        labels = check_labels(actions, self.schema, self.num_envs)
        restart = self._all[self._done]  # NEXT_STEP autoreset: they show their first window
        if len(restart):
            self._sim.restart(restart, [self._rngs[i] for i in restart], [None] * len(restart))
        r: StepResult = self._sim.step(labels, restart if len(restart) else None)
        self._done = r.terminated | r.truncated
        infos = self._infos(r.modes, r.in_effect)
        infos["labelled"], infos["reward_components"] = r.labelled, r.reward_components
        if self._sim.units is not None and len(restart):  # the new units of the copies that restarted
            params = np.full(self.num_envs, None, dtype=object)
            params[restart] = [dict(self._sim.unit_params[i]) for i in restart]
            infos["params"], infos["_params"] = params, np.isin(self._all, restart)
        rewards = r.reward_components.mean(axis=1)
        return self._sim.observation(), rewards, r.terminated, r.truncated, infos

    def _infos(self, modes: np.ndarray, in_effect: np.ndarray) -> dict[str, Any]:
        sim = self._sim
        scenarios = sim.scenario_array.copy()  # one array copy, not a loop over the copies
        active = np.empty(self.num_envs, dtype=object)
        active.fill(())
        on = in_effect.any(axis=1)
        # Copies with every fault of their scenario on (the usual one fault) take the scenario
        # itself; only the others are looped over.
        whole = on & (in_effect == (sim.table.mode[:, : in_effect.shape[1]] > 0)).all(axis=1)
        active[whole] = scenarios[whole]
        for k in np.flatnonzero(on & ~whole):
            scenario: tuple[FaultSpec, ...] = scenarios[k]
            active[k] = tuple(s for s, on_k in zip(scenario, in_effect[k], strict=False) if on_k)
        return {
            "t": sim.t - self.schema.decision_interval,
            "modes": modes,
            "scenario": scenarios,
            "active_faults": active,
        }
