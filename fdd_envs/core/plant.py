"""The physics interface a sampled plant implements, and the config every plant env shares.

A plant is batched pure functions over a frozen parameter dataclass: the leading axis of every
array is the env copy, so the single env (a batch of one) and the vector env run the very same
code and agree sample for sample.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from fdd_envs.core.config import check_float
from fdd_envs.core.faults import RANDOM_FAULTS_DEFAULTS
from fdd_envs.core.rng import NormalStreams
from fdd_envs.core.schema import Component, Signal

#: Keys every sampled-plant env understands; a plant's default config overrides the values.
BASE_CONFIG: dict[str, Any] = {
    "episode_length": 1000,  # samples per episode
    "decision_interval": 1,  # samples per step (K): one label per component per K samples
    "window": None,  # samples per observation (>= K); None = K
    "warmup": 0,  # samples at the episode start that are never scored (start-up, settling)
    "snr_db": None,  # dB against each signal's full scale: a number, {group: dB}, or None (noise-free)
    "faults": None,  # fixed scenario (list of FaultSpec or dicts); None = draw one per episode
    "fault_onset": 400,  # samples: onset of a FaultSpec that gives none
    "fault_duration": 400,  # samples: duration of a FaultSpec that gives none
    "random_faults": RANDOM_FAULTS_DEFAULTS,  # how scenarios are drawn when none is given
    # Unit-to-unit variation of the physical parameters: each episode draws each of the plant's
    # ``spread_params`` uniformly within nominal x (1 +- spread). A number for all of them, or
    # {name: spread}; 0 = every episode the nominal plant.
    "params_spread": 0.0,
    "reward": {
        "false_alarm": 0.0,  # penalty per (sample, component) labelled faulty while healthy
        "missed": 0.0,  # penalty per (sample, component) labelled healthy while faulty
    },
}


class Plant(ABC):
    """Batched physics of one plant.

    Subclasses declare ``name``, ``dt``, ``components`` and ``signals`` and implement the three
    functions below; everything else (faults, noise, windows, truth, reward) is shared.
    """

    name: ClassVar[str]
    dt: float  # seconds per sample
    components: tuple[Component, ...]
    signals: tuple[Signal, ...]
    #: True: ``simulate`` gets the copies' :class:`~fdd_envs.core.rng.NormalStreams` as
    #: ``noise`` and draws each signal's noise itself (in a compiled loop), advancing them.
    draws_noise: ClassVar[bool] = False
    #: The ``params`` fields that differ between real units of the plant (manufacturing
    #: tolerance, wear), which ``params_spread`` varies; tuples vary element by element.
    #: Design choices (controller gains, sample time) stay nominal.
    spread_params: ClassVar[tuple[str, ...]] = ()
    #: True: ``simulate`` over a block gives what it gives over the block's pieces in turn,
    #: ``failed`` is never set, and a state that leaves the finite numbers shows in the next
    #: measured sample. The single env then simulates its episode ahead of its steps, many
    #: decisions in one call (:mod:`fdd_envs.core.ahead`); else one call per decision.
    plays_ahead: ClassVar[bool] = False
    #: True: the plant starts every episode at rest at zero input (``initial_state`` is the
    #: state that zero inputs hold), so every signal is 0 before the first sample and a model
    #: of a unit may read its taps there as zeros instead of waiting for them to fill.
    starts_at_rest: ClassVar[bool] = False

    @classmethod
    @abstractmethod
    def default_config(cls) -> dict[str, Any]:
        """The env's default config: :data:`BASE_CONFIG` with the plant's values and keys."""

    @classmethod
    @abstractmethod
    def from_config(cls, config: dict[str, Any]) -> Plant:
        """Build the plant from a merged config; raise ``ValueError`` on a bad plant key."""

    @abstractmethod
    def exogenous(self, rng: np.random.Generator, length: int) -> np.ndarray:
        """Exogenous inputs of one episode (e.g. the excitation), shape ``(length, n_exo)``."""

    @property
    def shared_exogenous(self) -> bool:
        """True: :meth:`exogenous` gives every copy and episode the same inputs (its ``rng``
        unused), so they are made and kept once, not per copy (123 MB at 1024 AMB copies)."""
        return False

    @abstractmethod
    def initial_state(self, batch: int) -> np.ndarray:
        """Plant state at the first sample, shape ``(batch, n_state)``."""

    def runs_ahead(self, state: np.ndarray) -> bool:
        """True where, from ``state`` (a batch of one), what the env reports of the state after
        each decision (its info) can change only when the plant fails. The single env of a plant
        that does not play ahead then simulates runs of decisions in one call, each run healthy
        throughout or with a fault on throughout (``sick`` as one decision's call sets it): a
        run gives what its decisions' calls give in turn, and one that fails is played again a
        decision at a time. The env then holds, between the steps of a run, the state at the run's
        end; and a run is checked for finite numbers at its end only, so a state that leaves them
        must stay out of them (NaN carried on, as arithmetic does). Default: False, one call per
        decision."""
        return False

    @abstractmethod
    def simulate(
        self,
        state: np.ndarray,
        exo: np.ndarray,
        modes: np.ndarray,
        values: np.ndarray,
        noise: np.ndarray | NormalStreams,
        sick: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance a block of samples.

        Args:
            state: ``(batch, n_state)`` at the block's first sample.
            exo: ``(batch, n, n_exo)`` exogenous inputs of the block's samples.
            modes: ``(batch, n, n_components)`` true mode of every component (0 = healthy).
            values: ``(batch, n, n_components)`` effective fault magnitude.
            noise: ``(batch, n, n_signals)`` noise already scaled by each signal's sigma;
                the plant adds it where the signal's noise enters (measurement or process).
                With ``draws_noise``: the copies' noise streams instead.
            sick: ``(batch,)``, optional: False where a copy's modes are all 0 in the block,
                so the plant need not read them (``None``: unknown).

        Returns:
            The state after the block, the measured signals ``(batch, n, n_signals)`` (float32,
            the observations' dtype, or float64: cast into the window; a new array each call: a
            float32 one may go out as the observation without a copy), and
            ``failed`` ``(batch,)``: the plant has failed (the episode terminates).
        """

    @classmethod
    def simulate_units(
        cls,
        units: Sequence[Plant],
        state: np.ndarray,
        exo: np.ndarray,
        modes: np.ndarray,
        values: np.ndarray,
        noise: np.ndarray | NormalStreams,
        sick: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`simulate` with every copy its own unit of the plant (a parameter spread):
        ``units[i]`` steps copy ``i``. Here one call per unit; a plant may batch them."""
        parts = []
        for i, unit in enumerate(units):
            rows = slice(i, i + 1)
            # A slice of the streams is a view: the unit's draws advance the copy's counters.
            own = noise.select(rows) if isinstance(noise, NormalStreams) else noise[rows]
            parts.append(
                unit.simulate(
                    state[rows], exo[rows], modes[rows], values[rows], own, None if sick is None else sick[rows]
                )
            )
        new_state, measured, failed = (np.concatenate(a) for a in zip(*parts, strict=True))
        return new_state, measured, failed


def check_params_spread(value: Any, plant_cls: type[Plant]) -> dict[str, float]:
    """``params_spread`` as ``{name: spread}`` over the plant's ``spread_params`` (zeros left out).

    Raises:
        ValueError: a spread outside [0, 0.5], a name the plant does not vary, or a spread
            asked of a plant that declares no parameters to vary.
    """
    names = plant_cls.spread_params
    if isinstance(value, Mapping):
        unknown = set(value) - set(names)
        if unknown:
            raise ValueError(
                f"params_spread names {sorted(unknown)}, which {plant_cls.name} does not vary; "
                f"allowed: {', '.join(names) or 'none'}"
            )
        spreads = {n: check_float(f"params_spread[{n!r}]", value[n], 0.0, 0.5) for n in names if n in value}
    else:
        spread = check_float("params_spread", value, 0.0, 0.5)
        spreads = dict.fromkeys(names, spread)
        if spread > 0 and not names:
            raise ValueError(f"params_spread: {plant_cls.name} declares no parameters that vary between units")
    return {n: s for n, s in spreads.items() if s > 0}


def draw_params(nominal: Mapping[str, Any], spread: Mapping[str, float], rng: np.random.Generator) -> dict[str, Any]:
    """One unit of the plant: each ``spread`` parameter uniform in nominal x (1 +- spread)."""
    drawn = dict(nominal)
    for name, tol in spread.items():
        value = nominal[name]
        if isinstance(value, (tuple, list)):
            drawn[name] = tuple(float(v) * (1.0 + tol * rng.uniform(-1.0, 1.0)) for v in value)
        else:
            drawn[name] = float(value) * (1.0 + tol * rng.uniform(-1.0, 1.0))
    return drawn
