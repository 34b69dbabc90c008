"""Play a diagnoser on an env: one episode, or a set of scenarios over seeds."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from agents import Budget, EnvMaker, make_diagnoser
from agents.presets import preset
from benchmarks.metrics import ComponentScore, score_episode
from fdd_envs import FaultSpec, PlantSchema, schema_of
from fdd_envs.core.env import check_labels
from fdd_envs.core.episode import EpisodeRecorder
from fdd_envs.core.schema import check_same_plant


@dataclass
class EpisodeRecord:
    """One played episode: what was measured, the truth, and the labels, sample by sample."""

    seed: int
    scenario: tuple[FaultSpec, ...]
    signals: np.ndarray  # (T, S); NaN past a plant failure
    truth: np.ndarray  # (T, C)
    labels: np.ndarray  # (T, C) per sample, as the decisions were held
    length: int  # samples simulated (T unless the plant failed)
    diagnose_seconds: float  # wall time spent in the diagnoser
    env_seconds: float  # wall time spent in the env
    scores: list[ComponentScore] = field(default_factory=list)


class DiagnoserError(RuntimeError):
    """The diagnoser raised or gave an action outside the env's action space."""


def run_episode(
    env: gym.Env, diagnoser: Any, faults: Sequence[FaultSpec] | None, seed: int, batch: bool | None = None
) -> EpisodeRecord:
    """Play one episode; ``faults=None`` lets the env draw the scenario.

    ``batch`` (default: when the diagnoser has ``predict_episode``) plays the env first and
    then asks for all decisions at once; a diagnosis does not act on the plant, and
    ``predict_episode`` promises the labels of step-by-step ``predict``, so the scores are the
    same, only faster.
    """
    schema = schema_of(env)
    fitted = getattr(diagnoser, "schema", None)
    if isinstance(fitted, PlantSchema):
        check_same_plant(fitted, schema, f"diagnoser {type(diagnoser).__name__}")
    batch = hasattr(diagnoser, "predict_episode") if batch is None else batch
    t_env = time.perf_counter()
    obs, info = env.reset(seed=seed, options={"faults": None if faults is None else list(faults)})
    scenario = tuple(info["scenario"])
    record = EpisodeRecorder(schema)
    record.add(obs, info)
    play = _play_then_predict if batch else _play_step_by_step
    labels, diagnose = play(env, diagnoser, schema, obs, record)
    length = int(record.length[0])
    truth = record.truth[0]
    episode = EpisodeRecord(
        seed=seed,
        scenario=scenario,
        signals=record.signals[0],
        truth=truth,
        labels=labels,
        length=length,
        diagnose_seconds=diagnose,
        env_seconds=time.perf_counter() - t_env - diagnose,
    )
    episode.scores = score_episode(truth[:length], labels[:length], min(schema.warmup, length))
    return episode


def _play_step_by_step(
    env: gym.Env, diagnoser: Any, schema: PlantSchema, obs: Any, record: EpisodeRecorder
) -> tuple[np.ndarray, float]:
    """The diagnoser labels each window as the env shows it; returns the labels per sample and
    the seconds spent in the diagnoser."""
    name = type(diagnoser).__name__
    labels = np.zeros((schema.episode_length, len(schema.components)), np.int64)
    try:
        diagnoser.reset()
    except Exception as exc:
        raise DiagnoserError(f"{name}.reset() failed: {exc!r}") from exc
    diagnose = 0.0
    terminated = truncated = False
    while not (terminated or truncated):
        t0 = time.perf_counter()
        try:
            action = diagnoser.predict(obs)
        except Exception as exc:
            raise DiagnoserError(f"{name}.predict() failed after sample {record.length[0] - 1}: {exc!r}") from exc
        diagnose += time.perf_counter() - t0
        action = _checked(action, schema, name)
        obs, _, terminated, truncated, info = env.step(action)  # its errors are the env's
        start, stop = info["labelled"]
        labels[start:stop] = action
        record.add(obs, info, terminated, truncated)
    return labels, diagnose


def _play_then_predict(
    env: gym.Env, diagnoser: Any, schema: PlantSchema, obs: Any, record: EpisodeRecorder
) -> tuple[np.ndarray, float]:
    """The env plays to its end (labels do not act on the plant), then ``predict_episode`` gives
    every decision at once, each held over the samples its step labelled."""
    name = type(diagnoser).__name__
    C = len(schema.components)
    healthy = np.zeros(C, np.int64)
    labelled: list[tuple[int, int]] = []
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(healthy)  # its errors are the env's
        start, stop = info["labelled"]
        labelled.append((int(start), int(stop)))
        record.add(obs, info, terminated, truncated)
    t0 = time.perf_counter()
    try:
        decisions = np.asarray(diagnoser.predict_episode(record.signals[0, : record.length[0]]))
    except Exception as exc:
        raise DiagnoserError(f"{name}.predict_episode() failed: {exc!r}") from exc
    diagnose = time.perf_counter() - t0
    if decisions.ndim != 2 or len(decisions) < len(labelled):
        raise DiagnoserError(f"{name}.predict_episode() gave shape {decisions.shape}, need ({len(labelled)}, {C})")
    try:
        decisions = check_labels(decisions[: len(labelled)], schema, len(labelled))
    except ValueError as exc:
        raise DiagnoserError(f"{name} gave an invalid action: {exc}") from exc
    labels = np.zeros((schema.episode_length, C), np.int64)
    for (start, stop), decision in zip(labelled, decisions, strict=True):
        labels[start:stop] = decision
    return labels, diagnose


def _checked(action: Any, schema: PlantSchema, name: str) -> np.ndarray:
    try:
        return check_labels(action, schema)
    except ValueError as exc:
        raise DiagnoserError(f"{name} gave an invalid action: {exc}") from exc


@dataclass
class Trained:
    """A diagnoser ready to run, with what training cost."""

    name: str
    diagnoser: Any
    train_seconds: float


def train(
    agent: str | Any, env_id: str, env_kwargs: dict[str, Any], budget: Budget | None = None, params: dict | None = None
) -> Trained:
    """Make (by name, from its preset for the plant under ``params``) or take a diagnoser and fit it on the env."""
    if isinstance(agent, str):
        probe = gym.make(env_id, disable_env_checker=True, **env_kwargs)
        plant = schema_of(probe).name
        probe.close()
        diagnoser = make_diagnoser(agent, **(preset(agent, plant) | (params or {})))
    else:
        diagnoser = agent
    name = agent if isinstance(agent, str) else type(agent).__name__
    t0 = time.perf_counter()
    try:
        diagnoser.fit(EnvMaker(env_id, **env_kwargs), budget)
    except (ValueError, MemoryError):
        raise
    except Exception as exc:
        raise DiagnoserError(f"{name}.fit() failed: {exc!r}") from exc
    return Trained(name, diagnoser, time.perf_counter() - t0)


def evaluate(
    env_id: str,
    diagnoser: Any,
    scenarios: Sequence[Sequence[FaultSpec]],
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    progress: Callable[[], None] | None = None,
) -> list[list[EpisodeRecord]]:
    """Every scenario at every seed: ``records[scenario][seed]``."""
    env = gym.make(env_id, disable_env_checker=True, **(env_kwargs or {}))
    try:
        out = []
        for scenario in scenarios:
            row = []
            for seed in seeds:
                row.append(run_episode(env, diagnoser, scenario, int(seed)))
                if progress is not None:
                    progress()
            out.append(row)
        return out
    finally:
        env.close()
