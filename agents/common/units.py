"""Units: what one bank or one healthy model explains, and the tapped inputs of its networks.

A unit is a component with its own input and output signals (distributed diagnosers) or the
whole plant, exogenous inputs to all outputs, with one mode per system state (collected ones).
Shared by the fault model bank and pattern recognition.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.common.networks import BatchedTDNN, tapped
from fdd_envs import PlantSchema
from fdd_envs.core.schema import HEALTHY


@dataclass(frozen=True)
class Unit:
    """One bank: the signals it explains and its modes."""

    name: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    modes: tuple[str, ...]
    component: int | None  # the component it labels; None: the whole plant (system states)


def distributed_units(schema: PlantSchema) -> list[Unit]:
    """A unit per component, seeing only its own signals."""
    return [Unit(c.name, c.inputs, c.outputs, c.modes, i) for i, c in enumerate(schema.components)]


def collected_units(schema: PlantSchema) -> list[Unit]:
    """One unit for the plant: the exogenous inputs (inputs of components, outputs of none)
    to every component output, one mode per system state."""
    outputs = tuple(dict.fromkeys(o for c in schema.components for o in c.outputs))
    inputs = tuple(dict.fromkeys(i for c in schema.components for i in c.inputs if i not in outputs))
    if not inputs:
        raise ValueError(f"plant {schema.name!r} has no exogenous input signal for a collected bank")
    modes = tuple(HEALTHY if not c else f"{c}.{m}" for c, m in schema.system_states)
    return [Unit("plant", inputs, outputs, modes, None)]


def unit_modes(unit: Unit, schema: PlantSchema, modes: np.ndarray) -> np.ndarray:
    """The unit's mode at every sample of the truth ``modes (..., T, C)``; -1 for several faults."""
    if unit.component is not None:
        return modes[..., unit.component]
    flat = modes.reshape(-1, modes.shape[-1])
    keys, inverse = np.unique(flat, axis=0, return_inverse=True)
    states = np.array([schema.labels_state(k) for k in keys])
    return states[inverse.ravel()].reshape(modes.shape[:-1])


def settled(mode: np.ndarray, samples: int, before: int | None = None) -> np.ndarray:
    """True where ``mode (E, T)`` has not changed over the last ``samples`` samples; ``before``:
    the mode before the first sample, where known (a plant that starts at rest was healthy, 0),
    else no sample within the first ``samples`` is settled."""
    if before is not None:
        lead = np.full((len(mode), samples), before, mode.dtype)
        return settled(np.concatenate([lead, mode], axis=1), samples)[:, samples:]
    changes = np.concatenate([np.zeros_like(mode[:, :1]), np.cumsum(np.diff(mode, axis=1) != 0, axis=1)], axis=1)
    out = np.zeros(mode.shape, bool)
    out[:, samples:] = changes[:, samples:] == changes[:, :-samples] if samples else True
    return out


TAP_KEYS = ("horizon", "in_taps", "out_taps")
#: A clipped output within this share of its full scale is at its rail (AMB-v0's amplifiers: 1 V
#: of 100, a hundred noise sigmas at the nominal SNR, six at 55 dB).
RAIL_MARGIN = 0.01


class UnitLayout:
    """A plant's units for one diagnoser's settings, and each unit's tapped, scaled network
    inputs: what the bank's models and pattern recognition's healthy models read.

    ``horizon``, ``in_taps`` and ``out_taps`` hold for every unit but those ``unit_taps`` (per
    unit name, overrides of those three) names. Raises ``ValueError`` for taps that do not fit
    the plant, at fit or load time (the units come from the schema).
    """

    def __init__(
        self,
        schema: PlantSchema,
        collected: bool,
        horizon: int,
        in_taps: int,
        out_taps: int,
        unit_taps: dict[str, dict[str, int]] | None = None,
    ):
        self.schema = schema
        self.units = collected_units(schema) if collected else distributed_units(schema)
        overrides = unit_taps or {}
        unknown = sorted(set(overrides) - {u.name for u in self.units})
        if unknown:
            raise ValueError(f"unit_taps names units {unknown}; the units are {[u.name for u in self.units]}")
        defaults = {"horizon": horizon, "in_taps": in_taps, "out_taps": out_taps}
        self.lags: list[tuple[list[int], list[int]]] = []  # per unit: input and output taps
        for unit in self.units:
            taps = defaults | overrides.get(unit.name, {})
            if set(taps) != set(TAP_KEYS) or not all(isinstance(v, int) and v >= 0 for v in taps.values()):
                raise ValueError(
                    f"unit_taps[{unit.name!r}] takes integers >= 0 for {TAP_KEYS}, got {overrides[unit.name]!r}"
                )
            if taps["in_taps"] < 1 or (taps["out_taps"] and taps["horizon"] < 1):
                raise ValueError(f"unit {unit.name!r} needs in_taps >= 1 and horizon >= 1 with output taps, got {taps}")
            self.lags.append(
                (list(range(taps["in_taps"])), list(range(taps["horizon"], taps["horizon"] + taps["out_taps"])))
            )
        self.unit_lag = np.array([max(i[-1], o[-1] if o else 0) for i, o in self.lags])  # oldest tap per unit
        self.max_lag = int(self.unit_lag.max())
        self.n_out = max(len(u.outputs) for u in self.units)
        self.n_feat = max(
            len(i) * len(u.inputs) + len(o) * len(u.outputs) for u, (i, o) in zip(self.units, self.lags, strict=True)
        )
        self.out_mask = np.zeros((len(self.units), self.n_out))
        for u, unit in enumerate(self.units):
            self.out_mask[u, : len(unit.outputs)] = 1.0
        scale = np.array([s.full_scale for s in schema.signals])
        self.scale = np.where(scale > 0, scale, 1.0)
        # Per unit the outputs the plant holds within +-full_scale (an amplifier's rails).
        self.clipped = np.zeros((len(self.units), self.n_out), bool)
        for u, unit in enumerate(self.units):
            self.clipped[u, : len(unit.outputs)] = [
                schema.signals[i].clipped for i in schema.signal_index(unit.outputs)
            ]

    def at_rail(self, targets: np.ndarray) -> np.ndarray:
        """Where the unit targets ``(U, ..., T, O)`` (scaled by full scale) of a clipped output
        are at its rail, within :data:`RAIL_MARGIN`: a unit's model there meets a limit it was not
        made for (a healthy amplifier at its rails looks like one that lost its output stage)."""
        clipped = self.clipped.reshape(len(self.units), *([1] * (targets.ndim - 2)), self.n_out)
        return clipped & (np.abs(targets) >= 1.0 - RAIL_MARGIN)

    @property
    def lead_in(self) -> int:
        """Samples of zeros before an episode's first that the models tap: every tap's worth
        where the plant starts at rest (its signals were 0 there), none otherwise. Without them
        nothing is predicted before the oldest tap fills: a fault that starts earlier goes unseen."""
        return self.max_lag if self.schema.starts_at_rest else 0

    @property
    def filled(self) -> int:
        """The first sample of an episode at which every model's taps are there (with the
        :attr:`lead_in` zeros where the plant starts at rest: 0)."""
        return self.max_lag - self.lead_in

    def from_start(self, signals: np.ndarray) -> np.ndarray:
        """An episode's signals ``(..., T, S)`` from its first sample, with the :attr:`lead_in`
        zeros before them (strip the first ``lead_in`` samples of what is computed from them)."""
        pad = np.zeros((*signals.shape[:-2], self.lead_in, signals.shape[-1]))
        return np.concatenate([pad, signals], axis=-2)

    def features(self, signals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per unit padded features ``(U, ..., T, F)`` and targets ``(U, ..., T, O)`` of scaled signals."""
        schema = self.schema
        x = signals / self.scale
        feats = np.zeros((len(self.units), *x.shape[:-1], self.n_feat))
        targets = np.zeros((len(self.units), *x.shape[:-1], self.n_out))
        for u, unit in enumerate(self.units):
            inputs, outputs = schema.signal_index(unit.inputs), schema.signal_index(unit.outputs)
            f = tapped(x, inputs, outputs, *self.lags[u])
            feats[u, ..., : f.shape[-1]] = f
            targets[u, ..., : len(outputs)] = x[..., outputs]
        return feats, targets

    def predict_linear(
        self, net: BatchedTDNN, signals: np.ndarray, models: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predictions ``(M, T, O)`` of the linear networks ``net`` (``models[u]``: unit ``u``'s
        model indices) and unit targets ``(U, T, O)`` of one episode's ``signals (T, S)``, from
        the signals themselves instead of tapped rows (:meth:`BatchedTDNN.predict_linear_taps
        <agents.common.networks.BatchedTDNN.predict_linear_taps>`: no rows of 100-odd taps to build
        and hold in memory); NaN where a model's taps are not all there (before the oldest tap,
        or tapping a missing sample), and for a model no unit lists."""
        schema, x = self.schema, signals / self.scale
        pred = np.full((net.lin_w.shape[0], len(signals), self.n_out), np.nan)
        targets = np.zeros((len(self.units), len(signals), self.n_out))
        for u, unit in enumerate(self.units):
            inputs, outputs = schema.signal_index(unit.inputs), schema.signal_index(unit.outputs)
            in_lags, out_lags = self.lags[u]
            taps = [(inputs, in_lags), *([(outputs, out_lags)] if out_lags else [])]
            pred[models[u]] = net.predict_linear_taps(x, models[u], taps)
            pred[models[u], : self.unit_lag[u]] = np.nan
            targets[u, :, : len(outputs)] = x[:, outputs]
        return pred, targets

    def features_by_unit(self, signals: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per unit its own features ``(T, F_u)`` (float32, unpadded; NaN where a tap reaches
        before the first sample) and targets ``(T, O_u)``, of one episode's ``signals (T, S)``."""
        schema = self.schema
        x = (signals / self.scale).astype(np.float32)
        out = []
        for u, unit in enumerate(self.units):
            inputs, outputs = schema.signal_index(unit.inputs), schema.signal_index(unit.outputs)
            out.append((tapped(x, inputs, outputs, *self.lags[u]), x[:, outputs]))
        return out
