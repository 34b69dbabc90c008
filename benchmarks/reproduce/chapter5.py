"""Pieces of the dissertation's chapter-5 figures on AMB-v0: the bank trained per table, one fault
episode, and the per-run scores and MSEs of figs 5.7 and 5.8 (ours and the dissertation's)."""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.metrics import mean_squared_errors
from benchmarks.reproduce.table_5_1 import ENV, PRESETS, SEED, TableRun, env_kwargs, sensor_origin_argument, train_bank
from benchmarks.runner import EpisodeRecord, run_episode
from fdd_envs import FaultSpec, schema_of

#: The dissertation's fault duration (section 5.4.2: "4000 timesteps"), its ND term in figs 5.7/5.8.
SEED_DURATION = 4000
#: The figures' words for a ``--sensor-origin``.
ORIGIN_WORDS = {"centre": "the centre", "rest": "the rest position"}
#: Settings of figs 5.7/5.8, by table: the bars' names.
SETTINGS = {"5.1": "SNR 80\n(table 5.1)", "5.2": "SNR 55, trained at 80\n(table 5.2)",
            "5.3": "SNR 55, trained at 55\n(table 5.3)"}  # fmt: skip


def table_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--table", choices=sorted(PRESETS), default="5.1", help="SNRs (test, training) of this table (default 5.1)"
    )
    sensor_origin_argument(parser)


def check_fault(component: str, mode: str) -> FaultSpec:
    """The fault, refused before any training if the component has no such mode."""
    unit = next(c for c in schema_of(gym.make(ENV, disable_env_checker=True)).components if c.name == component)
    mode = mode.removeprefix(f"{component}.")  # "sensor.bias" as `run --faults` writes it
    if mode not in unit.modes[1:]:
        raise ValueError(f"component {component!r} has no fault mode {mode!r}; allowed: {', '.join(unit.modes[1:])}")
    return FaultSpec(component, mode)


def trained_fault_episode(component: str, args: argparse.Namespace) -> tuple[Any, EpisodeRecord]:
    """A bank trained for ``args.table`` and its episode of ``component``'s ``args.fault``
    (``args.seed``), the fault checked before any training."""
    from rich.console import Console

    fault = check_fault(component, args.fault)
    with Console(stderr=True).status(
        f"training the bank at SNR {PRESETS[args.table][1]} and playing {component}.{args.fault}"
    ):
        origin = args.sensor_origin
        diagnoser = train_bank(args.table, sensor_origin=origin).diagnoser
        return diagnoser, fault_episode(diagnoser, args.table, fault, args.seed, origin)


def fault_episode(
    diagnoser: Any, table: str, fault: FaultSpec, seed: int, sensor_origin: str = "rest"
) -> EpisodeRecord:
    """One episode of ``fault`` at the table's test SNR."""
    env = gym.make(ENV, disable_env_checker=True, snr_db=PRESETS[table][0], **env_kwargs(sensor_origin))
    try:
        return run_episode(env, diagnoser, [fault], seed)
    finally:
        env.close()


def fault_runs(result: TableRun) -> list[dict[str, Any]]:
    """Per single-fault run of a table: the faulty component's detection delay (None = ND),
    accuracy and the fault's duration (cut at the episode end, as the env cuts it)."""
    names = result.trained.diagnoser.schema.component_names
    runs = []
    for records in result.records:
        for record in records:
            if not record.scenario:
                continue  # fault-free: no delay to score
            (spec,) = record.scenario
            score = record.scores[names.index(spec.component)]
            duration = min(spec.end, len(record.truth)) - spec.onset
            runs.append({"scenario": f"{spec.component}.{spec.mode}", "seed": record.seed,
                         "delay": score.detection_delay, "accuracy": score.accuracy, "duration": duration})  # fmt: skip
    return runs


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """MSEs over all runs and per seed (over that seed's faults), as the figures show them."""
    by_seed: dict[int, list[tuple[int | None, float, int]]] = {}
    for r in runs:
        by_seed.setdefault(r["seed"], []).append((r["delay"], r["accuracy"], r["duration"]))
    delay2, error2 = mean_squared_errors(t for v in by_seed.values() for t in v)
    per_seed = np.array([mean_squared_errors(v) for _, v in sorted(by_seed.items())])
    return {"mse_delay": delay2, "mse_error": error2, "mse_delay_by_seed": per_seed[:, 0].tolist(),
            "mse_error_by_seed": per_seed[:, 1].tolist(), "nd_runs": sum(r["delay"] is None for r in runs),
            "onset_runs": sum(r["delay"] == 0 for r in runs)}  # fmt: skip


def seed_nd(table: str) -> int:
    """How many of the dissertation's 13 faults its table marks ND."""
    return sum(d is None for d, _, _ in SEED[table].values())


def seed_mse(table: str) -> tuple[float, float]:
    """The dissertation's figs 5.7/5.8 values, from its table (ND = its fault duration)."""
    return mean_squared_errors((d, float(a), SEED_DURATION) for d, a, _ in SEED[table].values())
