"""Training scenarios that span what a plant can do, for diagnosers that learn from examples.

Drawn from a plant's schema alone (its modes' default sizes and ranges), with the training
seeds: fault sizes from half to three times the default deviation from no fault, in both
directions wherever the mode's range allows; onsets anywhere after the warm-up; abrupt,
incipient and intermittent profiles. Healthy runs can be other units of the plant
(``params_spread``) at other noise levels. Nothing here knows the held-out suite.
"""

from __future__ import annotations

import math

import numpy as np

from fdd_envs import FaultSpec, PlantSchema
from fdd_envs.core.faults import PROFILES

SIZE_RANGE = (0.5, 3.0)  # times the mode's default deviation from neutral, log-uniform


def fault_size(rng: np.random.Generator, schema: PlantSchema, component: str, mode: str) -> float:
    """A magnitude of ``component.mode``: a multiple of its default deviation, of either sign
    where the mode's range allows the mirrored value, clipped to the range."""
    m = schema.component(component).fault(mode)
    scale = math.exp(rng.uniform(*np.log(SIZE_RANGE)))
    step = scale * (m.default - m.neutral)
    if m.low <= m.neutral - step <= m.high and rng.random() < 0.5:
        step = -step
    return float(min(max(m.neutral + step, m.low), m.high))


def fault(rng: np.random.Generator, schema: PlantSchema, component: str, mode: str, shortest: int) -> FaultSpec:
    """One fault of ``component.mode`` with a drawn size, onset (any sample after the warm-up
    that leaves ``shortest`` samples), duration and profile."""
    T, warmup = schema.episode_length, schema.warmup
    onset = int(rng.integers(warmup, max(warmup + 1, T - shortest)))
    duration = int(rng.integers(min(shortest, T - onset), T - onset + 1))
    profile = PROFILES[int(rng.integers(len(PROFILES)))]
    rise = int(rng.integers(1, max(2, duration))) if profile == "incipient" else None
    period = int(rng.integers(max(2, shortest // 2), max(3, duration // 2 + 1))) if profile == "intermittent" else None
    duty = float(rng.uniform(0.2, 0.8))
    return FaultSpec(
        component, mode, onset, duration, fault_size(rng, schema, component, mode), profile, rise, period, duty
    )
