"""SB3 ``VecEnv``s that encode every copy's observation window in one call.

:class:`FaultVecEnvAdapter` runs over the project's numpy-batched ``FaultVectorEnv``;
:class:`EncodedVecEnv` over any SB3 vec env of raw windows (a ``DummyVecEnv``, whose copies
end apart: AMB-v0's touchdowns).

SB3's ``DummyVecEnv`` steps one Python env per copy; a ``FaultVectorEnv`` steps every copy in
one numpy batch (about 8x faster at 8 copies on SeriesPlant, measured in the README). The
adapter encodes each copy's observation window for the policy and maps DQN's system-state
actions to labels.

Autoreset: SB3 expects a finished copy to return its next episode's first observation at
once (the last one in ``info["terminal_observation"]``); ``FaultVectorEnv`` restarts a
finished copy at the next step (Gymnasium's ``NEXT_STEP`` mode). When every copy ends at the
same step (fixed-length episodes of a plant that never fails, e.g. SeriesPlant) the adapter
takes that next step at once; copies ending apart are refused (use ``vec_env="dummy"``).
Copy ``i`` seeded ``s + i`` gives the episodes of the single env seeded ``s + i``, so the
adapter and a ``DummyVecEnv`` of single envs see the same data.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper


class FaultVecEnvAdapter(VecEnv):
    """``FaultVectorEnv`` -> SB3 ``VecEnv``.

    Args:
        vec: the batched env (``gym.make_vec(id, vectorization_mode="vector_entry_point")``), or
            several stepped side by side as one (their copies in order: e.g. the nominal plant and
            units of a spread).
        encode: one copy's observation window -> the policy's flat observation (with a
            ``batch`` method, ``(n, W, S) -> (n, D)``, every copy in one call).
        observation_space: the space of ``encode``'s output.
        action_table: ``(n_actions, C)`` labels of each Discrete action (DQN); ``None``: labels.
    """

    def __init__(
        self,
        vec: gym.vector.VectorEnv | Sequence[gym.vector.VectorEnv],
        encode: Callable[[np.ndarray], np.ndarray],
        observation_space: spaces.Space,
        action_table: np.ndarray | None = None,
    ):
        self.vecs = [vec] if isinstance(vec, gym.vector.VectorEnv) else list(vec)
        self.vec, self.encode, self.table = self.vecs[0], encode, action_table
        self._splits = np.cumsum([v.num_envs for v in self.vecs])[:-1]
        actions = self.vec.single_action_space if action_table is None else spaces.Discrete(len(action_table))
        self._actions: np.ndarray | None = None
        super().__init__(int(sum(v.num_envs for v in self.vecs)), observation_space, actions)

    def _reset_all(self, seeds: list | None) -> np.ndarray:
        parts = np.split(np.arange(self.num_envs), self._splits)
        obs = [
            v.reset(seed=None if seeds is None else [seeds[i] for i in p])[0]
            for v, p in zip(self.vecs, parts, strict=True)
        ]
        return np.concatenate(obs)

    def _step_all(self, labels: np.ndarray) -> tuple[np.ndarray, ...]:
        steps = [v.step(a) for v, a in zip(self.vecs, np.split(labels, self._splits), strict=True)]
        return tuple(np.concatenate([s[k] for s in steps]) for k in range(4))

    def _encoded(self, obs: np.ndarray) -> np.ndarray:
        batch = getattr(self.encode, "batch", None)  # an encoder of every copy at once
        return batch(obs) if batch is not None else np.stack([self.encode(o) for o in obs])

    def _start(self) -> None:
        """Every copy starts an episode: an encoder that keeps state per copy starts afresh."""
        start = getattr(self.encode, "start", None)
        if start is not None:
            start(self.num_envs)

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs = self._reset_all(seeds)
        self._reset_seeds()
        self._start()
        return self._encoded(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        labels = self._actions if self.table is None else self.table[self._actions.astype(np.int64)]
        obs, rewards, terminated, truncated = self._step_all(labels)
        encoded = self._encoded(obs)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            if not done.all():
                raise ValueError(
                    "env copies ended at different steps (a plant failed, e.g. an AMB touchdown): the batched "
                    "adapter needs episodes of one length; use --agent-param vec_env=dummy, or an env setting "
                    "that runs on (AMB: --env-param terminate_on_touchdown=false)"
                )
            for i, info in enumerate(infos):
                info["terminal_observation"] = encoded[i]
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            obs, *_ = self._step_all(labels)  # NEXT_STEP autoreset: every copy starts its next episode
            self._start()
            encoded = self._encoded(obs)
        return encoded, rewards.astype(np.float32), done, infos

    def close(self) -> None:
        for v in self.vecs:
            v.close()

    def _indices(self, indices: Any) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.vec, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError(f"FaultVecEnvAdapter cannot set {attr_name!r} on single copies")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        raise AttributeError(f"FaultVecEnvAdapter has no per-copy method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]


class EncodedVecEnv(VecEnvWrapper):
    """An SB3 vec env of raw observation windows -> the policy's observations, every copy (and
    every finished copy's ``terminal_observation``) in one ``encode.batch`` call per step.

    An observation wrapper on each copy of a ``DummyVecEnv`` encodes one window per call, and
    the residual models' numpy calls cost nearly as much for one window as for all of them.

    Args:
        venv: the vec env of raw windows ``(W, S)``.
        encode: with ``batch``, ``(n, W, S) -> (n, D)`` (and ``batch(windows, copies=...)`` for some
            copies), ``start(n)`` and ``restart(copy)`` (a :class:`~agents.rl.sb3.WindowEncoder`).
        observation_space: the space of ``encode``'s output.
    """

    def __init__(self, venv: VecEnv, encode: Any, observation_space: spaces.Space):
        super().__init__(venv, observation_space=observation_space)
        self.encode = encode

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self.encode.start(self.num_envs)
        return self.encode.batch(obs)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        ended = [i for i, info in enumerate(infos) if "terminal_observation" in info]
        if ended:
            # A finished copy's last window ends its episode's stream; its obs starts the next.
            last = self.encode.batch(np.stack([infos[i]["terminal_observation"] for i in ended]), copies=ended)
            for i, o in zip(ended, last, strict=True):
                infos[i]["terminal_observation"] = o
                self.encode.restart(i)
        return self.encode.batch(obs), rewards, dones, infos
