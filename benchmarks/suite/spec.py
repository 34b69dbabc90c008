"""A suite's scenario distribution as data: a versioned TOML file per env, read and checked here.

The built-in files live in ``benchmarks/suite/data`` (one per registered env, found by env id);
a user's own env gets its own file in the same format (``fdd-bench suite --suite FILE``). The
format, section by section (see ``data/amb.toml`` for a commented example):

- ``name``, ``version``, ``env`` (the env id), ``description``, ``env_kwargs`` (the task's env
  settings, e.g. the decision interval: the diagnosers train on the env with them too, as a user
  would give a diagnoser its task), ``delay_horizons`` (samples: "detected within h");
- ``[episodes]``: how many of each group, ``single_per_mode`` (one fault), ``double`` (two faults
  on different components), ``fault_free``, ``healthy_variation`` (no fault, another unit of the
  plant and another SNR: any alarm is a false positive), and ``varied_per_mode`` (optional, 0
  if left out: one fault as ``single_per_mode`` draws it, on another unit of the plant at another
  SNR as ``healthy_variation`` draws them: no plant is the nominal one);
- ``[timing]`` (absent: faults have no time, as the intruder game's changes): ``onset`` (the
  first onset, from the warm-up's end: ``"warmup"`` or a sample), ``min_duration``, ``to_end``
  (the share of faults running to the episode's end), ``double_overlap``;
- ``[profiles]`` (odds of abrupt, incipient, intermittent), ``[incipient]`` (``rise_min``,
  ``rise_max_share``), ``[intermittent]`` (``period_min``, ``duty``);
- ``[variation]``: ``params_spread`` (the env option) and ``snr_shift_db``;
- ``[sizes]``: per ``"component.mode"``, ``scale`` (``"log"``: ``|magnitude|`` log-uniform, so
  a gain's ratio or a bias's size over decades; ``"linear"``) and ``intervals``, each on one
  side of the mode's neutral value; a mode left out keeps its default magnitude.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from fdd_envs import PlantSchema
from fdd_envs.core.config import check_float, check_int
from fdd_envs.core.faults import PROFILES

SCALES = ("linear", "log")
#: The keys of ``[episodes]``, in GROUPS' order (``varied_per_mode`` may be left out).
EPISODE_KEYS = ("single_per_mode", "double", "fault_free", "healthy_variation", "varied_per_mode")
GROUPS = ("single", "double", "fault_free", "healthy_variation", "varied")
BUILTIN = {
    "fdd_envs/SeriesPlant-v0": "seriesplant.toml",
    "fdd_envs/AMB-v0": "amb.toml",
    "fdd_envs/IntruderWall-v0": "intruderwall.toml",
}


@dataclass(frozen=True)
class SizeRange:
    """Where a mode's magnitudes are drawn: one interval (one direction) at random, then a value in it."""

    scale: str
    intervals: tuple[tuple[float, float], ...]  # each (end nearest neutral, far end)


@dataclass(frozen=True)
class Timing:
    onset: int | None  # first sample of a first onset; None: the warm-up's end
    min_duration: int  # samples
    to_end: float  # share of faults that run to the episode's end
    double_overlap: float  # share of two-fault episodes whose faults overlap
    profiles: dict[str, float]  # odds
    rise_min: int
    rise_max_share: float
    period_min: int
    duty: tuple[float, float]


@dataclass(frozen=True)
class Variation:
    params_spread: float | dict[str, float]
    snr_shift_db: float


@dataclass(frozen=True)
class Suite:
    """A versioned scenario distribution of one env (see the module docstring for the fields)."""

    name: str
    version: str
    env: str
    description: str
    env_kwargs: dict[str, Any]
    delay_horizons: tuple[int, ...]
    episodes: dict[str, int]  # per group of GROUPS; "single" and "varied" count per fault mode
    timing: Timing | None
    variation: Variation
    sizes: dict[str, SizeRange] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.name} v{self.version}"


def read_suite(source: str | Path | None = None, env: str | None = None) -> dict[str, Any]:
    """The raw data of a suite file, or of the built-in suite of ``env``; checked in itself."""
    if source is None:
        if env not in BUILTIN:
            raise ValueError(f"no built-in suite for env {env!r}; built in: {', '.join(BUILTIN)}; or give --suite FILE")
        text, where = resources.files("benchmarks.suite").joinpath("data", BUILTIN[env]).read_text(), BUILTIN[env]
    else:
        path = Path(source)
        try:
            text, where = path.read_text(), str(path)
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot read suite file {path}: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"suite file {where} is not valid TOML: {exc}") from None
    try:
        parse_suite(data)
    except ValueError as exc:
        raise ValueError(f"suite file {where}: {exc}") from None
    return data


def load_suite(source: str | Path | None = None, env: str | None = None) -> Suite:
    """A suite from a TOML file, or the built-in one of ``env`` (see :func:`check_suite` for the
    check against the env)."""
    return parse_suite(read_suite(source, env))


def _table(
    data: dict[str, Any], key: str, keys: tuple[str, ...], required: bool = True, optional: tuple[str, ...] = ()
) -> dict[str, Any] | None:
    if key not in data:
        if required:
            raise ValueError(f"missing [{key}]")
        return None
    table = data[key]
    if not isinstance(table, dict):
        raise ValueError(f"{key} must be a table")
    unknown = set(table) - set(keys)
    if unknown:
        raise ValueError(f"unknown keys in [{key}]: {sorted(unknown)}; allowed: {', '.join(keys)}")
    missing = [k for k in keys if k not in table and k not in optional]
    if missing:
        raise ValueError(f"[{key}] lacks {', '.join(missing)}")
    return table


def parse_suite(data: dict[str, Any]) -> Suite:
    """A :class:`Suite` from a suite file's data."""
    top = ("name", "version", "env", "description", "env_kwargs", "delay_horizons")
    sections = ("episodes", "timing", "profiles", "incipient", "intermittent", "variation", "sizes")
    unknown = set(data) - set(top) - set(sections)
    if unknown:
        raise ValueError(f"unknown keys {sorted(unknown)}; allowed: {', '.join(top + sections)}")
    for key in ("name", "version", "env", "description"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise ValueError(f"{key} must be a non-empty string")
    if not isinstance(data.get("env_kwargs", {}), dict):
        raise ValueError("env_kwargs must be a table")
    horizons = data.get("delay_horizons", [1])
    if not isinstance(horizons, list) or not horizons:
        raise ValueError(f"delay_horizons must be a list of sample counts, got {horizons!r}")
    counts = dict(_table(data, "episodes", EPISODE_KEYS, optional=("varied_per_mode",)))
    episodes = {
        "single": check_int("episodes.single_per_mode", counts["single_per_mode"], 0),
        **{g: check_int(f"episodes.{g}", counts[g], 0) for g in GROUPS[1:-1]},
        "varied": check_int("episodes.varied_per_mode", counts.get("varied_per_mode", 0), 0),
    }
    timing_table = _table(data, "timing", ("onset", "min_duration", "to_end", "double_overlap"), required=False)
    timing = None
    if timing_table is not None:
        profiles = _table(data, "profiles", PROFILES)
        incipient = _table(data, "incipient", ("rise_min", "rise_max_share"))
        intermittent = _table(data, "intermittent", ("period_min", "duty"))
        odds = {p: check_float(f"profiles.{p}", profiles[p], 0.0) for p in PROFILES}
        if sum(odds.values()) <= 0:
            raise ValueError("[profiles] must give some profile odds > 0")
        onset = timing_table["onset"]
        duty = intermittent["duty"]
        if not isinstance(duty, list) or len(duty) != 2:
            raise ValueError(f"intermittent.duty must be [low, high], got {duty!r}")
        duty_range = tuple(check_float(f"intermittent.duty[{i}]", v, 0.05, 1.0) for i, v in enumerate(duty))
        if duty_range[0] > duty_range[1]:
            raise ValueError(f"intermittent.duty must be [low, high] with low <= high, got {duty!r}")
        timing = Timing(
            onset=None if onset == "warmup" else check_int("timing.onset", onset, 0),
            min_duration=check_int("timing.min_duration", timing_table["min_duration"], 1),
            to_end=check_float("timing.to_end", timing_table["to_end"], 0.0, 1.0),
            double_overlap=check_float("timing.double_overlap", timing_table["double_overlap"], 0.0, 1.0),
            profiles=odds,
            rise_min=check_int("incipient.rise_min", incipient["rise_min"], 1),
            rise_max_share=check_float("incipient.rise_max_share", incipient["rise_max_share"], 0.0, 1.0),
            period_min=check_int("intermittent.period_min", intermittent["period_min"], 2),
            duty=duty_range,
        )
    variation_table = _table(data, "variation", ("params_spread", "snr_shift_db"), required=False)
    if variation_table is None:
        variation = Variation(0.0, 0.0)
    else:
        spread = variation_table["params_spread"]
        variation = Variation(
            params_spread=dict(spread)
            if isinstance(spread, dict)
            else check_float("variation.params_spread", spread, 0.0),
            snr_shift_db=check_float("variation.snr_shift_db", variation_table["snr_shift_db"], 0.0, 60.0),
        )
    sizes = {}
    for name, entry in data.get("sizes", {}).items():
        if not isinstance(entry, dict) or set(entry) != {"scale", "intervals"}:
            raise ValueError(f"sizes.{name} must be {{scale = ..., intervals = [[a, b], ...]}}, got {entry!r}")
        if entry["scale"] not in SCALES:
            raise ValueError(f"sizes.{name}.scale must be one of {', '.join(SCALES)}, got {entry['scale']!r}")
        intervals = entry["intervals"]
        if (
            not isinstance(intervals, list)
            or not intervals
            or not all(isinstance(i, list) and len(i) == 2 for i in intervals)
        ):
            raise ValueError(f"sizes.{name}.intervals must be a list of [a, b] pairs, got {intervals!r}")
        sizes[name] = SizeRange(
            entry["scale"],
            tuple(tuple(check_float(f"sizes.{name}.intervals", v) for v in pair) for pair in intervals),
        )
    return Suite(
        name=data["name"],
        version=data["version"],
        env=data["env"],
        description=data["description"],
        env_kwargs=dict(data.get("env_kwargs", {})),
        delay_horizons=tuple(check_int("delay_horizons", h, 1) for h in horizons),
        episodes=episodes,
        timing=timing,
        variation=variation,
        sizes=sizes,
    )


def check_suite(suite: Suite, schema: PlantSchema) -> Suite:
    """Check ``suite`` against the env it is for; return it with every interval ordered from the
    end nearest the mode's neutral value to the far end.

    Raises:
        ValueError: an unknown ``component.mode``, an interval outside the mode's range, across
            its neutral value, or (``log``) through zero; timing that leaves no room for a fault.
    """
    ordered = {}
    for name, size in suite.sizes.items():
        component, sep, mode_name = name.partition(".")
        if not sep:
            raise ValueError(f"suite {suite.label}: sizes key {name!r} must be component.mode")
        mode = schema.component(component).fault(mode_name)
        intervals = []
        for a, b in size.intervals:
            where = f"suite {suite.label}: sizes.{name} interval [{a:g}, {b:g}]"
            if not (mode.low <= min(a, b) and max(a, b) <= mode.high):
                raise ValueError(
                    f"{where} is outside the mode's range [{mode.low:g}, {mode.high:g}] {mode.unit}".rstrip()
                )
            if (a - mode.neutral) * (b - mode.neutral) <= 0:
                raise ValueError(f"{where} must lie on one side of the neutral value {mode.neutral:g}, not touch it")
            if size.scale == "log" and a * b <= 0:
                raise ValueError(f"{where}: a log scale needs both ends of one sign")
            near, far = sorted((a, b), key=lambda v: abs(v - mode.neutral))
            intervals.append((near, far))
        ordered[name] = SizeRange(size.scale, tuple(intervals))
    if suite.timing is not None:
        first = schema.warmup if suite.timing.onset is None else suite.timing.onset
        if first + suite.timing.min_duration > schema.episode_length:
            raise ValueError(
                f"suite {suite.label}: onsets from {first} with at least {suite.timing.min_duration} samples "
                f"do not fit an episode of {schema.episode_length}"
            )
        if suite.episodes["double"] and first + 2 * suite.timing.min_duration > schema.episode_length:
            raise ValueError(
                f"suite {suite.label}: two faults of at least {suite.timing.min_duration} samples each from "
                f"{first} on do not fit an episode of {schema.episode_length}"
            )
    if suite.episodes["double"] and len(schema.components) < 2:
        raise ValueError(f"suite {suite.label}: two-fault episodes need two components, {schema.name} has one")
    return replace(suite, sizes=ordered)
