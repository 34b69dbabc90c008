"""Simulated episodes as arrays, for training and calibrating diagnosers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.base import EnvMaker
from fdd_envs import schema_of
from fdd_envs.core.episode import EpisodeRecorder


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


def _collect_single(env, seed: int, scenario: Any) -> Episodes:
    schema = schema_of(env)
    check_signal_window(env.observation_space, schema)
    record = EpisodeRecorder(schema)
    obs, info = env.reset(seed=int(seed), options={"faults": scenario})
    record.add(obs, info)
    labels = np.zeros(len(schema.components), np.int64)
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(labels)
        record.add(obs, info, terminated, truncated)
    return Episodes(record.signals, record.truth, record.length, [tuple(info["scenario"])])


def _collect_vector(vec, seeds: Sequence[int], scenarios: list[Any]) -> Episodes:
    schema = schema_of(vec)
    check_signal_window(vec.single_observation_space, schema)
    n = len(seeds)
    record = EpisodeRecorder(schema, n)
    obs, info = vec.reset(seed=[int(s) for s in seeds], options={"faults": scenarios})
    recorded = list(info["scenario"])
    record.add_batch(obs, info)
    labels = np.zeros((n, len(schema.components)), np.int64)
    for _ in range(schema.episode_length // schema.decision_interval):
        obs, _, terminated, truncated, info = vec.step(labels)
        record.add_batch(obs, info, terminated, truncated)
    return Episodes(record.signals, record.truth, record.length, recorded)
