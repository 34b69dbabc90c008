"""An episode's signals and truth sample by sample, rebuilt from the windows and infos it shows.

Every player of an env (the benchmark's runner, a diagnoser's training rollouts, the tests)
needs the per-sample record, and the env gives it piecewise: each observation ends with the K
samples simulated since the last one, which start at ``info["t"]``, with their truth in
``info["modes"]``. :class:`EpisodeRecorder` keeps each such block once, in order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fdd_envs.core.schema import PlantSchema


class EpisodeRecorder:
    """Signals ``(copies, T, S)`` (NaN where not seen), truth ``(copies, T, C)`` and ``length``
    ``(copies,)`` of the first episode of each copy, filled by :meth:`add` (a single env) or
    :meth:`add_batch` (a vector env) after the reset and after every step.

    A block is kept when it is the next one (``info["t"]`` equals the samples kept so far: a
    view shown again is not), but not after a step that truncated without terminating: that
    window is simulated past the episode's end. A terminating step's window is kept (the plant
    ran up to its failure in it). An observation that is not a window of the signals (an image)
    keeps the truth and leaves the signals NaN.
    """

    def __init__(self, schema: PlantSchema, copies: int = 1):
        T, S, C = schema.episode_length, len(schema.signals), len(schema.components)
        self.K, self.S = schema.decision_interval, S
        self.signals = np.full((copies, T, S), np.nan)
        self.truth = np.zeros((copies, T, C), np.int64)
        self.length = np.zeros(copies, np.int64)
        self.running = np.ones(copies, bool)  # still in its first episode (a vector env autoresets)

    def add(self, obs: Any, info: dict[str, Any], terminated: bool = False, truncated: bool = False) -> None:
        """After a single env's reset or step: keep its newest block if it is the next one."""
        start, K = int(info["t"]), self.K
        if start != self.length[0] or (truncated and not terminated):
            return
        obs = np.asarray(obs)
        if obs.ndim == 2 and obs.shape[1] == self.S:
            self.signals[0, start : start + K] = obs[-K:]
        self.truth[0, start : start + K] = info["modes"]
        self.length[0] = start + K

    def add_batch(self, obs: Any, infos: dict[str, Any], terminated: Any = False, truncated: Any = False) -> None:
        """After a vector env's reset or step: the same, per copy still in its first episode."""
        start, K = np.asarray(infos["t"]), self.K
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        keep = self.running & (start == self.length) & (terminated | ~truncated)
        obs = np.asarray(obs)
        window = obs.ndim == 3 and obs.shape[2] == self.S
        for i in np.flatnonzero(keep):
            t = start[i]
            if window:
                self.signals[i, t : t + K] = obs[i, -K:]
            self.truth[i, t : t + K] = infos["modes"][i]
        self.length[keep] += K
        self.running &= ~(terminated | truncated)
