"""Faults as data: :class:`FaultSpec`, its time profiles, and random scenarios.

A scenario is a sequence of FaultSpecs (several at once are allowed, one at a time per
component). :class:`FaultTable` packs the scenarios of a batch of env copies into arrays so
that the true mode and the effective magnitude of every component at any block of samples
are computed in one compiled pass (:mod:`fdd_envs.core.fault_state`), for the single env
(batch of one) and the vector env alike.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from fdd_envs.core.config import check_choice, check_float, check_int, check_range
from fdd_envs.core.fault_state import fill_state
from fdd_envs.core.schema import PlantSchema

PROFILES = ("abrupt", "incipient", "intermittent")


@dataclass(frozen=True)
class FaultSpec:
    """One fault: which component and mode, when, how large, and how it develops.

    Fields left as ``None`` take the env's defaults when the scenario is resolved
    (``onset``/``duration`` from the env config, ``magnitude`` from the mode's default,
    ``rise`` and ``period`` from the duration: :func:`default_timing`).

    Profiles: ``abrupt`` (a step at ``onset``), ``incipient`` (the magnitude ramps linearly
    from the mode's neutral value over ``rise`` samples, then holds), ``intermittent`` (on for
    the first ``duty`` fraction of every ``period`` samples; the component is healthy, and
    its truth is ``healthy``, in the off parts).
    """

    component: str
    mode: str
    onset: int | None = None  # first faulty sample
    duration: int | None = None  # samples; a fault running past the episode end is cut there
    magnitude: float | None = None  # in the mode's unit (see the env's component table)
    profile: str = "abrupt"
    rise: int | None = None  # incipient: samples from neutral to full magnitude
    period: int | None = None  # intermittent: samples per on/off cycle
    duty: float = 0.5  # intermittent: fraction of each period that the fault is on

    def __post_init__(self) -> None:
        for name in ("component", "mode"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"FaultSpec.{name} must be a string, got {getattr(self, name)!r}")
        check_choice("FaultSpec.profile", self.profile, PROFILES)
        if self.onset is not None:
            object.__setattr__(self, "onset", check_int("FaultSpec.onset", self.onset, 0))
        for name in ("duration", "rise", "period"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_int(f"FaultSpec.{name}", value, 1))
        if self.magnitude is not None:
            object.__setattr__(self, "magnitude", check_float("FaultSpec.magnitude", self.magnitude))
        object.__setattr__(self, "duty", check_float("FaultSpec.duty", self.duty, 0.0, 1.0))
        if self.duty == 0.0:
            raise ValueError("FaultSpec.duty must be > 0 (a fault that is never on)")

    @classmethod
    def from_any(cls, value: FaultSpec | Mapping[str, Any]) -> FaultSpec:
        """A FaultSpec from itself or from a dict of its fields (JSON, YAML, CLI)."""
        if isinstance(value, FaultSpec):
            return value
        if isinstance(value, Mapping):
            unknown = set(value) - set(cls.__dataclass_fields__)
            if unknown:
                raise ValueError(
                    f"unknown FaultSpec fields {sorted(unknown)}; allowed: {', '.join(cls.__dataclass_fields__)}"
                )
            if "component" not in value or "mode" not in value:
                raise ValueError(f"a fault needs 'component' and 'mode', got {dict(value)!r}")
            return cls(**value)
        raise ValueError(f"a fault must be a FaultSpec or a dict, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def end(self) -> int:
        """One past the last faulty sample (resolved specs only)."""
        assert self.onset is not None and self.duration is not None, "resolve the spec first"
        return self.onset + self.duration


def default_timing(duration: int) -> tuple[int, int]:
    """``rise`` and ``period`` of a fault of ``duration`` samples that gives none: half and a
    quarter of the duration (at least 1 and 2 samples)."""
    return max(1, duration // 2), max(2, duration // 4)


def resolve_scenario(
    faults: Iterable[FaultSpec | Mapping[str, Any]] | None,
    schema: PlantSchema,
    default_onset: int,
    default_duration: int,
) -> tuple[FaultSpec, ...]:
    """Fill in defaults and check a scenario against the plant.

    Raises:
        ValueError: unknown component or mode, an onset at or past the episode end, a
            magnitude outside the mode's range, or two faults of one component overlapping.
    """
    if faults is None:
        return ()
    if isinstance(faults, (FaultSpec, Mapping, str, bytes)) or not isinstance(faults, Iterable):
        raise ValueError(f"faults must be a list of FaultSpecs or dicts, got {faults!r}")
    resolved: list[FaultSpec] = []
    for raw in faults:
        spec = FaultSpec.from_any(raw)
        mode = schema.component(spec.component).fault(spec.mode)
        onset = default_onset if spec.onset is None else spec.onset
        if onset >= schema.episode_length:
            source = " (the env's fault_onset)" if spec.onset is None else ""
            raise ValueError(
                f"fault {spec.component}.{spec.mode}: onset {onset}{source} is past the episode "
                f"(allowed 0..{schema.episode_length - 1})"
            )
        duration = default_duration if spec.duration is None else spec.duration
        duration = min(duration, schema.episode_length - onset)
        magnitude = mode.default if spec.magnitude is None else spec.magnitude
        if not mode.low <= magnitude <= mode.high:
            raise ValueError(
                f"fault {spec.component}.{spec.mode}: magnitude {magnitude} outside "
                f"[{mode.low}, {mode.high}] {mode.unit}".rstrip()
            )
        rise, period = default_timing(duration)
        rise = spec.rise if spec.rise is not None else rise
        period = spec.period if spec.period is not None else period
        resolved.append(replace(spec, onset=onset, duration=duration, magnitude=magnitude, rise=rise, period=period))
    for i, a in enumerate(resolved):
        for b in resolved[i + 1 :]:
            if a.component == b.component and a.onset < b.end and b.onset < a.end:
                raise ValueError(
                    f"faults {a.component}.{a.mode} [{a.onset}, {a.end}) and {b.component}.{b.mode} "
                    f"[{b.onset}, {b.end}) overlap: a component is in one mode at a time"
                )
    return tuple(resolved)


@dataclass(frozen=True)
class FaultTable:
    """The resolved scenarios of a batch of env copies as arrays of shape ``(batch, slots)``.

    Unused slots have ``mode == 0`` and never fire.
    """

    component: np.ndarray  # int, component index
    mode: np.ndarray  # int, mode index (0 marks an unused slot)
    onset: np.ndarray  # int, samples
    end: np.ndarray  # int, samples (exclusive)
    magnitude: np.ndarray  # float
    neutral: np.ndarray  # float
    profile: np.ndarray  # int, index into PROFILES
    rise: np.ndarray  # int, samples
    period: np.ndarray  # int, samples
    on_samples: np.ndarray  # float, duty * period
    first: np.ndarray  # int, (batch,): the earliest onset of a copy's faults (huge if none)
    last: np.ndarray  # int, (batch,): the latest end of a copy's faults (0 if none)

    @classmethod
    def build(cls, scenarios: Sequence[Sequence[FaultSpec]], schema: PlantSchema) -> FaultTable:
        slots = max([1, *(len(s) for s in scenarios)])
        shape = (len(scenarios), slots)
        ints = {k: np.zeros(shape, np.int64) for k in ("component", "mode", "onset", "end", "profile")}
        ints["rise"], ints["period"] = np.ones(shape, np.int64), np.ones(shape, np.int64)  # see _UNUSED
        floats = {k: np.zeros(shape) for k in ("magnitude", "neutral", "on_samples")}
        names = schema.component_names
        for b, scenario in enumerate(scenarios):
            for j, spec in enumerate(scenario):
                c = names.index(spec.component)
                component = schema.components[c]
                ints["component"][b, j] = c
                ints["mode"][b, j] = component.mode_index(spec.mode)
                ints["onset"][b, j], ints["end"][b, j] = spec.onset, spec.end
                ints["profile"][b, j] = PROFILES.index(spec.profile)
                ints["rise"][b, j], ints["period"][b, j] = spec.rise, spec.period
                floats["magnitude"][b, j] = spec.magnitude
                floats["neutral"][b, j] = component.fault(spec.mode).neutral
                floats["on_samples"][b, j] = spec.duty * spec.period
        used = ints["mode"] > 0
        first, last = np.where(used, ints["onset"], np.iinfo(np.int64).max).min(1), (ints["end"] * used).max(1)
        return cls(**ints, **floats, first=first, last=last)

    def state(
        self, t0: np.ndarray, n: int, n_components: int, values: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True mode and effective magnitude of every component over ``n`` samples.

        Args:
            t0: first sample of the block, per copy, shape ``(batch,)``.
            n: samples in the block.
            n_components: components of the plant.
            values: a zeroed ``(batch, n, C)`` float buffer to fill and return as the
                magnitudes, instead of a new array.

        Returns:
            ``modes`` (int, ``(batch, n, C)``, 0 = healthy) and ``values`` (float, same shape:
            the effective magnitude of the active fault, 0 where the component is healthy),
            and ``in_effect`` (bool, ``(batch, slots)``: the slot's fault is on at some sample).
        """
        batch = len(t0)
        modes = np.zeros((batch, n, n_components), np.int64)
        if batch == 1:  # the single env: Python ints, not 1-element arrays
            start = int(t0[0])
            quiet = not (int(self.first[0]) < start + n and int(self.last[0]) > start)
        else:
            quiet = not ((self.first < t0 + n) & (self.last > t0)).any()
        values = np.zeros((batch, n, n_components)) if values is None else values
        if quiet:  # most blocks: no fault anywhere near
            return modes, values, np.zeros(self.mode.shape, bool)
        on = np.zeros(self.mode.shape, bool)
        fill_state(
            np.asarray(t0, np.int64), self.component, self.mode, self.onset, self.end, self.profile, self.rise,
            self.period, self.on_samples, self.magnitude, self.neutral, modes, values, on,
        )  # fmt: skip
        return modes, values, on

    def with_rows(self, idx: np.ndarray, scenarios: Sequence[Sequence[FaultSpec]], schema: PlantSchema) -> FaultTable:
        """This table with rows ``idx`` replaced by ``scenarios`` (copies restarting; the
        others' rows are kept, not rebuilt). In place where the slots suffice, else a new table
        with more slots."""
        new = FaultTable.build(scenarios, schema)
        k = new.mode.shape[1]
        table = self
        if k > self.mode.shape[1]:
            table = FaultTable(**{name: _widened(name, a, k) for name, a in vars(self).items()})
        for name, a in vars(table).items():
            if a.ndim == 2:
                a[idx] = _UNUSED.get(name, 0)
                a[idx, :k] = getattr(new, name)
            else:
                a[idx] = getattr(new, name)
        return table


_UNUSED = {"rise": 1, "period": 1}  # an unused slot's fields besides 0, as build sets them


def _widened(name: str, a: np.ndarray, slots: int) -> np.ndarray:
    """A field of a table, padded (2-D) with unused slots, or copied (1-D)."""
    if a.ndim == 1:
        return a.copy()
    wide = np.full((len(a), slots), _UNUSED.get(name, 0), a.dtype)
    wide[:, : a.shape[1]] = a
    return wide


RANDOM_FAULTS_DEFAULTS: dict[str, Any] = {
    "p_healthy": 0.2,  # probability of a fault-free episode
    "n_faults": (1, 1),  # (min, max) faults in a faulty episode, on distinct components
    "onset": None,  # (min, max) sample; None = (warmup, 60% of the episode)
    "duration": None,  # (min, max) samples; None = the env's default duration, fixed
    "magnitude_scale": (1.0, 1.0),  # (min, max) scale of the default's distance from neutral
    "both_directions": False,  # True: half the faults on the other side of neutral, where the range allows
    "profiles": ("abrupt",),  # profiles drawn uniformly
}


def check_random_faults(config: Mapping[str, Any], schema: PlantSchema) -> dict[str, Any]:
    """Validate the ``random_faults`` config of an env."""
    cfg = dict(config)
    T = schema.episode_length
    cfg["p_healthy"] = check_float("random_faults.p_healthy", cfg["p_healthy"], 0.0, 1.0)
    cfg["n_faults"] = check_range("random_faults.n_faults", cfg["n_faults"], 1, len(schema.components), True)
    for key in ("onset", "duration"):
        if cfg[key] is not None:
            low = 0 if key == "onset" else 1
            cfg[key] = check_range(f"random_faults.{key}", cfg[key], low, T - 1 if key == "onset" else T, True)
    cfg["magnitude_scale"] = check_range("random_faults.magnitude_scale", cfg["magnitude_scale"], 0.0)
    if not isinstance(cfg["both_directions"], (bool, np.bool_)):
        raise ValueError(f"random_faults.both_directions must be True or False, got {cfg['both_directions']!r}")
    profiles = cfg["profiles"]
    if isinstance(profiles, str) or not isinstance(profiles, (list, tuple)) or not profiles:
        raise ValueError(f"random_faults.profiles must be a non-empty list of {PROFILES}, got {profiles!r}")
    cfg["profiles"] = tuple(check_choice("random_faults.profiles", p, PROFILES) for p in profiles)
    return cfg


def draw_scenario(
    rng: np.random.Generator, schema: PlantSchema, config: Mapping[str, Any], default_duration: int
) -> list[FaultSpec]:
    """A random scenario: fault-free with probability ``p_healthy``, else 1+ faults; resolved
    (what :func:`resolve_scenario` would give it: each env restart draws one, and need not
    resolve it)."""
    if rng.random() < config["p_healthy"]:
        return []
    lo, hi = config["n_faults"]
    n = int(rng.integers(lo, hi + 1))
    onset_lo, onset_hi = config["onset"] or (schema.warmup, max(schema.warmup, int(0.6 * schema.episode_length)))
    dur_lo, dur_hi = config["duration"] or (default_duration, default_duration)
    scale_lo, scale_hi = config["magnitude_scale"]
    faults = []
    # One fault: integers(0, C) is choice(C, 1, replace=False), the same draw in a fifth of the
    # time (each env restart draws a scenario; tests/test_faults.py holds numpy to it).
    picks = [rng.integers(len(schema.components))] if n == 1 else rng.choice(len(schema.components), n, replace=False)
    for c in picks:
        component = schema.components[int(c)]
        mode = component.faults[int(rng.integers(len(component.faults)))]
        scale = rng.uniform(scale_lo, scale_hi)
        step = scale * (mode.default - mode.neutral)
        if config.get("both_directions") and mode.low <= mode.neutral - step <= mode.high and rng.random() < 0.5:
            step = -step
        magnitude = min(max(mode.neutral + step, mode.low), mode.high)
        onset = int(rng.integers(onset_lo, onset_hi + 1))
        duration = min(int(rng.integers(dur_lo, dur_hi + 1)), schema.episode_length - onset)
        rise, period = default_timing(duration)  # as resolve_scenario sets them
        faults.append(
            FaultSpec(
                component=component.name,
                mode=mode.name,
                onset=onset,
                duration=duration,
                magnitude=float(magnitude),
                profile=str(config["profiles"][int(rng.integers(len(config["profiles"])))]),
                rise=rise,
                period=period,
            )
        )
    return faults


def parse_fault_list(text: str, schema: PlantSchema) -> list[FaultSpec]:
    """Faults named as ``component.mode[,component.mode...]``; ``all`` for every mode."""
    if text.strip() == "all":
        return [FaultSpec(c, m) for c, m in schema.system_states[1:]]
    specs = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        component, sep, mode = item.partition(".")
        if not sep:
            raise ValueError(f"fault {item!r} must be written component.mode, e.g. {'.'.join(schema.system_states[1])}")
        schema.component(component).fault(mode)
        specs.append(FaultSpec(component, mode))
    if not specs:
        raise ValueError("the fault list is empty; give 'all' or component.mode names")
    return specs
