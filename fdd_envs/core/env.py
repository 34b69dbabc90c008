"""``FaultEnv``: the Gymnasium env of a sampled plant with injected faults.

A plant module subclasses it with ``plant_cls`` set and its docstring in Gymnasium's format;
the episode engine (:mod:`fdd_envs.core.simulation`) does the rest.
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fdd_envs.core.ahead import Ahead
from fdd_envs.core.plant import Plant
from fdd_envs.core.schema import Component, PlantSchema, Signal
from fdd_envs.core.simulation import Simulation, build

RESET_OPTIONS = ("faults",)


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
    """Base of the sampled-plant envs; see a plant's env for the full documentation.

    The episode is simulated ahead of the steps (:class:`~fdd_envs.core.ahead.Ahead`): the
    labels do not act on the plant, so a step only scores them and shows the next window.
    """

    def __init__(self, render_mode: str | None = None, **config: Any):
        self.observation_space, self.action_space = self._setup(render_mode, config, 1)
        # A render draws the plant's state after each decision: keep them all then.
        self._ahead = Ahead(self._sim, keep_states=render_mode is not None)
        self._shape, self._nvec = (len(self.schema.components),), self.schema.n_labels
        self._running = False

    @property
    def scenario(self):
        """The resolved faults of the current episode."""
        return self._sim.scenarios[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        faults = check_reset_options(options).get("faults")
        obs, modes, active = self._ahead.start(self.np_random, faults)
        self._running = True
        info = self._info(modes, active)
        if self._sim.units is not None:
            info["params"] = dict(self._sim.unit_params[0])  # this episode's unit of the plant
        return obs, info

    def step(self, action: Any):
        if not self._running:
            raise RuntimeError("the episode is over (or never began): call reset() first")
        # The common action, an int64 array of the right shape, checked as Python ints.
        if type(action) is np.ndarray and action.dtype == np.int64 and action.shape == self._shape:
            labels = action.tolist()
            if min(labels) < 0 or any(map(operator.ge, labels, self._nvec)):
                labels = check_labels(action, self.schema).tolist()  # raises
        else:
            labels = check_labels(action, self.schema).tolist()
        obs, reward, components, terminated, truncated, modes, active, labelled = self._ahead.step(labels)
        self._running = not (terminated or truncated)
        info = self._info(modes, active)
        info["labelled"] = labelled
        info["reward_components"] = components
        if self.render_mode is not None:
            self._stepped(action, obs, info)
        return obs, reward, terminated, truncated, info

    def _info(self, modes: np.ndarray, active: tuple) -> dict[str, Any]:
        """The info of the window shown: its truth ``(K, C)`` and the faults on in it."""
        return {
            "t": self._ahead.t - self.schema.decision_interval,
            "modes": modes,
            "scenario": self._sim.scenarios[0],
            "active_faults": active,
        }

    def _stepped(self, action: Any, obs: np.ndarray, info: dict[str, Any]) -> None:
        """After a step, with a render mode: what the frames need of it (nothing here)."""
