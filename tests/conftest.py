"""Shared fixtures."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import fdd_envs  # noqa: F401
from fdd_envs.core.episode import EpisodeRecorder

SERIES = "fdd_envs/SeriesPlant-v0"


def play(env: gym.Env, labels=None, seed: int = 0, faults=None):
    """Run one episode with constant labels; return signals (T, S), truth (T, C), rewards, infos
    (T: the samples the episode ran, up to a failure)."""
    unwrapped = env.unwrapped
    obs, info = env.reset(seed=seed, options=None if faults is None else {"faults": faults})
    labels = np.zeros(len(unwrapped.components), np.int64) if labels is None else np.asarray(labels)
    record = EpisodeRecorder(unwrapped.schema)
    record.add(obs, info)
    rewards, infos = [], [info]
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(labels)
        rewards.append(reward)
        infos.append(info)
        record.add(obs, info, terminated, truncated)
    n = record.length[0]
    return record.signals[0, :n], record.truth[0, :n], np.array(rewards), infos


@pytest.fixture
def series_env():
    env = gym.make(SERIES)
    yield env
    env.close()


#: Checker warnings every env gives by design: unbounded signal spaces, image-like window shapes.
KNOWN_WARNINGS = ("infinity", "unconventional shape")


def check_env_contract(env: gym.Env, sb3: bool = True) -> None:
    """Gymnasium's checker (its render checks too, with a render mode) and SB3's on ``env``
    (unwrapped); no warning but the known ones."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env)
        if sb3:
            sb3_check_env(env)
    assert [str(w.message) for w in caught if not any(k in str(w.message) for k in KNOWN_WARNINGS)] == []
