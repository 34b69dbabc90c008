"""The public schema of a plant: components, their modes, and the measured signals.

This is the whole contract between an env and a diagnoser: a diagnoser reads only a
:class:`PlantSchema` (``env.unwrapped.schema``), so any env that fills one in works with every
diagnoser, and a distributed diagnoser hands each component exactly its own signals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

HEALTHY = "healthy"
UNKNOWN = "unknown"


@dataclass(frozen=True)
class FaultMode:
    """One fault mode of a component and the meaning of its magnitude.

    The magnitude moves from ``neutral`` (no effect) towards the fault's magnitude as the
    fault's profile develops, so an incipient gain fault ramps from 1 and a bias from 0.
    """

    name: str
    default: float  # magnitude used when a FaultSpec gives none
    low: float  # smallest allowed magnitude
    high: float  # largest allowed magnitude
    neutral: float = 0.0  # magnitude at which the fault has no effect
    unit: str = ""
    doc: str = ""

    def __post_init__(self) -> None:
        if self.name in (HEALTHY, UNKNOWN):
            raise ValueError(f"fault mode name {self.name!r} is reserved")
        if not self.low <= self.default <= self.high:
            raise ValueError(f"fault mode {self.name!r}: default {self.default} outside [{self.low}, {self.high}]")

    def magnitude_at(self, multiple: float) -> float:
        """The magnitude ``multiple`` times the default's deviation from ``neutral`` (negative: the
        other direction), not held to the range: sizes relative to the default, as suites,
        sweeps and the bank's size levels give them."""
        return self.neutral + multiple * (self.default - self.neutral)

    def multiples(self) -> tuple[float, float]:
        """The range ``[low, high]`` as multiples of the default's deviation from ``neutral``, in order."""
        ends = sorted((x - self.neutral) / (self.default - self.neutral) for x in (self.low, self.high))
        return ends[0], ends[1]


@dataclass(frozen=True)
class Component:
    """A part of the plant that a diagnoser labels: its fault modes and its signals."""

    name: str
    faults: tuple[FaultMode, ...]
    inputs: tuple[str, ...]  # measured signals that drive the component
    outputs: tuple[str, ...]  # measured signals the component produces
    doc: str = ""

    @property
    def modes(self) -> tuple[str, ...]:
        """Mode names; mode 0 is ``"healthy"``."""
        return (HEALTHY, *(f.name for f in self.faults))

    @property
    def labels(self) -> tuple[str, ...]:
        """Labels a diagnoser may give: the modes, then ``"unknown"`` (a novel fault)."""
        return (*self.modes, UNKNOWN)

    @property
    def unknown(self) -> int:
        """Label index of ``"unknown"``."""
        return len(self.faults) + 1

    def mode_index(self, mode: str) -> int:
        """Index of ``mode`` in :attr:`modes`."""
        try:
            return self.modes.index(mode)
        except ValueError:
            raise ValueError(
                f"component {self.name!r} has no mode {mode!r}; allowed: {', '.join(self.modes[1:])}"
            ) from None

    def fault(self, mode: str) -> FaultMode:
        """The :class:`FaultMode` named ``mode``."""
        index = self.mode_index(mode)
        if index == 0:
            raise ValueError(f"{HEALTHY!r} is not a fault mode of component {self.name!r}")
        return self.faults[index - 1]


@dataclass(frozen=True)
class Signal:
    """A measured channel of the observation."""

    name: str
    unit: str
    full_scale: float  # largest magnitude in normal operation; noise sigma is set against it
    group: str  # noise group: the SNR of this group applies to this signal
    doc: str = ""
    clipped: bool = False  # the plant holds it within +-full_scale (an amplifier's rails)


@dataclass(frozen=True)
class PlantSchema:
    """What a diagnoser may know of an env: structure, timing and the scoring warm-up."""

    name: str
    components: tuple[Component, ...]
    signals: tuple[Signal, ...]
    dt: float  # seconds per sample
    episode_length: int  # samples per episode
    decision_interval: int  # samples per env step (K); one label per component per step
    window: int  # samples per observation (the last ``window`` samples, window >= K)
    warmup: int  # samples at the start of an episode that are never scored
    starts_at_rest: bool = False  # every signal is 0 before the first sample (see Plant.starts_at_rest)
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {s.name: i for i, s in enumerate(self.signals)})
        names = [c.name for c in self.components]
        if len(set(names)) != len(names):
            raise ValueError(f"component names must be unique, got {names}")
        for component in self.components:
            for name in (*component.inputs, *component.outputs):
                if name not in self._index:
                    raise ValueError(f"component {component.name!r} uses unknown signal {name!r}")

    @property
    def signal_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.signals)

    @property
    def component_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.components)

    @cached_property
    def n_labels(self) -> tuple[int, ...]:
        """Labels per component (the ``nvec`` of the action space)."""
        return tuple(len(c.labels) for c in self.components)

    @cached_property
    def label_limits(self) -> np.ndarray:
        """:attr:`n_labels` as unsigned ints: one comparison checks a label's both bounds."""
        return np.array(self.n_labels, np.uint64)

    def component(self, name: str) -> Component:
        for component in self.components:
            if component.name == name:
                return component
        raise ValueError(f"unknown component {name!r}; allowed: {', '.join(self.component_names)}")

    def signal_index(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """Observation columns of the named signals."""
        missing = [n for n in names if n not in self._index]
        if missing:
            raise ValueError(f"unknown signals {missing}; allowed: {', '.join(self.signal_names)}")
        return np.array([self._index[n] for n in names], dtype=np.intp)

    @cached_property
    def system_states(self) -> tuple[tuple[str, str], ...]:
        """The collected view: healthy, then every single fault as ``(component, mode)``.

        Index 0 is ``("", "healthy")``; SeriesPlant has 5 states, AMB 14.
        """
        states: list[tuple[str, str]] = [("", HEALTHY)]
        states += [(c.name, f.name) for c in self.components for f in c.faults]
        return tuple(states)

    def state_labels(self, state: int) -> np.ndarray:
        """Per-component labels of system state ``state`` (see :attr:`system_states`)."""
        if not 0 <= state < len(self.system_states):
            raise ValueError(f"system state must be in [0, {len(self.system_states) - 1}], got {state}")
        labels = np.zeros(len(self.components), dtype=np.int64)
        name, mode = self.system_states[state]
        if state:
            index = self.component_names.index(name)
            labels[index] = self.components[index].mode_index(mode)
        return labels

    def labels_state(self, labels: np.ndarray) -> int:
        """System state of per-component truth ``labels``; -1 for several faults at once."""
        faulty = np.flatnonzero(labels)
        if len(faulty) == 0:
            return 0
        if len(faulty) > 1:
            return -1
        c = self.components[faulty[0]]
        return self.system_states.index((c.name, c.modes[labels[faulty[0]]]))


def schema_to_dict(schema: PlantSchema) -> dict:
    """A JSON-ready dict of ``schema`` (for saved diagnosers and result files)."""
    return {
        "name": schema.name,
        "components": [
            {
                "name": c.name,
                "inputs": list(c.inputs),
                "outputs": list(c.outputs),
                "doc": c.doc,
                "faults": [vars(f).copy() for f in c.faults],
            }
            for c in schema.components
        ],
        "signals": [vars(s).copy() for s in schema.signals],
        "dt": schema.dt,
        "episode_length": schema.episode_length,
        "decision_interval": schema.decision_interval,
        "window": schema.window,
        "warmup": schema.warmup,
        "starts_at_rest": schema.starts_at_rest,
    }


def schema_from_dict(data: dict) -> PlantSchema:
    """Inverse of :func:`schema_to_dict`; checks what a diagnoser computes with (a saved file
    may have been changed): finite fault ranges, positive full scales and timing."""
    components = tuple(
        Component(
            name=c["name"],
            faults=tuple(FaultMode(**f) for f in c["faults"]),
            inputs=tuple(c["inputs"]),
            outputs=tuple(c["outputs"]),
            doc=c.get("doc", ""),
        )
        for c in data["components"]
    )
    signals = tuple(Signal(**s) for s in data["signals"])
    keys = ("name", "dt", "episode_length", "decision_interval", "window", "warmup")
    at_rest = data.get("starts_at_rest", False)  # files saved before it was part of the schema: not
    if not isinstance(at_rest, bool):
        raise ValueError(f"starts_at_rest must be true or false, got {at_rest!r}")
    schema = PlantSchema(components=components, signals=signals, starts_at_rest=at_rest, **{k: data[k] for k in keys})
    for s in schema.signals:
        if not isinstance(s.full_scale, (int, float)) or not 0 < s.full_scale < math.inf:
            raise ValueError(f"signal {s.name!r}: full_scale must be a positive finite number, got {s.full_scale!r}")
        if not isinstance(s.clipped, bool):  # files saved before it was part of the schema: not clipped
            raise ValueError(f"signal {s.name!r}: clipped must be true or false, got {s.clipped!r}")
    for c in schema.components:
        for f in c.faults:
            values = (f.default, f.low, f.high, f.neutral)
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
                raise ValueError(
                    f"fault mode {c.name}.{f.name}: default, low, high, neutral must be finite, got {values}"
                )
    if not isinstance(schema.dt, (int, float)) or not 0 < schema.dt < math.inf:
        raise ValueError(f"dt must be a positive finite number, got {schema.dt!r}")
    ints = [schema.episode_length, schema.decision_interval, schema.window, schema.warmup]
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in ints) or min(ints[:3]) < 1:
        raise ValueError(f"episode_length, decision_interval, window, warmup must be counts, got {ints}")
    return schema


def check_same_plant(expected: PlantSchema, actual: PlantSchema, what: str) -> None:
    """Raise if ``actual`` differs from ``expected`` in anything a diagnoser relies on."""
    problems = []
    if expected.name != actual.name:
        problems.append(f"plant {expected.name!r} != {actual.name!r}")
    if expected.component_names != actual.component_names:
        problems.append(f"components {expected.component_names} != {actual.component_names}")
    else:
        for a, b in zip(expected.components, actual.components, strict=True):
            if a.modes != b.modes:
                problems.append(f"modes of {a.name} {a.modes} != {b.modes}")
    if expected.signal_names != actual.signal_names:
        problems.append(f"signals {expected.signal_names} != {actual.signal_names}")
    for key in ("dt", "decision_interval", "window"):
        if getattr(expected, key) != getattr(actual, key):
            problems.append(f"{key} {getattr(expected, key)} != {getattr(actual, key)}")
    if problems:
        raise ValueError(f"{what} does not match the env: " + "; ".join(problems))
