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
        self.last_labels = self._labels(self._rng.random(self.n_components))
        return self.last_labels

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        """All decisions of an episode at once, ``(T // K, C)``: those of ``reset()`` and
        ``predict()`` on each window (one uniform number per component and decision, drawn from
        the same stream in the same order)."""
        self.reset()
        n = len(signals) // self._schema().decision_interval
        labels = self._labels(self._rng.random((n, self.n_components)))
        self.last_labels = labels[-1] if n else np.zeros(self.n_components, np.int64)
        return labels

    def _labels(self, u: np.ndarray) -> np.ndarray:
        """The labels ``(..., C)`` that uniform numbers ``u (..., C)`` in [0, 1) draw: each
        component's modes by their cumulative probabilities."""
        p, out = self.params["p_healthy"], np.empty(u.shape, np.int64)
        for c, component in enumerate(self._schema().components):
            n = len(component.modes)
            probs = np.full(n, 1 / n) if p is None else np.r_[p, np.full(n - 1, (1 - p) / (n - 1))]
            out[..., c] = np.minimum(np.searchsorted(np.cumsum(probs), u[..., c], side="right"), n - 1)
        return out
