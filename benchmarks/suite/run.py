"""Running a suite: its training jobs and tasks on a sweep backend, into a resumable store.

Every diagnoser trains once, through its own ``fit`` on the env with the suite's settings (its
preset from :mod:`agents.presets` under the user's parameters); then every episode of the suite
is a task (``kind="suite"``), and every faulty episode an oracle task, the agent-independent
signature information of :mod:`benchmarks.oracle`. The store is a sweep store
(:class:`~benchmarks.store.SweepStore`): a killed run resumes where it stopped, and a folder
started with other settings is refused.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from agents.presets import preset
from benchmarks.store import SweepStore
from benchmarks.suite.episodes import Episode, counts, draw_episodes
from benchmarks.suite.score import FORMAT, agent_card
from benchmarks.suite.spec import Suite, check_suite, parse_suite, read_suite
from benchmarks.sweep import Task, TrainJob, accepted_params
from fdd_envs import PlantSchema, schema_of


@dataclass(frozen=True)
class SuiteSettings:
    """What a suite run's results depend on (the store's manifest)."""

    suite: dict[str, Any]  # the distribution: the suite file's data
    agents: tuple[str, ...]
    scale: float = 1.0
    snr_db: float | None = None  # the nominal SNR; None: the env's default
    decision_interval: int | None = None  # samples per decision over the suite's; None: the suite's
    agent_params: dict[str, Any] = field(
        default_factory=dict
    )  # over each agent's preset, to each agent that takes them
    budget: int | None = None  # training episodes; None: the diagnoser's default
    oracle: bool = True
    bound: bool = False  # the isolation bound of every single-fault episode (benchmarks.oracle)
    validation: bool = False  # the development split (training-range seeds), not the held-out episodes

    def to_dict(self) -> dict[str, Any]:
        data = json.loads(json.dumps(asdict(self)))
        for key in ("bound", "decision_interval"):
            if not data[key]:
                del data[key]  # so that a store made before the setting existed resumes
        return {"kind": "suite", **data}


@dataclass
class Plan:
    """A suite run laid out: the env, its episodes, the training jobs (by agent) and the tasks."""

    suite: Suite
    schema: PlantSchema
    env_kwargs: dict[str, Any]  # the suite's env settings with the nominal SNR
    snr_db: Any  # the nominal SNR the env runs at
    episodes: list[Episode]
    jobs: dict[str, TrainJob]
    keys: dict[str, str]  # agent -> its job's key
    tasks: list[Task]


def plan(settings: SuiteSettings) -> Plan:
    """Every training job and task of a suite run, in a fixed order."""
    suite = parse_suite(settings.suite)
    if suite.env not in gym.registry:
        raise ValueError(f"suite {suite.label} is for env {suite.env!r}, which is not registered")
    if len(set(settings.agents)) != len(settings.agents):
        raise ValueError(f"an agent is listed twice: {list(settings.agents)}")
    env_kwargs = dict(suite.env_kwargs) | ({} if settings.snr_db is None else {"snr_db": settings.snr_db})
    if settings.decision_interval is not None:
        env_kwargs["decision_interval"] = settings.decision_interval
    probe = gym.make(suite.env, disable_env_checker=True, **env_kwargs)  # checks the env arguments
    schema = schema_of(probe)
    snr_db = getattr(probe.unwrapped, "config", {}).get("snr_db")
    probe.close()
    suite = check_suite(suite, schema)
    episodes = draw_episodes(suite, schema, snr_db, settings.scale, settings.validation)
    jobs, keys, tasks = {}, {}, []
    takes = {agent: accepted_params(agent) for agent in settings.agents}
    unused = set(settings.agent_params) - set().union(*takes.values())
    if unused:
        raise ValueError(f"agent parameters {sorted(unused)} are taken by none of the agents {list(settings.agents)}")
    for agent in settings.agents:
        given = {k: v for k, v in settings.agent_params.items() if k in takes[agent]}
        params = preset(agent, schema.name) | given
        ident = [suite.env, agent, params, env_kwargs, settings.budget]
        key = hashlib.sha1(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]
        jobs[key], keys[agent] = TrainJob(key, agent, params, suite.env, env_kwargs, settings.budget), key
        for e in episodes:
            kwargs = env_kwargs | e.env_kwargs
            tasks.append(
                Task("suite", suite.env, agent, key, _snr(kwargs, snr_db), None, e.faults, e.index, e.seed, kwargs)
            )
    if settings.oracle and suite.timing is not None:  # a change between two views has no delay to bound
        for e in episodes:
            if e.faults:
                kwargs = env_kwargs | e.env_kwargs
                tasks.append(
                    Task("oracle", suite.env, None, None, _snr(kwargs, snr_db), None, e.faults, e.index, e.seed, kwargs)
                )
    if settings.bound and suite.timing is not None:
        for e in episodes:
            if e.group == "single":
                kwargs = env_kwargs | e.env_kwargs
                tasks.append(
                    Task("bound", suite.env, None, None, _snr(kwargs, snr_db), None, e.faults, e.index, e.seed, kwargs)
                )
    return Plan(suite, schema, env_kwargs, snr_db, episodes, jobs, keys, tasks)


def _snr(kwargs: dict[str, Any], nominal: Any) -> float | None:
    """The episode's SNR for the store's column (a number; None if per group or noise-free)."""
    value = kwargs.get("snr_db", nominal)
    return float(value) if isinstance(value, (int, float)) else None


def _bound_arrays(result: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A bound task's detection and isolation curves and where its fault is on (from the onset)."""
    on = np.zeros(max((b for _, b in result["on"]), default=0), bool)
    for a, b in result["on"]:
        on[a:b] = True
    return np.array(result["info"]), np.array(result["iso"]), on


def suite_section(p: Plan, settings: SuiteSettings) -> dict[str, Any]:
    """The score card's ``suite``: what was played, as the heading and the card describe it."""
    return {
        "name": p.suite.name,
        "version": p.suite.version,
        "env": p.suite.env,
        "env_kwargs": p.env_kwargs,
        "snr_db": p.snr_db,
        "decision_interval": p.schema.decision_interval,
        "scale": settings.scale,
        "split": "validation" if settings.validation else "held-out",
        "episodes": counts(p.suite, settings.scale)
        | {g: sum(e.group == g for e in p.episodes) for g in ("single", "varied")},
        "distribution": settings.suite,
    }


def score_cards(folder: Any) -> dict[str, Any]:
    """The score card (one JSON-ready dict, every agent) of the suite run stored in ``folder``."""
    with SweepStore(folder) as store:
        manifest = store.manifest
        rows = list(store.rows())
    raw = manifest["settings"]
    if not isinstance(raw, dict) or raw.get("kind") != "suite":
        raise ValueError(f"{folder} holds a sweep, not a suite run (see fdd-bench report)")
    settings = SuiteSettings(**{k: v for k, v in raw.items() if k != "kind"})
    p = plan(settings)
    results: dict[str, dict[int, dict[str, Any]]] = {a: {} for a in settings.agents}
    oracle: dict[int, np.ndarray] = {}
    bounds: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    trained: dict[str, Any] = {}
    for r in rows:
        if r["kind"] == "oracle":
            if r["status"] == "done":
                oracle[r["seed_index"]] = np.array(r["result"]["info"])
        elif r["kind"] == "bound":
            if r["status"] == "done":
                bounds[r["seed_index"]] = _bound_arrays(r["result"])
        elif r["kind"] == "suite" and r["agent"] in results:
            results[r["agent"]][r["seed_index"]] = {"status": r["status"], "error": r["error"], **r["result"]}
    for job in manifest.get("trained", {}).values():
        trained[job["agent"]] = job
    cards = {}
    for agent in settings.agents:
        card = agent_card(p.suite, p.schema, p.episodes, results[agent], oracle, bounds)
        job = trained.get(agent, {})
        cards[agent] = {
            "params": job.get("params", p.jobs[p.keys[agent]].params),  # as trained (older runs: as planned now)
            "train_seconds": job.get("seconds"),
            "train_error": job.get("error"),
            **card,
        }
    return {
        "format": FORMAT,
        "suite": suite_section(p, settings),
        "versions": manifest.get("versions", {}),
        "started": manifest.get("started"),
        "complete": all(len(results[a]) == len(p.episodes) for a in settings.agents),
        "agents": cards,
    }


def suite_settings(env: str, agents: list[str], source: str | None = None, **kwargs: Any) -> SuiteSettings:
    """Settings for the built-in suite of ``env`` (or the suite file ``source``)."""
    data = read_suite(source, env)
    if source is not None and env is not None and data["env"] != env:
        raise ValueError(f"suite file {source} is for env {data['env']!r}, not {env!r}")
    return SuiteSettings(suite=data, agents=tuple(agents), **kwargs)
