"""The diagnoser protocol, a base class that fills in the optional parts, and env sources.

A diagnoser watches one env episode at a time and labels every component at every step::

    diagnoser.fit(env_source, budget)      # once: learn from simulated data (or do nothing)
    diagnoser.reset()                      # at the start of every episode
    labels = diagnoser.predict(obs)        # every step: one label per component

It reads the plant only through the public :class:`~fdd_envs.core.PlantSchema`, so it works
on any env that keeps the contract. The runner never shows it ``info`` (which holds the truth).
"""

from __future__ import annotations

import json
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

import fdd_envs
from fdd_envs import PlantSchema, schema_of
from fdd_envs.core.schema import schema_from_dict, schema_to_dict

EnvFactory = Callable[..., gym.Env]
EnvSource = "str | EnvFactory | EnvMaker"

#: Seeds from here up are for training data, so they never meet the evaluation seeds 0, 1, ...
TRAIN_SEED_BASE = 1 << 20


@dataclass(frozen=True)
class Budget:
    """How much a diagnoser may spend on training; ``None`` leaves it to the diagnoser."""

    episodes: int | None = None  # simulated training episodes
    seconds: float | None = None  # wall-clock limit

    def __post_init__(self) -> None:
        if self.episodes is not None and (not isinstance(self.episodes, int) or self.episodes < 1):
            raise ValueError(f"Budget.episodes must be a positive integer, got {self.episodes!r}")
        if self.seconds is not None and not self.seconds > 0:
            raise ValueError(f"Budget.seconds must be > 0, got {self.seconds!r}")


@runtime_checkable
class Diagnoser(Protocol):
    """What the benchmark needs of a diagnoser. ``confidence``, ``explain``, ``save`` and
    ``load`` are optional (see :class:`BaseDiagnoser`)."""

    def fit(self, env: EnvSource, budget: Budget | None = None) -> Any: ...

    def reset(self) -> None: ...

    def predict(self, obs: np.ndarray) -> np.ndarray: ...


class EnvMaker:
    """Makes training envs from an env id or a factory, with fixed overrides.

    ``maker(**kwargs)`` gives a single env (call kwargs win over the overrides);
    ``maker.vector(n, **kwargs)`` a batched vector env when the source is a registered id
    with a ``vector_entry_point``, else ``None``.
    """

    def __init__(self, source: EnvSource, **overrides: Any):
        if isinstance(source, EnvMaker):
            overrides = {**source.overrides, **overrides}
            source = source.source
        if isinstance(source, str):
            if source not in gym.registry:
                raise ValueError(f"unknown env id {source!r}; registered fdd envs: {', '.join(fdd_envs.ENV_IDS)}")
        elif not callable(source):
            raise ValueError(f"env must be an env id or a callable returning an env, got {source!r}")
        self.source, self.overrides = source, overrides

    def __call__(self, **kwargs: Any) -> gym.Env:
        config = {**self.overrides, **kwargs}
        if isinstance(self.source, str):
            return gym.make(self.source, disable_env_checker=True, **config)
        return self.source(**config)

    def vector(self, num_envs: int, **kwargs: Any) -> gym.vector.VectorEnv | None:
        if not isinstance(self.source, str) or gym.spec(self.source).vector_entry_point is None:
            return None
        config = {**self.overrides, **kwargs}
        return gym.make_vec(self.source, num_envs=num_envs, vectorization_mode="vector_entry_point", **config)

    @property
    def env_id(self) -> str | None:
        return self.source if isinstance(self.source, str) else None


def check_regular_file(path: Path, what: str) -> Path:
    """``path`` if it is a regular file (a FIFO there would block its read for ever)."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file ({what})") from None
    except OSError as exc:
        raise ValueError(f"{path} cannot be read ({what}): {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        raise ValueError(f"{path} is not a regular file ({what})")
    return path


class BaseDiagnoser:
    """A diagnoser with the optional parts filled in; subclasses implement :meth:`predict`.

    ``fit`` records the plant's schema; ``confidence`` is one-hot on the last labels;
    ``save``/``load`` write the constructor arguments (``config.json``) and the arrays of
    :meth:`get_state` (``state.npz``, read back without unpickling).
    """

    name: ClassVar[str] = ""

    def __init__(self, **params: Any):
        self.params = params
        self.schema: PlantSchema | None = None
        self.last_labels: np.ndarray | None = None

    def fit(self, env: EnvSource, budget: Budget | None = None) -> BaseDiagnoser:
        make = EnvMaker(env)
        probe = make()
        try:
            self.schema = schema_of(probe)
        finally:
            probe.close()
        self.train(make, budget or Budget())
        return self

    def check_int_params(self, lows: dict[str, int]) -> None:
        """Each named parameter must be an integer at least its low bound."""
        for key, low in lows.items():
            value = self.params[key]
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"{key} must be an integer >= {low}, got {value!r}")

    def train(self, make: EnvMaker, budget: Budget) -> None:
        """Learn from envs made by ``make``; the default learns nothing."""

    def reset(self) -> None:
        self.last_labels = None

    def predict(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def confidence(self) -> list[np.ndarray]:
        """Per component, a probability over its labels for the last prediction."""
        if self.last_labels is None or self.schema is None:
            raise RuntimeError("confidence() needs a prediction first")
        return [np.eye(n)[label] for n, label in zip(self.schema.n_labels, self.last_labels, strict=True)]

    def explain(self) -> str:
        """A short reason for the last prediction."""
        return ""

    @property
    def n_components(self) -> int:
        return len(self._schema().components)

    def _schema(self) -> PlantSchema:
        if self.schema is None:
            raise RuntimeError(f"{type(self).__name__} must be fit(env) before use")
        return self.schema

    # Persistence: JSON for the config and schema, npz of plain arrays for the state.
    def get_state(self) -> dict[str, np.ndarray]:
        """Arrays that, with the constructor params, restore the fitted diagnoser."""
        return {}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`get_state`."""

    def save(self, path: str | Path) -> Path:
        """Write the diagnoser to folder ``path`` (``config.json`` and ``state.npz``)."""
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        meta = {
            "class": f"{type(self).__module__}:{type(self).__qualname__}",
            "params": self.params,
            "schema": None if self.schema is None else schema_to_dict(self.schema),
        }
        (folder / "config.json").write_text(json.dumps(meta, indent=2))
        np.savez(folder / "state.npz", **self.get_state())
        return folder

    @classmethod
    def load(cls, path: str | Path) -> BaseDiagnoser:
        """Read a diagnoser written by :meth:`save` (no unpickling)."""
        folder = Path(path)
        try:
            meta = json.loads((folder / "config.json").read_text())
        except FileNotFoundError:
            raise ValueError(f"{folder} holds no saved diagnoser (config.json is missing)") from None
        expected = f"{cls.__module__}:{cls.__qualname__}"
        if meta.get("class") != expected:
            raise ValueError(f"{folder} holds a {meta.get('class')}, not a {expected}")
        diagnoser = cls(**meta["params"])
        if meta.get("schema") is not None:
            diagnoser.schema = schema_from_dict(meta["schema"])
        with np.load(folder / "state.npz", allow_pickle=False) as data:
            diagnoser.set_state({k: data[k] for k in data.files})
        return diagnoser
