"""A sweep: the grid of tasks (envs x agents x SNR x magnitudes x faults x seeds) and how one runs.

Everything a result depends on is in :class:`Settings` (the store's manifest); the backend and the
worker count are not, because no task reads anything but its own description and its trained
diagnoser:

- evaluation seeds come from one root ``numpy.random.SeedSequence``; seed ``i`` is the same for
  every env, agent, SNR and fault (common random numbers: the agents see the same episodes);
- a diagnoser is trained once per (env, agent variant, env settings, training SNR, budget) by
  :func:`train_job`, which returns it pickled; every task unpickles its own fresh copy, so the
  diagnoser's state never carries from one task to the next (the order tasks run in is free);
- an ``oracle`` task per faulty scenario and seed computes the signature information of
  :mod:`benchmarks.oracle` (agent-independent, so once, not per agent).

Magnitudes are relative: ``X`` gives each mode ``neutral + X (default - neutral)``, so ``1`` is
the env's default magnitude and ``0.5`` half its deviation from no fault.
"""

from __future__ import annotations

import hashlib
import inspect
import itertools
import json
import pickle
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np

import fdd_envs
from agents import TRAIN_SEED_BASE, Budget
from agents.registry import diagnoser_class
from benchmarks.runner import DiagnoserError, run_episode, train
from benchmarks.table import scenario_name
from fdd_envs import FaultSpec, schema_of
from fdd_envs.core.faults import parse_fault_list


@dataclass(frozen=True)
class Settings:
    """What a sweep's results depend on (written to, and checked against, the store's manifest)."""

    envs: tuple[str, ...] = ("fdd_envs/SeriesPlant-v0",)
    agents: tuple[str, ...] = ("cusum",)
    snrs: tuple[float | None, ...] = (None,)  # None: the env's default
    magnitudes: tuple[float, ...] = (1.0,)  # relative to each mode's default
    faults: str = "all"
    seeds: int = 5
    root_seed: int = 0
    env_params: dict[str, Any] = field(default_factory=dict)
    agent_params: dict[str, Any] = field(default_factory=dict)  # to every agent that takes them
    agent_grid: dict[str, list[Any]] = field(default_factory=dict)  # one variant per combination
    train_snr: float | None = None  # None: train at each evaluation SNR
    budget: int | None = None  # training episodes; None: the diagnoser's default
    oracle: bool = True

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))


@dataclass(frozen=True)
class TrainJob:
    """Fit one diagnoser; ``key`` names it for the tasks that use it."""

    key: str
    agent: str
    params: dict[str, Any]
    env: str
    env_kwargs: dict[str, Any]
    budget: int | None


@dataclass(frozen=True)
class Task:
    """One episode of one agent variant (``kind="episode"``; ``"suite"``: a suite's, scored for its
    score card too) or one oracle signature (``"oracle"``)."""

    kind: str
    env: str
    agent: str | None  # variant label, e.g. cusum[false_alarm_rate=0.001]; None for the oracle
    train_key: str | None
    snr: float | None
    magnitude: float | None  # None for the fault-free scenario
    scenario: tuple[FaultSpec, ...]
    seed_index: int
    seed: int
    env_kwargs: dict[str, Any]

    @property
    def scenario_name(self) -> str:
        return scenario_name(self.scenario)

    @property
    def id(self) -> str:
        """Stable over runs and machines: a hash of what the task is."""
        ident = [self.kind, self.env, self.agent, self.snr, self.magnitude, self.scenario_name, self.seed_index]
        return hashlib.sha1(json.dumps(ident).encode()).hexdigest()[:16]


def eval_seeds(root_seed: int, n: int) -> list[int]:
    """``n`` distinct episode seeds from ``SeedSequence(root_seed)``, all below the training seeds."""
    if n < 1:
        raise ValueError(f"seeds must be >= 1, got {n}")
    if isinstance(root_seed, bool) or not isinstance(root_seed, int) or root_seed < 0:
        raise ValueError(f"root_seed must be an integer >= 0, got {root_seed!r}")
    words = np.random.SeedSequence(root_seed).generate_state(4 * n + 16, np.uint32)
    return list(dict.fromkeys(int(w) % TRAIN_SEED_BASE for w in words))[:n]


def accepted_params(agent: str) -> set[str]:
    """Named constructor arguments of a diagnoser (none for a saved ``sb3:DIR``); a constructor
    that passes ``**kwargs`` on (``sb3-ppo``'s) takes its base class's too."""
    if agent.startswith("sb3:"):
        return set()
    names: set[str] = set()
    for cls in diagnoser_class(agent).__mro__:
        if "__init__" not in vars(cls):
            continue
        params = inspect.signature(cls.__init__).parameters.values()
        names |= {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self"}
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return names


def variants(settings: Settings) -> list[tuple[str, str, dict[str, Any]]]:
    """``(label, agent, params)`` per agent variant: each agent takes the params it accepts."""
    out, used = [], set()
    for agent in settings.agents:
        takes = accepted_params(agent)
        fixed = {k: v for k, v in settings.agent_params.items() if k in takes}
        grid = {k: v for k, v in settings.agent_grid.items() if k in takes}
        used |= set(fixed) | set(grid)
        for combo in itertools.product(*grid.values()):
            chosen = dict(zip(grid, combo, strict=True))
            label = agent + (f"[{','.join(f'{k}={v}' for k, v in chosen.items())}]" if chosen else "")
            out.append((label, agent, {**fixed, **chosen}))
    unused = (set(settings.agent_params) | set(settings.agent_grid)) - used
    if unused:
        raise ValueError(f"agent parameters {sorted(unused)} are taken by none of the agents {list(settings.agents)}")
    return out


def scaled_fault(spec: FaultSpec, scale: float, schema: Any) -> FaultSpec:
    """``spec`` at ``scale`` times its mode's default deviation from neutral."""
    mode = schema.component(spec.component).fault(spec.mode)
    value = mode.magnitude_at(scale)
    if not mode.low <= value <= mode.high:
        raise ValueError(
            f"--magnitude {scale} gives {spec.component}.{spec.mode} magnitude {value:g}, outside "
            f"[{mode.low:g}, {mode.high:g}] {mode.unit}".rstrip()
        )
    return replace(spec, magnitude=float(value))


def build_grid(settings: Settings) -> tuple[dict[str, TrainJob], list[Task]]:
    """The training jobs (by key) and every task of the sweep, in a fixed order."""
    if not settings.magnitudes:
        raise ValueError("give at least one --magnitude")
    seeds = eval_seeds(settings.root_seed, settings.seeds)
    agent_variants = variants(settings)
    jobs: dict[str, TrainJob] = {}
    tasks: list[Task] = []
    for env_id in settings.envs:
        if env_id not in gym.registry:
            raise ValueError(f"unknown env {env_id!r}; known: {', '.join(fdd_envs.ENV_IDS)}")
        for snr in settings.snrs:
            env_kwargs = dict(settings.env_params) | ({} if snr is None else {"snr_db": snr})
            probe = gym.make(env_id, disable_env_checker=True, **env_kwargs)  # checks the env arguments
            schema = schema_of(probe)
            probe.close()
            faults = parse_fault_list(settings.faults, schema)
            scenarios: list[tuple[float | None, tuple[FaultSpec, ...]]] = [(None, ())]
            scenarios += [(m, (scaled_fault(f, m, schema),)) for m in settings.magnitudes for f in faults]
            train_kwargs = dict(settings.env_params) | (
                {"snr_db": settings.train_snr} if settings.train_snr is not None else env_kwargs
            )
            for label, agent, params in agent_variants:
                ident = [env_id, agent, params, train_kwargs, settings.budget]
                key = hashlib.sha1(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]
                jobs.setdefault(key, TrainJob(key, agent, params, env_id, train_kwargs, settings.budget))
                for (magnitude, scenario), (i, seed) in itertools.product(scenarios, enumerate(seeds)):
                    tasks.append(Task("episode", env_id, label, key, snr, magnitude, scenario, i, seed, env_kwargs))
            if settings.oracle:
                for (magnitude, scenario), (i, seed) in itertools.product(scenarios[1:], enumerate(seeds)):
                    tasks.append(Task("oracle", env_id, None, None, snr, magnitude, scenario, i, seed, env_kwargs))
    ids = [t.id for t in tasks]
    if len(set(ids)) != len(ids):
        raise ValueError("the sweep lists a task twice (a repeated --env, --agent, --snr or --magnitude?)")
    return jobs, tasks


# -- running (in whichever process the backend chooses) --------------------------------------

INFO_CAP = float(np.log(1e15))  # oracle curves are kept up to ARL0 1e15
BOUND_CAP = 200.0  # isolation curves are kept to where even odds are sure (and ARL0 1e15 met)
_ENVS: dict[str, gym.Env] = {}  # per process: the envs of the last few (id, kwargs), reused by their tasks
_ENVS_KEPT = 8  # a suite's episodes each have their own SNR: keep a few, not one per task


def _env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    name = json.dumps([env_id, env_kwargs], sort_keys=True)
    env = _ENVS.pop(name, None)
    if env is None:
        env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
        while len(_ENVS) >= _ENVS_KEPT:
            _ENVS.pop(next(iter(_ENVS))).close()
    _ENVS[name] = env  # now the newest
    return env


#: True in a backend's worker process: there a KeyboardInterrupt is the task's (the sweep's
#: Ctrl-C goes to the parent alone), in the sweep's own process it is the user's.
IN_WORKER = False


class TaskTimeout(BaseException):
    """Raised in a task that ran past its time limit (not an Exception: nothing swallows it)."""


def _failure(exc: BaseException) -> str:
    """One line: what a task or a training raised."""
    if isinstance(exc, TaskTimeout):
        return str(exc)
    if isinstance(exc, (DiagnoserError, ValueError)):
        text = str(exc)
    else:
        text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return " ".join(text.split())


def _user_interrupt(exc: BaseException) -> bool:
    return isinstance(exc, KeyboardInterrupt) and not IN_WORKER


def train_job(job: TrainJob) -> dict[str, Any]:
    """Fit the diagnoser; ``{"status": "done", "blob": pickled diagnoser, "seconds"}`` or failed
    (any BaseException but the user's Ctrl-C, recorded against every task that needs it)."""
    try:
        budget = Budget(episodes=job.budget)
        trained = train(job.agent, job.env, job.env_kwargs, budget, job.params)
        return {"status": "done", "blob": pickle.dumps(trained.diagnoser), "seconds": trained.train_seconds}
    except BaseException as exc:
        if _user_interrupt(exc):
            raise
        return {"status": "failed", "error": f"training {job.agent} failed: {_failure(exc)}"}


def run_task(task: Task, blob: bytes | None) -> dict[str, Any]:
    """Play or compute one task; never raises for the task's failure, whatever it raised (but
    the user's Ctrl-C): it is recorded."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    try:
        if task.kind == "oracle":
            from benchmarks.oracle import signature_information

            info, onset = signature_information(task.env, task.env_kwargs, task.scenario, task.seed)
            reach = np.flatnonzero(info >= INFO_CAP)
            info = info[: reach[0] + 1] if len(reach) else info  # no false-alarm rate needs more
            result = {"onset": onset, "info": [float(f"{x:.6g}") for x in info]}
        elif task.kind == "bound":
            from benchmarks.oracle import isolation_information

            *curves, onset, on = isolation_information(task.env, task.env_kwargs, task.scenario[0], task.seed)
            edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))  # where the fault goes on, off
            result = {"onset": onset, "on": edges.reshape(-1, 2).tolist()}
            for name, curve in zip(("info", "iso"), curves, strict=True):
                reach = np.flatnonzero(curve >= BOUND_CAP)
                curve = curve[: reach[0] + 1] if len(reach) else curve  # sure beyond: Phi(sqrt(cap / 2)) = 1
                result[name] = [float(f"{x:.6g}") for x in curve]
        else:
            assert blob is not None, "an episode task needs its trained diagnoser"
            diagnoser = pickle.loads(blob)  # a fresh copy: no state from other tasks
            env = _env(task.env, task.env_kwargs)
            record = run_episode(env, diagnoser, task.scenario, task.seed)
            result = {
                "scenario": [s.to_dict() for s in record.scenario],
                "length": record.length,
                "warmup": schema_of(env).warmup,
                "scores": [asdict(s) for s in record.scores],
                "env_seconds": record.env_seconds,
                "diagnose_seconds": record.diagnose_seconds,
            }
            if task.kind == "suite":  # what the score card needs of the label trace
                from benchmarks.suite.score import episode_detail

                n = record.length
                result["detail"] = episode_detail(record.truth[:n], record.labels[:n], record.scenario, schema_of(env))
        result["status"] = "done"
    except BaseException as exc:
        if _user_interrupt(exc):
            raise
        result = {"status": "failed", "error": _failure(exc)}
    result["task_seconds"] = time.perf_counter() - t0
    result["cpu_seconds"] = time.process_time() - cpu0  # beside the wall time: how loaded the worker was
    return result
