"""Simulated episodes as arrays, for training and calibrating diagnosers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.base import EnvMaker
from fdd_envs import schema_of


@dataclass
class Episodes:
    """Recorded episodes: measured signals and the truth, sample by sample."""

    signals: np.ndarray  # (n, T, S) float64; NaN after a plant failure
    modes: np.ndarray  # (n, T, C) int; the true mode of every component
    length: np.ndarray  # (n,) samples recorded (T unless the plant failed)
    scenarios: list[tuple]  # the resolved FaultSpecs of each episode

    def __len__(self) -> int:
        return len(self.length)


def collect(make: EnvMaker, seeds: Sequence[int], scenarios: Sequence[Any] | None = None) -> Episodes:
    """Play one episode per seed (labels all healthy; they do not act on the plant).

    Args:
        make: the env maker.
        seeds: one reset seed per episode.
        scenarios: per episode a fault list (``[]`` fault-free) or ``None`` (the env draws one);
            ``None`` for all drawn.
    """
    scenarios = [None] * len(seeds) if scenarios is None else list(scenarios)
    if len(scenarios) != len(seeds):
        raise ValueError(f"need one scenario per seed, got {len(scenarios)} for {len(seeds)} seeds")
    vec = make.vector(len(seeds))
    if vec is not None:
        try:
            return _collect_vector(vec, seeds, scenarios)
        finally:
            vec.close()
    parts = []
    for seed, scenario in zip(seeds, scenarios, strict=True):
        env = make()
        try:
            parts.append(_collect_single(env, seed, scenario))
        finally:
            env.close()
    return Episodes(
        signals=np.stack([p.signals[0] for p in parts]),
        modes=np.stack([p.modes[0] for p in parts]),
        length=np.concatenate([p.length for p in parts]),
        scenarios=[p.scenarios[0] for p in parts],
    )


def check_signal_window(space, schema) -> None:
    """Refuse an env whose observations are not a window of its signals (e.g. camera images)."""
    shape = getattr(space, "shape", None)
    if shape is None or len(shape) != 2 or shape[1] != len(schema.signals):
        raise ValueError(
            f"{schema.name} observations have shape {shape}, not (window, {len(schema.signals)} signals): "
            "this diagnoser needs signal observations"
        )


def _allocate(schema, n: int) -> tuple[np.ndarray, np.ndarray]:
    T, S, C = schema.episode_length, len(schema.signals), len(schema.components)
    return np.full((n, T, S), np.nan), np.zeros((n, T, C), np.int64)


def _collect_single(env, seed: int, scenario: Any) -> Episodes:
    schema = schema_of(env)
    check_signal_window(env.observation_space, schema)
    K = schema.decision_interval
    signals, modes = _allocate(schema, 1)
    obs, info = env.reset(seed=int(seed), options={"faults": scenario})
    length = 0
    labels = np.zeros(len(schema.components), np.int64)
    while True:
        t = int(info["t"])
        if t == length:
            signals[0, t : t + K], modes[0, t : t + K] = obs[-K:], info["modes"]
            length = t + K
        obs, _, terminated, truncated, info = env.step(labels)
        if truncated or terminated:
            if terminated and int(info["t"]) == length:
                signals[0, length : length + K], modes[0, length : length + K] = obs[-K:], info["modes"]
                length += K
            break
    return Episodes(signals, modes, np.array([length]), [tuple(info["scenario"])])


def _collect_vector(vec, seeds: Sequence[int], scenarios: list[Any]) -> Episodes:
    schema = schema_of(vec)
    check_signal_window(vec.single_observation_space, schema)
    n, K, T = len(seeds), schema.decision_interval, schema.episode_length
    signals, modes = _allocate(schema, n)
    obs, info = vec.reset(seed=[int(s) for s in seeds], options={"faults": scenarios})
    recorded = list(info["scenario"])
    alive = np.ones(n, bool)
    length = np.zeros(n, np.int64)
    labels = np.zeros((n, len(schema.components)), np.int64)
    for _ in range(T // K):
        t = info["t"]
        new = alive & (t == length)
        for i in np.flatnonzero(new):
            signals[i, t[i] : t[i] + K], modes[i, t[i] : t[i] + K] = obs[i, -K:], info["modes"][i]
        length[new] += K
        obs, _, terminated, truncated, info = vec.step(labels)
        for i in np.flatnonzero(alive & terminated):
            signals[i, length[i] : length[i] + K], modes[i, length[i] : length[i] + K] = obs[i, -K:], info["modes"][i]
            length[i] += K
        alive &= ~(terminated | truncated)
    return Episodes(signals, modes, length, recorded)
