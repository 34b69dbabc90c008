"""The oracle bound: the shortest detection delay a false-alarm rate allows.

For a residual of i.i.d. Gaussian noise and a known mean shift the matched CUSUM is optimal
(Lorden, Moustakides); its delay at average run length ``gamma`` follows from Siegmund's
approximation (``agents.cusum.stats``). A vector shift ``d`` in noise of covariance ``Sigma`` is the
scalar case with ``theta = sqrt(d^T Sigma^-1 d)`` (the log-likelihood ratio's increments have
mean ``theta^2 / 2`` and variance ``theta^2``). For a transient signature ``d_k`` (a plant's
response to a fault) the bound is the first ``n`` with ``sum_{k<=n} 0.5 d_k^T Sigma^-1 d_k >= log gamma``;
that is the asymptotic rule, which overestimates at finite gamma, so :func:`transient_run_length`
corrects it as Siegmund does a constant shift.

Delays here are *run lengths*: samples seen from the onset up to and including the alarm, so a
detection delay ``D`` of ``benchmarks.metrics`` (0 at the onset sample) is ``D + 1`` samples.

The oracle knows the plant, the fault and its onset's signature: the signature of a scenario is
the difference of the noise-free faulty run and its fault-free twin (the same seed gives the same
excitation), and the noise is the env's white measurement noise, ``Sigma = diag(sigma_s^2)``.
Knowing the true input makes it a bound, not an achievable rate.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common.rollout import collect
from agents.cusum.stats import cusum_threshold, siegmund_arl
from benchmarks.metrics import false_alarm_rate
from fdd_envs import FaultSpec, schema_of
from fdd_envs.core.noise import signal_sigmas


def _check_gamma(gamma: float) -> float:
    if not gamma > 1:
        raise ValueError(f"gamma (the in-control average run length) must be > 1, got {gamma!r}")
    return float(gamma)


def held_to(scores: Sequence[Any]) -> tuple[float, bool]:
    """The ARL0 a diagnoser's oracle is held to, from its healthy episodes' component scores:
    1 / its false-alarm rate, or (no false alarm seen) the samples it watched, an upper bound.
    Returns the ARL0 and whether it is exact."""
    rate = false_alarm_rate(list(scores))
    if rate:
        return max(1.0 / rate, 1.0 + 1e-9), True
    return max(float(sum(s.healthy_samples for s in scores)), 2.0), False


def shift_run_length(theta: float, gamma: float) -> float:
    """Mean samples to alarm of the matched CUSUM for a shift of ``theta`` noise sigmas at ARL0 ``gamma``."""
    gamma = _check_gamma(gamma)
    if not theta > 0:
        raise ValueError(f"theta (shift / sigma) must be > 0, got {theta!r}")
    k = theta / 2
    # A shift so large that even h = 0 keeps ARL0 above gamma: alarm at the first sample or so.
    h = 0.0 if siegmund_arl(0.0, k, 0.0) >= gamma else cusum_threshold(k, gamma)
    return max(1.0, siegmund_arl(theta, k, h))


def vector_run_length(d: np.ndarray, sigma: np.ndarray, gamma: float) -> float:
    """:func:`shift_run_length` for a constant vector shift ``d`` in noise of covariance ``sigma`` (m, m)."""
    d = np.asarray(d, dtype=np.float64)
    theta = float(np.sqrt(d @ np.linalg.solve(np.asarray(sigma, dtype=np.float64), d)))
    return shift_run_length(theta, gamma)


def information_run_length(info: np.ndarray, gamma: float) -> int | None:
    """First ``n`` with the cumulative information ``info[n-1] >= log gamma`` (the rule for a
    transient signature); ``None`` if it never gets there within the fault."""
    gamma = _check_gamma(gamma)
    hit = np.flatnonzero(np.asarray(info) >= np.log(gamma))
    return int(hit[0]) + 1 if len(hit) else None


def transient_run_length(info: np.ndarray, gamma: float) -> float | None:
    """The oracle's run length for a signature with cumulative information ``info`` (from the onset).

    :func:`information_run_length` is the asymptotic ``log(gamma) / I`` in disguise and overestimates
    at finite gamma (for theta = 1, gamma = 200: 10.6 samples against the matched CUSUM's 7.3), so
    it would not bound a good detector. The bound is the matched CUSUM's run length for the mean
    information per sample up to that point, ``theta^2 = 2 info[n-1] / n``: exact (Siegmund) for a
    constant shift, the same finite-gamma correction for a changing one.
    """
    n = information_run_length(info, gamma)
    if n is None:
        return None
    return min(float(n), shift_run_length(float(np.sqrt(2.0 * info[n - 1] / n)), gamma))


def signature_information(
    env_id: str, env_kwargs: dict[str, Any], scenario: Sequence[FaultSpec], seed: int
) -> tuple[np.ndarray, int]:
    """Cumulative information ``sum_k 0.5 d_k^T Sigma^-1 d_k`` over the fault window of ``scenario``.

    Returns the curve (one value per sample from the first onset to the end of the last fault)
    and the first onset. The noise is that of ``env_kwargs`` (its ``snr_db``); the runs are noise-free.
    """
    noisy = gym.make(env_id, disable_env_checker=True, **env_kwargs)
    schema = schema_of(noisy)
    sigmas = signal_sigmas(schema.signals, noisy.unwrapped.config.get("snr_db"))
    noisy.close()
    if not scenario:
        raise ValueError("signature_information needs a scenario with at least one fault")
    # Both runs side by side in few long blocks: the labels do not act on the plant.
    T = schema.episode_length
    block = max(k for k in range(1, min(T, 1000) + 1) if T % k == 0)
    quiet = _EvaluationEnvs(env_id, {**env_kwargs, "snr_db": None, "decision_interval": block, "window": None})
    runs = collect(quiet, [seed, seed], [[], list(scenario)])
    resolved = runs.scenarios[1]
    onset, end = min(s.onset for s in resolved), max(s.end for s in resolved)
    n = min(int(runs.length.min()), end)  # a run may stop early when the plant fails
    d = (runs.signals[1, :n] - runs.signals[0, :n])[onset:]
    seen = sigmas > 0  # noise-free signals: the oracle would see any change at once
    if not seen.all() and np.any(np.abs(d[:, ~seen]) > 0):
        return np.full(len(d), np.inf), onset
    step = 0.5 * np.sum((d[:, seen] / sigmas[seen]) ** 2, axis=1)
    return np.cumsum(step), onset


class _EvaluationEnvs:
    """Envs for :func:`~agents.common.rollout.collect` that are not a diagnoser's training envs (an
    :class:`~agents.EnvMaker` refuses the held-out seeds the oracle runs at)."""

    def __init__(self, env_id: str, kwargs: dict[str, Any]):
        self.env_id, self.kwargs = env_id, kwargs

    def __call__(self) -> gym.Env:
        return gym.make(self.env_id, disable_env_checker=True, **self.kwargs)

    def vector(self, n: int) -> gym.vector.VectorEnv | None:
        if gym.spec(self.env_id).vector_entry_point is None:
            return None
        return gym.make_vec(self.env_id, num_envs=n, vectorization_mode="vector_entry_point", **self.kwargs)
