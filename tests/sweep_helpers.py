"""Helpers for the sweep tests: a tiny sweep's arguments and a diagnoser that fails on some episodes."""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from agents import BaseDiagnoser
from benchmarks.store import SweepStore

TINY = [
    "--seeds",
    "2",
    "--env-param",
    "episode_length=200",
    "--env-param",
    "fault_onset=80",
    "--env-param",
    "fault_duration=100",
]


class FailsOnHighInput(BaseDiagnoser):
    """Always healthy, but raises when the input goes above ``limit`` (so on some seeds, not others)."""

    def __init__(self, limit: float = 0.8):
        super().__init__(limit=limit)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        if obs[-1, 0] > self.params["limit"]:
            raise RuntimeError(f"input {obs[-1, 0]:.2f} too high")
        return np.zeros(self.n_components, np.int64)


def results(folder) -> dict[str, tuple[str, str]]:
    """Task id -> (status, result JSON without timings)."""
    with SweepStore(folder) as store:
        return {
            r["id"]: (
                r["status"],
                json.dumps({k: v for k, v in r["result"].items() if "seconds" not in k}, sort_keys=True),
            )
            for r in store.rows()
        }


class FailsToFit(BaseDiagnoser):
    """Its training raises: every task that needs it is recorded as failed."""

    def train(self, make, budget) -> None:
        raise RuntimeError("no data")


class Misbehaves(BaseDiagnoser):
    """Always healthy, but on an episode whose input starts above 0.5 (the second of the tiny
    sweep's seeds, in both its scenarios) it ``how``: exits, kills its process, hangs, or raises
    a BaseException that is no Exception."""

    def __init__(self, how: str = "exit"):
        super().__init__(how=how)
        self._first = True

    def reset(self) -> None:
        super().reset()
        self._first = True

    def predict(self, obs: np.ndarray) -> np.ndarray:
        if self._first and obs[-1, 0] > 0.5:
            how = self.params["how"]
            if how == "exit":
                sys.exit(4)
            if how == "die":
                os._exit(3)
            if how == "hang":
                time.sleep(3600)
            if how == "interrupt":
                raise KeyboardInterrupt
            raise BaseExceptionGroup("several", [SystemExit(1), GeneratorExit()])
        self._first = False
        return np.zeros(self.n_components, np.int64)
