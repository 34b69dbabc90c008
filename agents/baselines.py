"""Trivial baselines every result is reported beside."""

from __future__ import annotations

import numpy as np

from agents.base import BaseDiagnoser


class AlwaysHealthy(BaseDiagnoser):
    """Labels every component healthy at every step: the floor of detection, zero false alarms."""

    name = "always-healthy"

    def predict(self, obs: np.ndarray) -> np.ndarray:
        self.last_labels = np.zeros(self.n_components, dtype=np.int64)
        return self.last_labels

    def explain(self) -> str:
        return "always healthy"


class RandomDiagnoser(BaseDiagnoser):
    """Labels each component with a mode drawn uniformly at every step (chance level).

    Args:
        seed: seed of its generator; re-seeded by every ``reset`` as ``seed + episode``.
        p_healthy: probability of the healthy label; the faults share the rest.
    """

    name = "random"

    def __init__(self, seed: int = 0, p_healthy: float | None = None):
        super().__init__(seed=seed, p_healthy=p_healthy)
        self.check_int_params({"seed": 0})
        self.check_float_params({"p_healthy": (0, 1)}, optional=("p_healthy",))
        if p_healthy is not None and not 0.0 <= p_healthy <= 1.0:
            raise ValueError(f"p_healthy must be in [0, 1], got {p_healthy!r}")
        self._episode = 0
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        super().reset()
        self._rng = np.random.default_rng([self.params["seed"], self._episode])
        self._episode += 1

    def predict(self, obs: np.ndarray) -> np.ndarray:
        labels = []
        for component in self._schema().components:
            n = len(component.modes)
            p = self.params["p_healthy"]
            probs = None if p is None else np.r_[p, np.full(n - 1, (1 - p) / (n - 1))]
            labels.append(self._rng.choice(n, p=probs))
        self.last_labels = np.array(labels, dtype=np.int64)
        return self.last_labels
