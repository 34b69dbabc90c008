"""A suite's episodes: drawn from its distribution, each with a seed no diagnoser trains on.

Episode ``k`` of a group has index ``GROUP_BASE[group] + k`` and env seed
``HELD_OUT_SEED_BASE + index`` (every training, calibration and ``fdd-bench run`` seed lies
below it). What the episode is (its faults, sizes, timing, unit of the plant and SNR) is drawn
from a generator of its index alone, so a scaled-down suite is a prefix of each group of the
full one and any episode can be replayed on its own. Single-fault episodes, on the nominal
plant and on a varied one, go round the fault modes (``k % modes``), so every mode has the same
number.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.base import HELD_OUT_SEED_BASE
from benchmarks.suite.spec import GROUPS, SizeRange, Suite
from fdd_envs import FaultSpec, PlantSchema
from fdd_envs.core.faults import PROFILES

GROUP_BASE = {group: g << 24 for g, group in enumerate(GROUPS)}
#: Seeds of the development split (``validation=True``): the suite's distribution at seeds of the
#: training range, for tuning a diagnoser without ever seeing the held-out episodes.
VALIDATION_SEED_BASE = HELD_OUT_SEED_BASE >> 1


@dataclass(frozen=True)
class Episode:
    """One episode of a suite."""

    index: int
    group: str
    seed: int
    faults: tuple[FaultSpec, ...]
    env_kwargs: dict[str, Any]  # this episode's settings over the suite's (SNR, parameter spread)
    sizes: tuple[float, ...]  # per fault: where its magnitude lies in its interval, 0 near neutral, 1 far; NaN: default


def counts(suite: Suite, scale: float) -> dict[str, int]:
    """Episodes per group at ``scale`` times the suite's size ("single" and "varied" per fault mode)."""
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale!r}")
    return {g: 0 if n == 0 else max(1, round(n * scale)) for g, n in suite.episodes.items()}


def draw_episodes(
    suite: Suite, schema: PlantSchema, snr_db: Any, scale: float = 1.0, validation: bool = False
) -> list[Episode]:
    """Every episode of ``suite`` (checked against ``schema``) at ``scale``; ``snr_db`` is the
    nominal SNR. ``validation``: the development split instead, other draws at other seeds
    (from :data:`VALIDATION_SEED_BASE`), so that tuning never meets the held-out episodes."""
    n = counts(suite, scale)
    faults = schema.system_states[1:]
    per_mode = ("single", "varied")
    ks = {g: range(n[g] * (len(faults) if g in per_mode else 1)) for g in GROUPS}
    return [_episode(suite, schema, snr_db, group, k, validation) for group in GROUPS for k in ks[group]]


def _episode(suite: Suite, schema: PlantSchema, snr_db: Any, group: str, k: int, validation: bool) -> Episode:
    index = GROUP_BASE[group] + k
    key = (zlib.crc32(suite.name.encode()), 1) if validation else (zlib.crc32(suite.name.encode()),)
    rng = np.random.default_rng(np.random.SeedSequence(index, spawn_key=key))
    draws: list[tuple[FaultSpec, float]] = []
    env_kwargs: dict[str, Any] = {}
    if group in ("single", "varied"):
        states = schema.system_states[1:]
        component, mode = states[k % len(states)]
        draws = [_fault(rng, suite, schema, component, mode)]
        if group == "varied":
            env_kwargs = _varied(rng, suite, snr_db)
    elif group == "double":
        a, b = (schema.components[int(c)] for c in rng.choice(len(schema.components), 2, replace=False))
        modes = [c.faults[int(rng.integers(len(c.faults)))].name for c in (a, b)]
        draws = _two_faults(rng, suite, schema, (a.name, modes[0]), (b.name, modes[1]))
    elif group == "healthy_variation":
        env_kwargs = _varied(rng, suite, snr_db)
    return Episode(
        index=index,
        group=group,
        seed=(VALIDATION_SEED_BASE if validation else HELD_OUT_SEED_BASE) + index,
        faults=tuple(f for f, _ in draws),
        env_kwargs=env_kwargs,
        sizes=tuple(q for _, q in draws),
    )


def _varied(rng: np.random.Generator, suite: Suite, snr_db: Any) -> dict[str, Any]:
    """Another unit of the plant (its parameters drawn within the spread from the episode's seed)
    at another SNR: the env settings of a varied episode."""
    env_kwargs: dict[str, Any] = {}
    spread = suite.variation.params_spread
    if spread:
        env_kwargs["params_spread"] = spread
    shift = float(rng.uniform(-1.0, 1.0)) * suite.variation.snr_shift_db
    if shift and snr_db is not None:
        env_kwargs["snr_db"] = _shifted(snr_db, shift)
    return env_kwargs


def _shifted(snr_db: Any, shift: float) -> Any:
    """The nominal SNR (a number or per group) ``shift`` dB away, to 0.01 dB."""
    if isinstance(snr_db, dict):
        return {g: None if v is None else round(float(v) + shift, 2) for g, v in snr_db.items()}
    return round(float(snr_db) + shift, 2)


def _log_uniform_int(rng: np.random.Generator, low: int, high: int) -> int:
    if high <= low:
        return int(low)
    return min(high, math.floor(math.exp(rng.uniform(math.log(low), math.log(high + 1)))))


def _size(rng: np.random.Generator, size: SizeRange | None) -> tuple[float | None, float]:
    """A magnitude and its place in its interval (``None``, NaN: the mode's default)."""
    if size is None:
        return None, math.nan
    near, far = size.intervals[int(rng.integers(len(size.intervals)))]
    q = float(rng.uniform())
    if size.scale == "log":
        value = math.copysign(math.exp(math.log(abs(near)) + q * (math.log(abs(far)) - math.log(abs(near)))), near)
    else:
        value = near + q * (far - near)
    return float(value), q


def _fault(
    rng: np.random.Generator,
    suite: Suite,
    schema: PlantSchema,
    component: str,
    mode: str,
    onsets: tuple[int, int] | None = None,
    end_by: int | None = None,
) -> tuple[FaultSpec, float]:
    """One fault: size, then (with timing) onset in ``onsets``, duration (over by ``end_by``), profile."""
    magnitude, q = _size(rng, suite.sizes.get(f"{component}.{mode}"))
    timing = suite.timing
    if timing is None:
        return FaultSpec(component, mode, magnitude=magnitude), q
    T, shortest = schema.episode_length, timing.min_duration
    low, high = onsets or (_first(suite, schema), T - shortest)
    onset = int(rng.integers(low, high + 1))
    room = (T if end_by is None else end_by) - onset
    if end_by is None and rng.random() < timing.to_end:
        duration = T - onset
    else:
        duration = _log_uniform_int(rng, min(shortest, room), room)
    odds = np.array([timing.profiles[p] for p in PROFILES])
    profile = PROFILES[int(rng.choice(len(PROFILES), p=odds / odds.sum()))]
    shape: dict[str, Any] = {}  # the profile's own fields; the others keep FaultSpec's defaults
    if profile == "incipient":
        shape["rise"] = _log_uniform_int(
            rng, timing.rise_min, max(timing.rise_min, int(timing.rise_max_share * duration))
        )
    elif profile == "intermittent":
        shape["period"] = _log_uniform_int(rng, timing.period_min, max(timing.period_min, duration // 2))
        shape["duty"] = float(rng.uniform(*timing.duty))
    spec = FaultSpec(component, mode, onset, duration, magnitude, profile, **shape)
    return spec, q


def _first(suite: Suite, schema: PlantSchema) -> int:
    return schema.warmup if suite.timing is None or suite.timing.onset is None else suite.timing.onset


def _two_faults(
    rng: np.random.Generator, suite: Suite, schema: PlantSchema, a: tuple[str, str], b: tuple[str, str]
) -> list[tuple[FaultSpec, float]]:
    """Two faults on two components, overlapping (the second begins while the first is on) or
    one after the other."""
    if suite.timing is None:
        return [_fault(rng, suite, schema, *a), _fault(rng, suite, schema, *b)]
    T, m = schema.episode_length, suite.timing.min_duration
    first = _first(suite, schema)
    latest = max(first, T - 2 * m)  # room for the second
    if rng.random() < suite.timing.double_overlap:
        one = _fault(rng, suite, schema, *a, onsets=(first, latest))
        start, end = one[0].onset + 1, min(one[0].end - 1, T - m)
        two = _fault(rng, suite, schema, *b, onsets=(min(start, end), max(start, end)))
    else:
        one = _fault(rng, suite, schema, *a, onsets=(first, latest), end_by=T - m)
        start = min(one[0].end, T - m)
        two = _fault(rng, suite, schema, *b, onsets=(start, T - m))
    return [one, two]
