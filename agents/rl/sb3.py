"""Reinforcement-learning diagnosers: stable-baselines3 policies trained on the env's reward.

The env's action is the diagnosis and its reward the per-component agreement with the truth,
so a policy learns to diagnose from the reward alone. The pieces:

- :class:`WindowEncoder` and :class:`EncodedObservation`: the observation the policy sees, flat and
  scaled: ``"raw"`` is the window of signals divided by each signal's full scale;
  ``"residuals"`` adds, per component output, a residual in noise units from a
  :class:`~agents.rl.residual_models.ResidualModel` (ARX models fitted on fault-free runs), compressed by ``arcsinh``, beside the scaled window (a gain fault's residual grows with the
  signal level, so the policy needs both to tell a gain from a bias); with ``evidence_window``, also
  each fault's fits from its best onset over that many samples (a fault's evidence summed since it
  began, which a policy learns poorly to add up from a window of residuals); with ``bank_evidence``,
  a fault model bank's fits over the episode so far (:mod:`agents.rl.bank_evidence`), which weigh each
  fault against what healthy units of the plant's spread reach.
- :class:`SystemStateActions`: a ``Discrete`` action over the collected system states
  (``schema.system_states``: healthy, then every single fault) mapped to per-component labels
  with ``schema.state_labels``, for DQN (which needs a ``Discrete`` action). It cannot say
  ``unknown`` nor two faults at once.
- :class:`Sb3Diagnoser`: trains PPO or A2C on the ``MultiDiscrete`` labels, or DQN on the
  system states, through SB3 vec envs; saved as the usual ``config.json`` + ``state.npz`` plus
  SB3's own ``policy.zip``; :func:`load_policy` reads it back for ``--agent sb3:PATH`` from the
  weights alone (:func:`read_policy`: nothing in the archive is unpickled).

Why ``gamma = 0`` by default: a label does not act on the plant, so the future observations and
rewards do not depend on it; the discounted future return only adds variance to each action's
credit (a contextual bandit). History comes from the observation window instead: the policy
decides every ``decision_interval`` samples on the last ``window`` samples.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.lib.stride_tricks import sliding_window_view

from agents.bank.diagnoser import ModelBankDiagnoser
from agents.base import (
    TRAIN_SEED_BASE,
    BaseDiagnoser,
    Budget,
    EnvMaker,
    EnvSource,
    check_regular_file,
    current_class_path,
    read_config,
)
from agents.common.confirm import Confirmer
from agents.common.onset_fits import compress
from agents.rl.bank_evidence import BankEvidence, EvidenceStream
from agents.rl.residual_models import ArxResiduals, ResidualModel
from fdd_envs import PlantSchema, schema_of
from fdd_envs.core.schema import check_same_plant

OBSERVATIONS = ("raw", "residuals")
#: The state arrays of ``bank_evidence``'s bank, beside the residual model's.
BANK_PREFIX = "bank_"
ALGORITHMS = ("ppo", "a2c", "dqn")
VEC_ENVS = ("fault", "dummy", "subproc")
#: The training distribution of the policies (the env's ``random_faults``): a fault in 70% of
#: the episodes, of half to three times the default deviation, either side of no fault.
TRAIN_FAULTS: dict[str, Any] = {
    "p_healthy": 0.3,
    "magnitude_scale": (0.5, 3.0),
    "both_directions": True,
    "profiles": ("abrupt", "incipient", "intermittent"),
    "duration": "auto",  # from two decisions to the episode's end
}

#: Seeds for validation during training: apart from training (TRAIN_SEED_BASE up) and evaluation (0..N-1).
VALIDATION_SEED_BASE = TRAIN_SEED_BASE // 2

#: Per-algorithm defaults (SB3 names); ``algo_kwargs`` overrides them.
ALGO_DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 256, "batch_size": 256, "n_epochs": 10, "learning_rate": 1e-3, "ent_coef": 0.01},
    "a2c": {"n_steps": 8, "learning_rate": 7e-4, "ent_coef": 0.01},
    "dqn": {
        "learning_rate": 5e-4,
        "buffer_size": 100_000,
        "learning_starts": 2_000,
        "batch_size": 128,
        "train_freq": 4,
        "target_update_interval": 2_000,
        "exploration_fraction": 0.3,
        "exploration_final_eps": 0.02,
    },
}


class WindowEncoder:
    """A window of signals ``(W, S)`` -> the flat float32 vector the policy sees.

    With ``evidence_window`` (and a residual model that has ``evidence_batch``) the vector also
    holds the model's fault fits over the last ``evidence_window`` samples (see
    :meth:`~agents.rl.residual_models.ArxResiduals.evidence_batch`); the per-sample part reads the
    last ``window`` of them. :attr:`span` is the samples it needs.

    With ``bank`` it also holds a fault model bank's evidence, which depends on the whole episode
    so far, not on the window: the encoder then keeps one stream per env copy (:meth:`start` at
    an episode's start, :meth:`restart` for one copy), and every window it encodes brings the
    stream its last ``new`` samples (the env's decision interval: each observation, the reset's
    too, adds that many).
    """

    def __init__(
        self,
        schema: PlantSchema,
        window: int,
        residual_model: ResidualModel | None = None,
        evidence_window: int = 0,
        bank: BankEvidence | None = None,
        new: int = 1,
    ):
        self.window = window
        self.evidence_window = evidence_window
        if self.evidence_window and not hasattr(residual_model, "evidence_batch"):
            raise ValueError(f"evidence_window needs a residual model with evidence_batch, {residual_model!r} has none")
        self.scale = np.array([s.full_scale for s in schema.signals])
        self.residual_model = residual_model
        self.bank, self.new = bank, new
        self._streams: list[EvidenceStream] = []
        per_row = len(schema.signals) + (residual_model.n_residuals if residual_model else 0)
        extra = (residual_model.n_evidence if self.evidence_window else 0) + (bank.n_evidence if bank else 0)
        self.space = spaces.Box(-np.inf, np.inf, (window * per_row + extra,), np.float32)

    def start(self, n: int) -> None:
        """``n`` env copies start an episode (the bank's streams afresh; nothing without a bank)."""
        self._streams = [self.bank.stream() for _ in range(n)] if self.bank is not None else []

    def restart(self, copy: int) -> None:
        """Copy ``copy`` starts its next episode."""
        if self.bank is not None:
            self._streams[copy] = self.bank.stream()

    def feed(self, new: np.ndarray, copies: Sequence[int] | None = None) -> np.ndarray:
        """The next samples ``new (m, k, S)`` of ``copies`` (default ``0 .. m-1``) into their bank
        streams -> each one's evidence after them ``(m, n_evidence)``."""
        if self.bank is None:
            return np.zeros((len(new), 0))
        if not self._streams:
            raise RuntimeError("WindowEncoder with a bank: start(n) its streams at the episode's start first")
        copies = range(len(new)) if copies is None else copies
        return np.stack([self._streams[c].push(w) for c, w in zip(copies, new, strict=True)])

    @property
    def span(self) -> int:
        return max(self.window, self.evidence_window)

    def __call__(self, window: np.ndarray) -> np.ndarray:
        return self.batch(np.asarray(window)[None])[0]

    def batch(
        self, windows: np.ndarray, copies: Sequence[int] | None = None, bank_rows: np.ndarray | None = None
    ) -> np.ndarray:
        """Windows ``(n, W', S)`` -> ``(n, D)``: every copy of a vector env in one pass (with a
        bank, the windows of ``copies``, fed to their streams; or, given, the bank's evidence
        ``bank_rows (n, n_evidence)`` instead, a stream's whole episode already computed)."""
        long = np.asarray(windows, np.float64)
        if long.shape[1] < self.span:
            raise ValueError(f"windows of {long.shape[1]} samples, the encoder reads {self.span}")
        windows = long[:, -self.window :]
        parts = [windows / self.scale]
        if self.residual_model is not None:
            batch = getattr(self.residual_model, "residuals_batch", None)  # optional (see ResidualModel)
            r = batch(windows) if batch is not None else np.stack([self.residual_model.residuals(w) for w in windows])
            # Residuals span 1 to ~1000 noise units: arcsinh keeps the sign and every scale in view
            # without a large fault swamping the input layer (2 at 4 sigma, 6 at 200 sigma, /3).
            parts.insert(0, np.arcsinh(np.nan_to_num(r, nan=0.0)) / 3.0)
        flat = np.concatenate(parts, axis=2).reshape(len(windows), -1)
        if self.evidence_window:
            evidence = compress(self.residual_model.evidence_batch(long[:, -self.evidence_window :]))
            flat = np.concatenate([evidence, flat], axis=1)
        if self.bank is not None:
            rows = self.feed(long[:, -self.new :], copies) if bank_rows is None else bank_rows
            flat = np.concatenate([rows, flat], axis=1)
        return flat.astype(np.float32)


class EncodedObservation(gym.ObservationWrapper):
    """The env's observation window through a :class:`WindowEncoder`."""

    def __init__(self, env: gym.Env, encoder: WindowEncoder):
        super().__init__(env)
        if env.observation_space.shape[0] < encoder.span:
            raise ValueError(f"env window {env.observation_space.shape[0]} < encoder window {encoder.span}")
        self.encoder = encoder
        self.observation_space = encoder.space

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        self.encoder.start(1)
        return super().reset(**kwargs)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return self.encoder(observation)


def state_table(schema: PlantSchema) -> np.ndarray:
    """``(n_states, C)``: the per-component labels of every system state."""
    return np.stack([schema.state_labels(s) for s in range(len(schema.system_states))])


class SystemStateActions(gym.ActionWrapper):
    """``Discrete(n_states)`` over ``schema.system_states`` -> per-component labels.

    State 0 labels every component healthy; state ``s`` labels one component with one fault
    mode (``schema.state_labels(s)``). The collected view of the dissertation's chapter 4: one fault at
    a time, no ``unknown``.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.table = state_table(schema_of(env))
        self.action_space = spaces.Discrete(len(self.table))

    def action(self, action: Any) -> np.ndarray:
        return self.table[int(action)]


def _stop_after(seconds: float) -> Any:
    """An SB3 callback that ends training after ``seconds`` of wall time (``Budget.seconds``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAfter(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < seconds

    return StopAfter()


def _check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")


def healthy_in_warmup(labels: np.ndarray, last: np.ndarray, K: int, warmup: int) -> np.ndarray:
    """Labels ``(n, C)`` of decisions after samples ``last (n,)``, healthy where all they label
    (sample ``last`` to ``last + K - 1``) is in the env's warm-up: the reward never scores it, so a
    policy has learnt nothing there, and what it said would carry through ``confirm`` into the
    scored samples."""
    out = np.array(labels, np.int64)
    out[np.asarray(last) + K <= warmup] = 0
    return out


class Sb3Diagnoser(BaseDiagnoser):
    """A stable-baselines3 policy as a diagnoser.

    Args:
        algorithm: ``ppo``, ``a2c`` (MultiDiscrete labels) or ``dqn`` (Discrete system states).
        observation: ``raw`` or ``residuals`` (see the module docstring).
        decision_interval: samples per training decision (the training env's K).
        window: samples the policy sees sample by sample (>= K).
        evidence_window: with ``residuals``, samples over which each fault's fits from its best
            onset are added to the observation (0: none); the training env's window is the
            larger of the two.
        bank_evidence: settings of a fault model bank (:class:`~agents.bank.diagnoser.ModelBankDiagnoser`'s,
            ``decision="band"``) trained first, whose fits over the episode so far are added to
            the observation (:mod:`agents.rl.bank_evidence`); ``None``: none.
        hold_labels: on an env of a finer decision interval, act every ``decision_interval``
            samples as in training and hold the label between (False: act at every decision,
            where a policy's rare flip shows as often as it is asked).
        confirm: the policy's decisions in a row that must name a fault before a component's alarm
            starts, and name none before it ends (:mod:`agents.common.confirm`; 1: every label as it
            is); with ``hold_labels``, the decisions it acts on (one every ``decision_interval``
            samples). :meth:`confidence` and :meth:`explain` give the policy's own probabilities.
        timesteps: training decisions in all (over the vec env copies).
        n_envs: env copies stepped together.
        gamma: discount (0: a label does not act on the plant).
        reward: the training env's ``reward`` config (``false_alarm``, ``missed``), ``None``: the env's.
        net_arch: hidden layer sizes of the policy (and value) network.
        residual_episodes: fault-free runs to fit the residual models on.
        arx_na, arx_nb: ARX output and input lags of the residual models.
        algo_kwargs: further SB3 arguments (override :data:`ALGO_DEFAULTS`).
        vec_env: ``fault`` (the env's own numpy-batched vector env through
            :class:`~agents.rl.vec_env.FaultVecEnvAdapter`; ``dummy`` if the env has none), ``dummy``
            (SB3's, one Python env per copy) or ``subproc`` (one process per copy).
        torch_threads: torch threads while training (1 is fastest for these small networks).
        train_faults: the training env's ``random_faults`` (default :data:`TRAIN_FAULTS`: sizes
            from half to three times the default deviation, both directions, every profile,
            onsets anywhere, durations from a few decisions to the episode's end).
        train_nominal: the share of the training env copies that run the nominal plant, the others
            units within ``train_spread`` (0: all of them; a policy that never saw the nominal
            plant, where the residuals are smallest, may take it for none it knows).
        train_spread: the training env's ``params_spread``: the policy learns from units of the
            plant within this tolerance (0: the nominal plant only).
        seed: seed of the policy and offset of the training seeds.

    It decides on its own buffer of the last ``window`` samples, so it runs on an env of any
    decision interval (at K = 1 it decides every sample). A diagnoser read by :meth:`load`
    is trained: its ``fit`` only checks that the env is the same plant.
    """

    name = "sb3"

    def __init__(
        self,
        algorithm: str = "ppo",
        observation: str = "raw",
        decision_interval: int = 10,
        window: int = 40,
        evidence_window: int = 0,
        bank_evidence: dict[str, Any] | None = None,
        hold_labels: bool = False,
        confirm: int = 1,
        timesteps: int = 200_000,
        n_envs: int = 8,
        gamma: float = 0.0,
        reward: dict[str, float] | None = None,
        net_arch: tuple[int, ...] | list[int] = (64, 64),
        residual_episodes: int = 20,
        arx_na: int = 2,
        arx_nb: int = 2,
        algo_kwargs: dict[str, Any] | None = None,
        vec_env: str = "fault",
        torch_threads: int = 1,
        train_faults: dict[str, Any] | None = None,
        train_nominal: float = 0.0,
        train_spread: float = 0.05,
        seed: int = 0,
    ):
        super().__init__(
            algorithm=algorithm, observation=observation, decision_interval=decision_interval, window=window,
            evidence_window=evidence_window, bank_evidence=bank_evidence, hold_labels=hold_labels, confirm=confirm, timesteps=timesteps, n_envs=n_envs, gamma=gamma,
            reward=reward, net_arch=list(net_arch),
            residual_episodes=residual_episodes, arx_na=arx_na, arx_nb=arx_nb, algo_kwargs=algo_kwargs,
            vec_env=vec_env, torch_threads=torch_threads,
            train_faults=dict(TRAIN_FAULTS if train_faults is None else train_faults), train_nominal=train_nominal, train_spread=train_spread, seed=seed,
        )  # fmt: skip
        if not (isinstance(train_spread, (int, float)) and 0 <= train_spread <= 0.5):
            raise ValueError(f"train_spread must be in [0, 0.5], got {train_spread!r}")
        if not (
            isinstance(train_nominal, (int, float)) and not isinstance(train_nominal, bool) and 0 <= train_nominal <= 1
        ):
            raise ValueError(f"train_nominal must be a share in [0, 1], got {train_nominal!r}")
        _check_choice("algorithm", algorithm, ALGORITHMS)
        _check_choice("observation", observation, OBSERVATIONS)
        _check_choice("vec_env", vec_env, VEC_ENVS)
        for key in (
            "decision_interval",
            "window",
            "confirm",
            "timesteps",
            "n_envs",
            "residual_episodes",
            "torch_threads",
        ):
            value = self.params[key]
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{key} must be a positive integer, got {value!r}")
        if not isinstance(evidence_window, int) or isinstance(evidence_window, bool) or evidence_window < 0:
            raise ValueError(f"evidence_window must be a non-negative integer, got {evidence_window!r}")
        if evidence_window and observation != "residuals":
            raise ValueError(f"evidence_window needs observation='residuals', got observation={observation!r}")
        if not isinstance(hold_labels, bool):
            raise ValueError(f"hold_labels must be True or False, got {hold_labels!r}")
        if 0 < evidence_window <= max(arx_na, arx_nb):
            raise ValueError(
                f"evidence_window must be 0 or more than the ARX lags ({max(arx_na, arx_nb)}), got {evidence_window}"
            )
        if window < decision_interval:
            raise ValueError(f"window must be >= decision_interval {decision_interval}, got {window}")
        self.check_float_params({"gamma": (0, 1)})
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        if not net_arch or not all(isinstance(n, int) and n > 0 for n in net_arch):
            raise ValueError(f"net_arch must be positive layer sizes, got {net_arch!r}")
        if bank_evidence is not None:
            if not isinstance(bank_evidence, dict):
                raise ValueError(f"bank_evidence must be a dict of bank settings or None, got {bank_evidence!r}")
            if bank_evidence.get("decision", "band") != "band":
                raise ValueError(f"bank_evidence needs the bank's decision 'band', got {bank_evidence['decision']!r}")
            _bank(bank_evidence)  # its settings checked now, not after the residual models' fit
        if algo_kwargs is not None and not isinstance(algo_kwargs, dict):
            raise ValueError(f"algo_kwargs must be a dict of {algorithm} arguments, got {algo_kwargs!r}")
        self.model: Any = None
        self.residual_model: ResidualModel | None = None
        self.bank: BankEvidence | None = None
        self.loaded = False
        self._callback: Any = None
        self._buffer: np.ndarray | None = None

    # -- training ---------------------------------------------------------------------------
    def fit(self, env: EnvSource, budget: Budget | None = None, callback: Any = None) -> Sb3Diagnoser:
        """Train (``callback``: extra SB3 callbacks), or for a loaded policy check the plant."""
        if not self.loaded:
            self._callback = callback
            return super().fit(env, budget)
        probe = EnvMaker(env)()
        try:
            self.attach(schema_of(probe))
        finally:
            probe.close()
        return self

    def attach(self, schema: PlantSchema) -> None:
        """Run on envs of ``schema``: the same plant at any decision interval and window."""
        saved = replace(self._schema(), decision_interval=schema.decision_interval, window=schema.window)
        check_same_plant(saved, schema, "the SB3 policy")
        self.schema = schema

    def train(self, make: EnvMaker, budget: Budget) -> None:
        import torch

        schema, p = self._schema(), self.params
        timesteps = p["timesteps"]
        if budget.episodes is not None:
            timesteps = budget.episodes * (schema.episode_length // p["decision_interval"])
        base = TRAIN_SEED_BASE + 1000 * p["seed"]
        if p["observation"] == "residuals":
            model = ArxResiduals(schema, p["arx_na"], p["arx_nb"])
            self.residual_model = model.fit(make, range(base, base + p["residual_episodes"]))
        if p["bank_evidence"] is not None:
            self.bank = BankEvidence(_bank(p["bank_evidence"]).fit(make))
        callbacks = [] if self._callback is None else [self._callback]
        if budget.seconds is not None:
            callbacks.append(_stop_after(budget.seconds))
        threads = torch.get_num_threads()
        torch.set_num_threads(p["torch_threads"])
        vec = self.make_vec_env(make, p["n_envs"], base + p["residual_episodes"])
        try:
            self.model = self._new_model(vec)
            self.model.learn(timesteps, callback=callbacks or None)
        finally:
            vec.close()
            torch.set_num_threads(threads)
        # What only training reads goes: a trained diagnoser is pickled to the process backend's
        # workers with every task, an SB3 vec env wrapper does not pickle, and DQN's replay buffer
        # (a million transitions by default) made that pickle hundreds of MB.
        self.model.env = None
        for buffer in ("replay_buffer", "rollout_buffer"):
            if hasattr(self.model, buffer):
                setattr(self.model, buffer, None)

    def training_distribution(self) -> dict[str, Any]:
        """Env config of what the training envs draw: ``random_faults`` and ``params_spread``."""
        p = self.params
        faults = dict(p["train_faults"])
        if faults.get("duration", "auto") == "auto":
            T = self._schema().episode_length
            faults["duration"] = (min(T, 2 * p["decision_interval"]), T)
        return {"random_faults": faults} | ({"params_spread": p["train_spread"]} if p["train_spread"] > 0 else {})

    def training_overrides(self) -> dict[str, Any]:
        """Env config of training as the policy sees it: this diagnoser's K and window (and
        reward, if given)."""
        p = self.params
        out: dict[str, Any] = {"decision_interval": p["decision_interval"], "window": self.span}
        if p["reward"] is not None:
            out["reward"] = dict(p["reward"])
        return out

    def wrap(self, env: gym.Env) -> gym.Env:
        """An env as the policy sees it (encoded observation; system-state actions for DQN)."""
        env = EncodedObservation(env, self.encoder(self.params["decision_interval"]))
        return SystemStateActions(env) if self.params["algorithm"] == "dqn" else env

    def make_vec_env(self, make: EnvMaker, n: int, seed: int):
        """``n`` wrapped training envs in an SB3 vec env, copy i seeded ``seed + i``."""
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

        from agents.rl.vec_env import EncodedVecEnv, FaultVecEnvAdapter

        train_make = EnvMaker(make, **self.training_overrides(), **self.training_distribution())
        nominal = round(n * self.params["train_nominal"]) if self.params["train_spread"] > 0 else 0
        # The first copies run the nominal plant, the others units of the spread.
        makers = [(EnvMaker(train_make, params_spread=0.0), nominal), (train_make, n - nominal)]
        makers = [(m, k) for m, k in makers if k]
        kind = self.params["vec_env"]
        batched = [m.vector(k) for m, k in makers] if kind == "fault" else [None]
        encoder = self.encoder(self.params["decision_interval"])
        each = [m for m, k in makers for _ in range(k)]
        if all(b is not None for b in batched):
            table = state_table(self._schema()) if self.params["algorithm"] == "dqn" else None
            vec = FaultVecEnvAdapter(batched, encoder, encoder.space, table)
        elif kind == "subproc":  # each worker encodes its own copy's windows, in parallel
            vec = SubprocVecEnv([partial(_wrapped, self, m) for m in each])
        else:
            vec = EncodedVecEnv(DummyVecEnv([partial(_labelled, self, m) for m in each]), encoder, encoder.space)
        vec.seed(seed)
        return vec

    def _new_model(self, vec: Any) -> Any:
        from stable_baselines3.common.logger import Logger

        p = self.params
        kwargs = {**ALGO_DEFAULTS[p["algorithm"]], **(p["algo_kwargs"] or {}), "gamma": p["gamma"]}
        try:
            model = _algorithm(p["algorithm"])(
                "MlpPolicy",
                vec,
                policy_kwargs={"net_arch": list(p["net_arch"])},
                seed=p["seed"],
                device="cpu",
                verbose=0,
                **kwargs,
            )
        except TypeError as exc:
            raise ValueError(f"algo_kwargs {p['algo_kwargs']} do not suit {p['algorithm']}: {exc}") from None
        # SB3's default logger makes a folder in the temp dir at every learn(), even writing nothing.
        model.set_logger(Logger(folder=None, output_formats=[]))
        return model

    def encoder(self, new: int = 1) -> WindowEncoder:
        """The policy's encoder, on observations that each add ``new`` samples (the env's interval)."""
        p = self.params
        return WindowEncoder(self._schema(), p["window"], self.residual_model, p["evidence_window"], self.bank, new)

    @property
    def span(self) -> int:
        """Samples a decision reads: the window, or the evidence's if longer."""
        return max(self.params["window"], self.params["evidence_window"])

    # -- diagnosis --------------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        self._buffer = None
        self._encoder = self.encoder(self._schema().decision_interval)
        self._encoder.start(1)
        self._x: np.ndarray | None = None
        self._seen = 0  # samples seen this episode
        self._acted = 0  # training-interval decisions acted on (hold_labels)
        self._confirm = Confirmer(self.params["confirm"], len(self._schema().components))

    def predict(self, obs: np.ndarray) -> np.ndarray:
        if self.model is None:
            raise RuntimeError("Sb3Diagnoser must be fit (or loaded) before predict")
        K = self._schema().decision_interval
        new = np.asarray(obs, np.float64)[-K:]
        if self._buffer is None:  # as the env does: before the first sample, the plant was as at it
            self._buffer = np.repeat(new[:1], self.span, axis=0)
        self._buffer = np.vstack([self._buffer, new])[-self.span :]
        self._seen += K
        if self.params["hold_labels"]:
            grid = self._seen // self.params["decision_interval"]
            if grid == self._acted:  # no decision of the training interval in these samples
                self._encoder.feed(self._buffer[None, -K:])  # the bank's streams see every sample
                held = np.zeros(len(self._schema().components), np.int64) if self._x is None else self.last_labels
                self.last_labels = held.copy()
                return held.copy()
            self._acted = grid
        self._x = self._encoder(self._buffer)
        action, _ = self.model.predict(self._x, deterministic=True)
        labels = np.asarray(action, np.int64).reshape(-1)
        if self.params["algorithm"] == "dqn":
            labels = self._schema().state_labels(int(labels[0]))
        labels = healthy_in_warmup(labels[None], np.array([self._seen - 1]), K, self._schema().warmup)[0]
        self.last_labels = self._confirm.push(labels)
        return self.last_labels.copy()

    def predict_episode(self, signals: np.ndarray) -> np.ndarray:
        """The labels step-by-step :meth:`predict` gives over an episode ``signals (T, S)``, one row
        per decision (and its state after the last one): every decision's window through the
        encoder and the policy as one batch, not a policy call per decision."""
        if self.model is None:
            raise RuntimeError("Sb3Diagnoser must be fit (or loaded) before predict_episode")
        self.reset()
        schema, W = self._schema(), self.span
        K = schema.decision_interval
        signals = np.asarray(signals, np.float64)
        n = len(signals) // K
        if n == 0:
            return np.zeros((0, len(schema.components)), np.int64)
        # The buffer predict keeps: the first sample W times (as the env pads), then every sample.
        padded = np.vstack([np.repeat(signals[:1], W, axis=0), signals[: n * K]])
        starts = (np.arange(n) + 1) * K  # decision b sees padded[starts[b] : starts[b] + W]
        acts = np.arange(n)  # the decisions the policy acts on
        if self.params["hold_labels"]:
            grid = starts // self.params["decision_interval"]
            acts = np.flatnonzero(np.diff(grid, prepend=0) > 0)
            self._acted = int(grid[-1])
        self._seen = n * K
        self._buffer = padded[-W:].copy()
        labels = np.zeros((n, len(schema.components)), np.int64)
        if len(acts) == 0:
            self.last_labels = labels[-1].copy()
            return labels
        windows = sliding_window_view(padded, W, axis=0)[starts[acts]].transpose(0, 2, 1)
        rows = None
        if self.bank is not None:  # the bank's evidence after each acting decision's last sample
            rows = self.bank.stream().episode(signals[: n * K])[starts[acts] - 1]
        x = self._encoder.batch(windows, bank_rows=rows)
        actions, _ = self.model.predict(x, deterministic=True)
        acted = np.asarray(actions, np.int64).reshape(len(acts), -1)
        if self.params["algorithm"] == "dqn":
            acted = state_table(schema)[acted[:, 0]]
        acted = self._confirm.episode(healthy_in_warmup(acted, starts[acts] - 1, K, schema.warmup))
        last = np.searchsorted(acts, np.arange(n), side="right") - 1  # each decision's latest act
        labels[last >= 0] = acted[last[last >= 0]]
        self._x = x[-1]
        self.last_labels = labels[-1].copy()
        return labels

    def confidence(self) -> list[np.ndarray]:
        """The policy's label probabilities (PPO, A2C); one-hot on the labels for DQN."""
        if self.params["algorithm"] == "dqn" or self.last_labels is None or self._x is None:
            return super().confidence()
        import torch

        with torch.no_grad():
            obs, _ = self.model.policy.obs_to_tensor(self._x)
            dist = self.model.policy.get_distribution(obs)
        return [d.probs[0].numpy() for d in dist.distribution]

    def explain(self) -> str:
        if self.last_labels is None:
            return ""
        schema = self._schema()
        labels = [f"{c.name}: {c.labels[k]}" for c, k in zip(schema.components, self.last_labels, strict=True)]
        reason = f"{self.params['algorithm']} policy on the {self.params['observation']} window"
        if self.params["algorithm"] != "dqn":
            probs = [f"p={c[k]:.2f}" for c, k in zip(self.confidence(), self.last_labels, strict=True)]
            labels = [f"{a} ({b})" for a, b in zip(labels, probs, strict=True)]
        return f"{'; '.join(labels)} [{reason}]"

    # -- persistence ------------------------------------------------------------------------
    #: The bank's arrays that may be infinite (its own, under the ``bank_`` prefix).
    UNBOUNDED_STATE = ModelBankDiagnoser.UNBOUNDED_STATE

    def get_state(self) -> dict[str, np.ndarray]:
        state = {} if self.residual_model is None else self.residual_model.get_state()
        if self.bank is not None:
            state |= {BANK_PREFIX + k: v for k, v in self.bank.bank.get_state().items()}
        return state

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        if self.params["observation"] == "residuals":
            self.residual_model = ArxResiduals(self._schema(), self.params["arx_na"], self.params["arx_nb"])
            self.residual_model.set_state({k: v for k, v in state.items() if not k.startswith(BANK_PREFIX)})
        if self.params["bank_evidence"] is not None:
            bank = _bank(self.params["bank_evidence"])
            bank.schema = self._schema()
            bank.set_state({k[len(BANK_PREFIX) :]: v for k, v in state.items() if k.startswith(BANK_PREFIX)})
            self.bank = BankEvidence(bank)

    def save(self, path: str | Path) -> Path:
        """``config.json`` and ``state.npz`` (see BaseDiagnoser) and SB3's ``policy.zip``."""
        if self.model is None:
            raise RuntimeError("nothing to save: fit the diagnoser first")
        folder = super().save(path)
        self.model.save(folder / "policy.zip")
        return folder

    @classmethod
    def load(cls, path: str | Path) -> Sb3Diagnoser:
        """Read a saved policy without unpickling anything (see :func:`read_policy`)."""
        diagnoser = super().load(path)
        diagnoser.model = read_policy(Path(path) / "policy.zip", diagnoser.policy_spaces(), diagnoser.params)
        diagnoser.loaded = True
        return diagnoser

    def policy_spaces(self) -> tuple[spaces.Space, spaces.Space]:
        """The policy's observation and action spaces, from the schema and the settings."""
        action: spaces.Space = spaces.MultiDiscrete(self._schema().n_labels)
        if self.params["algorithm"] == "dqn":
            action = spaces.Discrete(len(state_table(self._schema())))
        return self.encoder().space, action


@dataclass
class LoadedPolicy:
    """A policy read back from its weights alone: predicts as its SB3 algorithm did."""

    policy: Any  # an SB3 BasePolicy in eval mode
    num_timesteps: int

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self.policy.predict(observation, deterministic=deterministic)

    def save(self, path: str | Path) -> None:
        from stable_baselines3.common.save_util import save_to_zip_file

        save_to_zip_file(path, data={"num_timesteps": self.num_timesteps}, params={"policy": self.policy.state_dict()})


def read_policy(
    zip_path: Path, policy_spaces: tuple[spaces.Space, spaces.Space], params: dict[str, Any]
) -> LoadedPolicy:
    """The policy in SB3's ``policy.zip``, rebuilt from the saved settings and its weights only.

    SB3's own ``load`` unpickles the archive's serialized entries (spaces, policy class,
    schedules, buffers): a shared ``policy.zip`` could run any code. Here the policy class
    comes from the algorithm, the spaces from the schema, and the weights through
    ``torch.load(weights_only=True)`` (SB3's ``load_from_zip_file(load_data=False)``); of the
    archive's ``data`` only the plain JSON ``num_timesteps`` is read.
    """
    import pickle
    import zipfile

    import torch
    from stable_baselines3.common.save_util import load_from_zip_file

    check_regular_file(zip_path, "SB3 policy")
    try:
        _, weights, _ = load_from_zip_file(zip_path, load_data=False, device="cpu")
        with zipfile.ZipFile(zip_path) as archive:
            data = json.loads(archive.read("data")) if "data" in archive.namelist() else {}
    except pickle.UnpicklingError:
        raise ValueError(f"{zip_path}: not plain weights (a .pth entry holds other objects); refused") from None
    except (ValueError, OSError, EOFError, RuntimeError, KeyError, zipfile.BadZipFile, RecursionError) as exc:
        raise ValueError(f"{zip_path} cannot be read as an SB3 policy: {_first_line(exc)}") from None
    if "policy" not in weights:
        raise ValueError(f"{zip_path} holds no policy weights (policy.pth is missing)")
    state = weights["policy"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{zip_path}: policy.pth is not a state dict of tensors")
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise ValueError(f"{zip_path}: policy weights {bad[0]!r} are not finite")
    observation_space, action_space = policy_spaces
    policy_class = _algorithm(params["algorithm"]).policy_aliases["MlpPolicy"]
    policy = policy_class(observation_space, action_space, _zero, net_arch=list(params["net_arch"]))
    try:
        policy.load_state_dict(state)
    except RuntimeError as exc:
        text = " ".join(str(exc).split())
        raise ValueError(
            f"{zip_path}: the weights do not fit a {params['algorithm']} policy on the {params['observation']} "
            f"window of {params['window']} samples, net_arch {list(params['net_arch'])} ({text[:300]})"
        ) from None
    policy.set_training_mode(False)
    steps = data.get("num_timesteps", 0) if isinstance(data, dict) else 0
    return LoadedPolicy(policy, steps if isinstance(steps, int) and not isinstance(steps, bool) else 0)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _zero(_: float) -> float:
    return 0.0


def _bank(params: dict[str, Any]) -> ModelBankDiagnoser:
    try:
        return ModelBankDiagnoser(**params)
    except TypeError as exc:
        raise ValueError(f"bank_evidence {params} are not the bank's settings: {exc}") from None


def _wrapped(diagnoser: Sb3Diagnoser, make: EnvMaker) -> gym.Env:
    return diagnoser.wrap(make())


def _labelled(diagnoser: Sb3Diagnoser, make: EnvMaker) -> gym.Env:
    """A training env with the policy's actions but raw windows (encoded by the vec env)."""
    env = make()
    return SystemStateActions(env) if diagnoser.params["algorithm"] == "dqn" else env


def _algorithm(name: str) -> type:
    from stable_baselines3 import A2C, DQN, PPO

    return {"ppo": PPO, "a2c": A2C, "dqn": DQN}[name]


class PPODiagnoser(Sb3Diagnoser):
    """:class:`Sb3Diagnoser` with PPO (``sb3-ppo``)."""

    def __init__(self, **params: Any):
        super().__init__(**{"algorithm": "ppo", **params})


class A2CDiagnoser(Sb3Diagnoser):
    """:class:`Sb3Diagnoser` with A2C (``sb3-a2c``)."""

    def __init__(self, **params: Any):
        super().__init__(**{"algorithm": "a2c", **params})


class DQNDiagnoser(Sb3Diagnoser):
    """:class:`Sb3Diagnoser` with DQN over the system states (``sb3-dqn``)."""

    def __init__(self, **params: Any):
        super().__init__(**{"algorithm": "dqn", **params})


def load_policy(path: str | Path, **params: Any) -> Sb3Diagnoser:
    """The trained diagnoser saved in folder ``path`` (by ``fdd-bench train --out`` or ``save``)."""
    if params:
        raise ValueError(f"sb3:{path} is a trained policy and takes no parameters, got {params}")
    folder = Path(path)
    try:
        target = current_class_path(read_config(folder).get("class", ""))
    except ValueError as exc:
        raise ValueError(f"sb3:{path}: {exc}") from None
    classes = {f"{c.__module__}:{c.__qualname__}": c for c in (Sb3Diagnoser, PPODiagnoser, A2CDiagnoser, DQNDiagnoser)}
    if target not in classes:
        raise ValueError(f"sb3:{path} holds a {target or 'diagnoser of no class'}, not an SB3 policy")
    return classes[target].load(folder)
