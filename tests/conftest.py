"""Shared fixtures."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import fdd_envs  # noqa: F401

SERIES = "fdd_envs/SeriesPlant-v0"


def play(env: gym.Env, labels=None, seed: int = 0, faults=None):
    """Run one episode with constant labels; return signals (T, S), truth (T, C), rewards, infos."""
    unwrapped = env.unwrapped
    K = unwrapped.schema.decision_interval
    obs, info = env.reset(seed=seed, options=None if faults is None else {"faults": faults})
    labels = np.zeros(len(unwrapped.components), np.int64) if labels is None else np.asarray(labels)
    signals, truth, rewards, infos = [obs[-K:]], [info["modes"]], [], [info]
    while True:
        obs, reward, terminated, truncated, info = env.step(labels)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
        signals.append(obs[-K:])
        truth.append(info["modes"])
    return np.concatenate(signals), np.concatenate(truth), np.array(rewards), infos


@pytest.fixture
def series_env():
    env = gym.make(SERIES)
    yield env
    env.close()
