"""The per-component diagnosis reward shared by every env.

For each component ``c`` and each scored sample ``t`` that a decision labels::

    r_c(t) = 1[label_c == m_c(t)]
             - false_alarm * 1[m_c(t) == healthy and label_c != healthy]
             - missed      * 1[m_c(t) != healthy and label_c == healthy]

A decision labels the K samples from the last sample it saw on (see ``FaultEnv``); the step's
per-component reward is the sum of ``r_c(t)`` over those samples divided by K, and the step
reward is the mean over components. Warm-up samples score 0. So a step's reward is at most 1,
and an episode's return is the share of correctly labelled (sample, component) pairs times the
number of steps. ``"unknown"`` counts as a detection that isolates nothing.
"""

from __future__ import annotations

from collections.abc import Mapping

import numba
import numpy as np


def label_reward(
    labels: np.ndarray,
    truth: np.ndarray,
    scored: np.ndarray | None,
    weights: Mapping[str, float],
    interval: int,
) -> np.ndarray:
    """Per-component reward of a batch of decisions.

    Args:
        labels: ``(batch, C)`` labels given.
        truth: ``(batch, n, C)`` true modes of the samples the labels apply to.
        scored: ``(batch, n)`` samples past the warm-up and within the episode; ``None``: all.
        weights: ``{"false_alarm": ..., "missed": ...}`` penalties.
        interval: the decision interval K (the normaliser).

    Returns:
        ``(batch, C)`` rewards.
    """
    given = labels[:, None, :]
    r = (given == truth).astype(np.float64)
    if weights["false_alarm"] or weights["missed"]:  # (0 by default: two passes fewer)
        healthy_truth, healthy_label = truth == 0, given == 0
        r -= weights["false_alarm"] * (healthy_truth & ~healthy_label)
        r -= weights["missed"] * (~healthy_truth & healthy_label)
    if scored is not None:
        r *= scored[:, :, None]
    return r.sum(axis=1) / interval


def healthy_reward(
    labels: np.ndarray, n_scored: np.ndarray | int, weights: Mapping[str, float], interval: int
) -> np.ndarray:
    """:func:`label_reward` of decisions whose samples are all healthy, ``n_scored`` of them
    scored (``(batch, 1)`` or one number). ``O(batch C)``, not ``O(batch n C)``: most steps
    have no fault."""
    r = (labels == 0).astype(np.float64)
    if weights["false_alarm"]:
        r -= weights["false_alarm"] * (labels != 0)
    r *= n_scored / interval
    return r


def held_reward(
    labels: np.ndarray,
    last: np.ndarray,
    modes: np.ndarray,
    rows: np.ndarray,
    first: np.ndarray,
    warmup: int,
    end: int,
    weights: Mapping[str, float],
) -> np.ndarray:
    """:func:`label_reward` of copies ``rows``, whose labels cover the last sample seen
    (truth ``last``, ``(batch, C)``) and the first K - 1 samples of the new window (``modes``,
    ``(batch, K, C)``), the first of them sample ``first``; samples in ``[warmup, end)`` score.

    A compiled loop over the truth where it lies: the numpy form gathered and joined the held
    truth into new arrays at every step.
    """
    return _held(labels, last, modes, rows, first, warmup, end, weights["false_alarm"], weights["missed"])


@numba.njit(cache=True)
def _held(labels, last, modes, rows, first, warmup, end, false_alarm, missed):  # pragma: no cover (compiled)
    n, C = modes.shape[1], labels.shape[1]
    out = np.empty((len(rows), C))
    for i in range(len(rows)):
        b = rows[i]
        lo, hi = max(warmup - first[b], 0), min(end - first[b], n)
        for c in range(C):
            label, agree, healthy = labels[b, c], 0, 0  # counts over the scored samples
            if lo == 0 < hi:
                agree += label == last[b, c]
                healthy += last[b, c] == 0
            for j in range(max(lo, 1), hi):
                agree += label == modes[b, j - 1, c]
                healthy += modes[b, j - 1, c] == 0
            # a faulty label on healthy truth is a false alarm; a healthy one on faulty truth, a miss
            wrong = false_alarm * healthy if label != 0 else missed * (max(hi - lo, 0) - healthy)
            out[i, c] = (agree - wrong) / n
    return out
