"""The diagnoser protocol, a base class that fills in the optional parts, and env sources.

A diagnoser watches one env episode at a time and labels every component at every step::

    diagnoser.fit(env_source, budget)      # once: learn from simulated data (or do nothing)
                                           # env_source: an EnvMaker (what the harness passes),
                                           # an env id or a factory; EnvMaker(env_source) takes
                                           # all three. budget: a Budget (None: the defaults)
    diagnoser.reset()                      # at the start of every episode
    labels = diagnoser.predict(obs)        # every step: one label per component

It reads the plant only through the public :class:`~fdd_envs.core.PlantSchema`, so it works
on any env that keeps the contract. The runner never shows it ``info`` (which holds the truth).
"""

from __future__ import annotations

import hashlib
import json
import stat
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

import fdd_envs
from fdd_envs import PlantSchema, schema_of
from fdd_envs.core.config import check_float
from fdd_envs.core.schema import schema_from_dict, schema_to_dict

EnvFactory = Callable[..., gym.Env]
EnvSource = "str | EnvFactory | EnvMaker"

#: Seeds from here up are for training data, so they never meet the evaluation seeds 0, 1, ...
TRAIN_SEED_BASE = 1 << 20
#: Seeds from here up are the held-out suite's (``fdd-bench suite``): the envs a diagnoser is
#: given to train on (:class:`EnvMaker`) refuse them, so no diagnoser can fit or calibrate on them.
HELD_OUT_SEED_BASE = 1 << 40
#: Modules that diagnoser classes were saved from before they moved (``config.json`` names the
#: class by ``module:Class``): a save from before the move loads.
MOVED_MODULES: dict[str, str] = {
    "agents.sb3": "agents.rl.sb3",
    "agents.intruder": "agents.intruder.diagnoser",
    "agents.cusum": "agents.cusum.diagnoser",
    "agents.pattern": "agents.pattern.diagnoser",
    "agents.model_bank": "agents.bank.diagnoser",
}


def check_training_seed(seed: Any) -> None:
    """Raise if a reset seed (an int, a list of them or ``None``) reaches the held-out range."""
    seeds = seed if isinstance(seed, (list, tuple, np.ndarray)) else [seed]
    held_out = [s for s in seeds if s is not None and int(s) >= HELD_OUT_SEED_BASE]
    if held_out:
        raise ValueError(
            f"training env reset with seed {held_out[0]}: seeds from {HELD_OUT_SEED_BASE} (2**40) up are "
            "the held-out suite's, which no diagnoser may train or calibrate on"
        )


class TrainingEnv(gym.Wrapper):
    """An env for training: it refuses the held-out suite's seeds."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        check_training_seed(seed)
        return self.env.reset(seed=seed, options=options)


class TrainingVectorEnv(gym.vector.VectorWrapper):
    """A vector env for training: it refuses the held-out suite's seeds."""

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None):
        check_training_seed(seed)
        return self.env.reset(seed=seed, options=options)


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
    with a ``vector_entry_point``, else ``None``. Both refuse the held-out seeds
    (:data:`HELD_OUT_SEED_BASE` up).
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
            return TrainingEnv(gym.make(self.source, disable_env_checker=True, **config))
        return TrainingEnv(self.source(**config))

    def vector(self, num_envs: int, **kwargs: Any) -> gym.vector.VectorEnv | None:
        if not isinstance(self.source, str) or gym.spec(self.source).vector_entry_point is None:
            return None
        config = {**self.overrides, **kwargs}
        vec = gym.make_vec(self.source, num_envs=num_envs, vectorization_mode="vector_entry_point", **config)
        return TrainingVectorEnv(vec)

    @property
    def env_id(self) -> str | None:
        return self.source if isinstance(self.source, str) else None

    def spread(self, params_spread: float) -> EnvMaker | None:
        """A maker of plant units drawn within ``params_spread``, or ``None`` when the plant
        declares no parameters that vary (probed once: the error comes at make time)."""
        maker = EnvMaker(self, params_spread=params_spread)
        try:
            maker().close()
        except ValueError as exc:
            if "params_spread" not in str(exc):
                raise
            return None
        return maker

    def config(self) -> dict[str, Any]:
        """The env's resolved configuration (``unwrapped.config``)."""
        env = self()
        try:
            return dict(env.unwrapped.config)
        finally:
            env.close()


def check_ints(values: dict[str, Any], lows: dict[str, int]) -> None:
    """Each named value must be an integer (not a bool) at least its low bound."""
    for key, low in lows.items():
        value = values[key]
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ValueError(f"{key} must be an integer >= {low}, got {value!r}")


def check_floats(
    values: dict[str, Any], bounds: dict[str, tuple[float | None, float | None]], optional: tuple[str, ...] = ()
) -> None:
    """Each named value must be a finite number in ``[low, high]`` (or ``None``, for ``optional``);
    not text, as the integers are not: a diagnoser keeps its parameters as given, and the number
    in ``"0.2"`` would pass here only to fail where it is used (in a compiled kernel, deep in a fit)."""
    for key, (low, high) in bounds.items():
        if values[key] is None and key in optional:
            continue
        if isinstance(values[key], str):
            raise ValueError(f"{key} must be a number, got {values[key]!r}")
        check_float(key, values[key], low, high)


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
        check_ints(self.params, lows)

    def check_float_params(
        self, bounds: dict[str, tuple[float | None, float | None]], optional: tuple[str, ...] = ()
    ) -> None:
        """Each named parameter must be a finite number in ``[low, high]`` (or ``None``, for ``optional``)."""
        check_floats(self.params, bounds, optional)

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
    #: State arrays that may hold +-inf (bounds that are off), by the end of their names.
    UNBOUNDED_STATE: ClassVar[tuple[str, ...]] = ()

    def get_state(self) -> dict[str, np.ndarray]:
        """Arrays that, with the constructor params, restore the fitted diagnoser."""
        return {}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`get_state` (``load`` has checked the arrays against the saved layout)."""

    def save(self, path: str | Path) -> Path:
        """Write the diagnoser to folder ``path`` (``config.json`` and ``state.npz``)."""
        if self.schema is None:
            raise RuntimeError(
                f"{type(self).__name__} has no schema to save: fit it first (a fit() of its own must "
                "call super().fit(env, budget) or set self.schema)"
            )
        state = {k: np.asarray(v) for k, v in self.get_state().items()}
        schema = schema_to_dict(self.schema)
        meta = {
            "class": f"{type(self).__module__}:{type(self).__qualname__}",
            "params": self.params,
            "schema": schema,
            "schema_sha256": _digest(schema),
            "state": {k: {"shape": list(v.shape), "dtype": v.dtype.str} for k, v in state.items()},
        }
        try:
            text = json.dumps(meta, indent=2, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{type(self).__name__}: its params cannot be saved as JSON ({exc})") from None
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "config.json").write_text(text)
        np.savez(folder / "state.npz", **state)
        return folder

    @classmethod
    def load(cls, path: str | Path) -> BaseDiagnoser:
        """Read a diagnoser written by :meth:`save`: nothing is unpickled, and everything is
        checked (the class, the params, the schema, every array of the saved layout, its shape
        and dtype, finite values); a bad file is one ``ValueError`` naming it and the key."""
        folder = Path(path)
        config = folder / "config.json"
        meta = read_config(folder)
        expected = f"{cls.__module__}:{cls.__qualname__}"
        if current_class_path(meta.get("class")) != expected:
            raise ValueError(f"{folder} holds a {meta.get('class')}, not a {expected}")
        params = meta.get("params")
        if not isinstance(params, dict):
            raise ValueError(f"{config}: 'params' must be an object of constructor arguments, got {params!r}")
        try:
            diagnoser = cls(**params)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{config}: 'params' do not make a {cls.__name__}: {exc}") from None
        if meta.get("schema") is None:
            raise ValueError(f"{config}: 'schema' is missing: the diagnoser was saved unfitted")
        try:
            diagnoser.schema = schema_from_dict(meta["schema"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            what = f"has no {exc}" if isinstance(exc, KeyError) else f"is not valid: {exc}"
            raise ValueError(f"{config}: the saved 'schema' {what}") from None
        if "schema_sha256" in meta and meta["schema_sha256"] != _digest(meta["schema"]):
            # a full scale or a fault range edited by hand would be trusted silently (and score 0%)
            raise ValueError(
                f"{config}: the saved 'schema' was changed after saving (its schema_sha256 does not match)"
            )
        state = read_state(folder / "state.npz", meta.get("state"), cls.UNBOUNDED_STATE)
        try:
            diagnoser.set_state(state)
        except KeyError as exc:
            raise ValueError(f"{folder / 'state.npz'}: array {exc} is missing") from None
        except (ValueError, TypeError, IndexError, RuntimeError) as exc:
            text = " ".join(str(exc).split())
            raise ValueError(f"{folder / 'state.npz'}: the arrays do not fit a {cls.__name__}: {text}") from None
        return diagnoser


def current_class_path(saved: Any) -> Any:
    """A saved ``module:Class`` under its module's current name (see :data:`MOVED_MODULES`)."""
    if not isinstance(saved, str):
        return saved
    module, sep, name = saved.partition(":")
    return f"{MOVED_MODULES.get(module, module)}{sep}{name}"


def read_config(folder: Path) -> dict[str, Any]:
    """``config.json`` of a saved diagnoser as a dict; JSON's NaN and Infinity are refused."""
    config = folder / "config.json"
    if not config.exists() and not config.is_symlink():
        raise ValueError(f"{folder} holds no saved diagnoser (config.json is missing)")
    check_regular_file(config, "a saved diagnoser's config")

    def refuse(constant: str) -> None:
        raise ValueError(f"a non-finite number {constant}")

    try:
        meta = json.loads(config.read_text(), parse_constant=refuse)
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise ValueError(f"{config} is not valid JSON: {_one_line(exc)}") from None
    except OSError as exc:
        raise ValueError(f"{config} cannot be read: {exc.strerror or exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{config} must hold a JSON object, got {type(meta).__name__}")
    return meta


def read_state(file: Path, layout: Any, unbounded: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The arrays of ``state.npz`` (no pickles), checked against ``layout`` (the keys, shapes and
    dtypes ``save`` recorded; older saves have none) and for NaN (and inf, but in ``unbounded``)."""
    check_regular_file(file, "a saved diagnoser's state")
    if not zipfile.is_zipfile(file):
        raise ValueError(f"{file} cannot be read: not an npz archive")
    state: dict[str, np.ndarray] = {}
    key = ""
    try:
        with np.load(file, allow_pickle=False) as data:
            for key in data.files:
                state[key] = data[key]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        where = f" (array {key!r})" if key else ""
        raise ValueError(f"{file} cannot be read{where}: {_one_line(exc)}") from None
    if layout is not None:
        if not isinstance(layout, dict) or not all(isinstance(v, dict) for v in layout.values()):
            raise ValueError(f"{file.with_name('config.json')}: 'state' must map array names to shape and dtype")
        for key, spec in layout.items():
            if key not in state:
                raise ValueError(f"{file}: array {key!r} is missing")
            shape, dtype = tuple(spec.get("shape", ())), str(spec.get("dtype", ""))
            if state[key].shape != shape or state[key].dtype.str != dtype:
                raise ValueError(
                    f"{file}: array {key!r} is {state[key].dtype.str} {state[key].shape}, saved as {dtype} {shape}"
                )
        extra = sorted(set(state) - set(layout))
        if extra:
            raise ValueError(f"{file}: arrays {extra} were not saved with it")
    for key, value in state.items():
        if value.dtype.kind not in "biufcUS":
            raise ValueError(f"{file}: array {key!r} is of dtype {value.dtype}, not numbers or text")
        if value.dtype.kind in "fc":
            bad = np.isnan(value) if key.endswith(unbounded) else ~np.isfinite(value)
            if bad.any():
                raise ValueError(f"{file}: array {key!r} holds non-finite values")
    return state


def _digest(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
