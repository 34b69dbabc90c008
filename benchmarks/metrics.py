"""The benchmark's scores, per episode and component, from truth and label traces.

Per component ``c``: truth ``m[t]`` (0 = healthy), label ``p[t]``, fault window
``W = {t : m[t] != 0}`` starting at ``t_on``.

- detection delay: ``min{t in W : p[t] != 0} - t_on``; ``None`` (ND) if there is none;
- isolation delay: ``min{t in W : p[t] == m[t]} - t_on``; ``None`` if there is none;
- diagnostic accuracy: the share of ``t in W`` with ``p[t] == m[t]``, in %;
- false positive: a component with no fault in the episode labelled non-healthy at any
  sample from the warm-up on;
- false alarms: samples from the warm-up on, before the component's first fault (or all, if
  it has none), labelled non-healthy; their rate is per such healthy sample, and an *alarm* is
  each start of a run of them. The samples after a fault ends are left out: how fast a
  diagnoser clears is not a false alarm.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ComponentScore:
    """Scores of one component in one episode."""

    faulty: bool
    onset: int | None
    detection_delay: int | None
    isolation_delay: int | None
    accuracy: float | None  # % of the fault window labelled with the true mode
    false_positive: bool
    healthy_samples: int  # scored healthy samples before any fault
    false_alarm_samples: int
    alarms: int
    first_alarm: int | None  # first false-alarm sample


def score_component(truth: np.ndarray, labels: np.ndarray, warmup: int) -> ComponentScore:
    """Score one component's label trace against its truth (both 1-D, same length)."""
    truth, labels = np.asarray(truth), np.asarray(labels)
    if truth.shape != labels.shape or truth.ndim != 1:
        raise ValueError(f"truth and labels must be 1-D traces of one length, got {truth.shape} and {labels.shape}")
    if not 0 <= warmup <= len(truth):
        raise ValueError(f"warmup must be in [0, {len(truth)}], got {warmup}")
    window = np.flatnonzero(truth != 0)
    faulty = len(window) > 0
    onset = int(window[0]) if faulty else None
    detection = isolation = accuracy = None
    if faulty:
        flagged = window[labels[window] != 0]
        right = labels[window] == truth[window]
        detection = int(flagged[0]) - onset if len(flagged) else None
        isolation = int(window[right][0]) - onset if right.any() else None
        accuracy = 100.0 * float(right.mean())
    stop = onset if faulty else len(truth)
    region = labels[warmup:stop] != 0 if stop > warmup else np.zeros(0, bool)
    starts = np.flatnonzero(region & ~np.r_[False, region[:-1]])
    return ComponentScore(
        faulty=faulty,
        onset=onset,
        detection_delay=detection,
        isolation_delay=isolation,
        accuracy=accuracy,
        false_positive=not faulty and bool((labels[warmup:] != 0).any()),
        healthy_samples=len(region),
        false_alarm_samples=int(region.sum()),
        alarms=len(starts),
        first_alarm=int(starts[0]) + warmup if len(starts) else None,
    )


def score_episode(truth: np.ndarray, labels: np.ndarray, warmup: int) -> list[ComponentScore]:
    """Score every component; ``truth`` and ``labels`` are ``(T, C)``."""
    truth, labels = np.asarray(truth), np.asarray(labels)
    if truth.shape != labels.shape or truth.ndim != 2:
        raise ValueError(f"truth and labels must both be (T, C), got {truth.shape} and {labels.shape}")
    return [score_component(truth[:, c], labels[:, c], warmup) for c in range(truth.shape[1])]


def false_alarm_rate(scores: Sequence[ComponentScore]) -> float | None:
    """False-alarm samples per scored healthy sample, pooled; ``None`` with no healthy samples."""
    healthy = sum(s.healthy_samples for s in scores)
    return sum(s.false_alarm_samples for s in scores) / healthy if healthy else None


def arl0(episodes: Sequence[Sequence[ComponentScore]], warmup: int) -> float:
    """Mean run length to a false alarm (any component) over fault-free episodes.

    Runs end at the first alarm or are cut at the episode end (censored); the estimate is the
    scored samples watched divided by the alarms seen (the maximum-likelihood estimate for a
    constant alarm rate), ``inf`` if there were none.
    """
    watched, alarms = 0, 0
    for episode in episodes:
        if any(s.faulty for s in episode):
            raise ValueError("arl0 takes fault-free episodes only")
        firsts = [s.first_alarm for s in episode if s.first_alarm is not None]
        if firsts:
            watched += min(firsts) - warmup + 1
            alarms += 1
        else:
            watched += episode[0].healthy_samples
    return watched / alarms if alarms else float("inf")


def squared_delay(delay: int | None, duration: int) -> float:
    """The dissertation's figure-5.7 term: detection delay squared, a missed fault counted as its duration."""
    return float(duration if delay is None else delay) ** 2


def mean_squared_errors(runs: Iterable[tuple[int | None, float, int]]) -> tuple[float, float]:
    """The dissertation's figs 5.7 and 5.8 over runs ``(detection delay or None = ND, accuracy %, fault duration)``:
    the mean squared detection delay (ND counted as the duration) and the mean squared
    diagnostic error ``(100 - accuracy)^2``."""
    terms = [(squared_delay(delay, duration), (100.0 - accuracy) ** 2) for delay, accuracy, duration in runs]
    if not terms:
        raise ValueError("mean_squared_errors needs at least one run")
    delay2, error2 = np.mean(terms, axis=0)
    return float(delay2), float(error2)
