"""``FaultEnv``: the Gymnasium env of a sampled plant with injected faults.

A plant module subclasses it with ``plant_cls`` set and its docstring in Gymnasium's format;
the episode engine (:mod:`fdd_envs.core.simulation`) does the rest.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fdd_envs.core.plant import Plant
from fdd_envs.core.schema import Component, PlantSchema, Signal
from fdd_envs.core.simulation import Simulation, build

RESET_OPTIONS = ("faults",)
_ONE = np.array([0])


def check_reset_options(options: Mapping[str, Any] | None, allowed: tuple[str, ...] = RESET_OPTIONS) -> dict[str, Any]:
    """``options`` of ``reset``, with keys from ``allowed`` (sampled plants: only ``faults``)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict, got {options!r}")
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: {', '.join(allowed)}")
    return dict(options)


def check_labels(action: Any, schema: PlantSchema, batch: int | None = None) -> np.ndarray:
    """An action as int labels, shape ``(C,)`` (or ``(batch, C)``), each within its component's labels."""
    C = len(schema.components)
    shape = (C,) if batch is None else (batch, C)
    labels = np.asarray(action)
    nvec = schema.n_labels
    if labels.shape == shape and labels.dtype == np.int64 and (labels.view(np.uint64) < schema.label_limits).all():
        return labels  # the common case in one comparison: a negative label views as a huge one
    if labels.shape == shape and labels.dtype.kind in "iu" and (labels >= 0).all() and (labels < nvec).all():
        return labels.astype(np.int64, copy=False)
    if labels.shape != shape:
        raise ValueError(
            f"action must have shape {shape} (one label per component), got {labels.shape}: {_brief(action)}"
        )
    if labels.dtype.kind not in "iu" and not (
        labels.dtype.kind == "f" and np.all(np.isfinite(labels)) and np.all(labels == np.round(labels))
    ):
        raise ValueError(f"action must hold integer labels, got {_brief(action)}")
    bad = (labels < 0) | (labels >= np.array(nvec))  # on the labels as given: no cast wraps them
    if bad.any():
        where = np.argwhere(bad)[0]
        c = schema.components[where[-1]]
        raise ValueError(
            f"action {_brief(action)}: label {labels[tuple(where)]} is not one of the labels of component "
            f"{c.name!r}: 0..{len(c.labels) - 1} ({', '.join(c.labels)})"
        )
    return labels.astype(np.int64)


def _brief(value: Any) -> str:
    """``repr`` on one line, cut short (an action may be a large array)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 200 else text[:197] + "..."


class SchemaProperties:
    """``components`` and ``signals`` of an env's :class:`PlantSchema` (the contract's names)."""

    schema: PlantSchema

    @property
    def components(self) -> tuple[Component, ...]:
        return self.schema.components

    @property
    def signals(self) -> tuple[Signal, ...]:
        return self.schema.signals


class PlantEnvSetup(SchemaProperties):
    """What the single and the vector env of a plant share: config, schema, engine, spaces."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}
    plant_cls: ClassVar[type[Plant]]
    schema: PlantSchema

    def _setup(
        self, render_mode: str | None, config: dict[str, Any], batch: int
    ) -> tuple[spaces.Box, spaces.MultiDiscrete]:
        """Check and build everything; return the single copy's observation and action spaces."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes'] or 'none'}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.plant, self.config, self.schema = build(self.plant_cls, config, self.plant_cls.name)
        self._sim = Simulation(self.plant, self.config, self.schema, batch)
        shape = (self.schema.window, len(self.schema.signals))
        return spaces.Box(-np.inf, np.inf, shape, np.float32), spaces.MultiDiscrete(self.schema.n_labels)


class FaultEnv(PlantEnvSetup, gym.Env[np.ndarray, np.ndarray]):
    """Base of the sampled-plant envs; see a plant's env for the full documentation."""

    def __init__(self, render_mode: str | None = None, **config: Any):
        self.observation_space, self.action_space = self._setup(render_mode, config, 1)
        self._running = False

    @property
    def scenario(self):
        """The resolved faults of the current episode."""
        return self._sim.scenarios[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        faults = check_reset_options(options).get("faults")
        modes, in_effect = self._sim.start([self.np_random], [faults])
        self._running = True
        info = self._info(modes[0], in_effect[0])
        if self._sim.units is not None:
            info["params"] = dict(self._sim.unit_params[0])  # this episode's unit of the plant
        return self._sim.observation()[0], info

    def step(self, action: Any):
        if not self._running:
            raise RuntimeError("the episode is over (or never began): call reset() first")
        labels = check_labels(action, self.schema)
        result = self._sim.step(labels[None])
        terminated, truncated = bool(result.terminated[0]), bool(result.truncated[0])
        self._running = not (terminated or truncated)
        info = self._info(result.modes[0], result.in_effect[0])
        info["labelled"] = result.labelled[0]
        info["reward_components"] = result.reward_components[0]
        reward = float(result.reward_components[0].sum()) / len(self.schema.components)
        return self._sim.observation()[0], reward, terminated, truncated, info

    def _info(self, modes: np.ndarray, in_effect: np.ndarray) -> dict[str, Any]:
        scenario = self.scenario
        K = self.schema.decision_interval
        return {
            "t": int(self._sim.t[0]) - K,
            "modes": modes,
            "scenario": scenario,
            "active_faults": tuple(s for s, on in zip(scenario, in_effect, strict=False) if on),
        }
