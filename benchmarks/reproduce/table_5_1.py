"""Table 5.1 (AMB, SNR 80): the distributed fault model bank per fault, beside the dissertation's.

The bank runs causally at a decision every 10 samples (the controller's rate) with the AMB
settings ``AMB_PARAMS`` (the dissertation's step 3: a static model where the data show no time
dependence, the amplifiers; time-delay models where they do, a longer horizon for the slow
coils; linear models, a reference test signal in the training runs only; see the README).
``table-5.2`` (SNR 55) and ``table-5.3`` (SNR 55, trained at 55) use this module.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.presets import BANK_AMB_TABLES, BANK_AMB_TABLES_COLLECTED
from benchmarks.reproduce.common import summary, variants
from benchmarks.results import write_json
from benchmarks.runner import EpisodeRecord, Trained, evaluate, train
from benchmarks.table import fault_row
from fdd_envs import FaultSpec
from fdd_envs.amb.physics import AMBParams

ENV = "fdd_envs/AMB-v0"
ENV_KWARGS: dict[str, Any] = {"decision_interval": 10}  # beside the SNR, for training and the runs
AMB_PARAMS: dict[str, Any] = BANK_AMB_TABLES  # the tables' bank settings (agents.presets)
# Over AMB_PARAMS for ``--collected``: the whole-plant bank's settings.
COLLECTED_PARAMS: dict[str, Any] = {k: v for k, v in BANK_AMB_TABLES_COLLECTED.items() if BANK_AMB_TABLES.get(k) != v}
ND = None
# Seed Tables 5.1-5.3: per fault (detection delay in steps or ND, diagnostic accuracy %, false positives).
SEED: dict[str, dict[str, tuple[int | None, int, str]]] = {
    "5.1": {
        "sensor.malfunction": (13, 100, "PA2, ACT1"), "sensor.bias": (13, 0, "ACT2"), "sensor.gain": (11, 100, "ACT2"),
        "pa1.failure": (6, 100, "PA2"), "pa1.bias": (10, 100, ""), "pa1.gain": (589, 100, ""),
        "pa2.failure": (91, 100, ""), "pa2.bias": (182, 100, ""), "pa2.gain": (332, 100, ""),
        "act1.open_circuit": (11, 100, "PA2"), "act1.short_circuit": (15, 100, ""),
        "act2.open_circuit": (121, 100, ""), "act2.short_circuit": (69, 100, ""),
    },
    "5.2": {
        "sensor.malfunction": (10, 100, "PA2, ACT1"), "sensor.bias": (18, 0, ""), "sensor.gain": (10, 100, ""),
        "pa1.failure": (7, 100, "PA2"), "pa1.bias": (ND, 0, ""), "pa1.gain": (ND, 0, ""),
        "pa2.failure": (7, 100, ""), "pa2.bias": (ND, 0, ""), "pa2.gain": (ND, 0, ""),
        "act1.open_circuit": (20, 100, "PA2"), "act1.short_circuit": (ND, 0, ""),
        "act2.open_circuit": (614, 100, "PA1"), "act2.short_circuit": (ND, 0, ""),
    },
    "5.3": {
        "sensor.malfunction": (12, 100, "PA2, ACT2"), "sensor.bias": (18, 0, "ACT2"), "sensor.gain": (10, 100, "ACT2"),
        "pa1.failure": (2, 100, "PA2"), "pa1.bias": (ND, 0, ""), "pa1.gain": (ND, 0, ""),
        "pa2.failure": (9, 100, ""), "pa2.bias": (ND, 0, ""), "pa2.gain": (519, 12, ""),
        "act1.open_circuit": (17, 100, ""), "act1.short_circuit": (16, 82, ""),
        "act2.open_circuit": (635, 100, "PA1"), "act2.short_circuit": (413, 100, ""),
    },
}  # fmt: skip
PRESETS = {"5.1": (80.0, 80.0), "5.2": (55.0, 80.0), "5.3": (55.0, 55.0)}  # (test SNR, training SNR)
ONSETS = (5500, 8000)  # other onsets than the default 6000, for --robustness [samples]
# Where the position transducer reads zero: the dissertation's d(k), the distance from the rest
# position (the env's default), or the centre (a sensor gain or a lost signal then leaves the
# centred rotor where it is).
SENSOR_ORIGINS = {"centre": 0.0, "rest": AMBParams().clearance}  # params.sensor_zero [m]


def env_kwargs(sensor_origin: str = "rest") -> dict[str, Any]:
    """The tables' env settings (``ENV_KWARGS``) with the position sensor's origin."""
    if sensor_origin not in SENSOR_ORIGINS:
        raise ValueError(f"sensor_origin must be one of {sorted(SENSOR_ORIGINS)}, got {sensor_origin!r}")
    zero = SENSOR_ORIGINS[sensor_origin]
    return {**ENV_KWARGS, **({} if zero == AMBParams().sensor_zero else {"params": {"sensor_zero": zero}})}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robustness", action="store_true", help="also: magnitudes x0.5 and x2, incipient, onsets")
    parser.add_argument(
        "--collected", action="store_true", help="the whole-plant bank (bank-collected, 14 system states) instead"
    )
    sensor_origin_argument(parser)


def sensor_origin_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--sensor-origin",
        choices=sorted(SENSOR_ORIGINS),
        default="rest",
        help="the position sensor's zero: the rest position (the dissertation's d(k); default) or the centre",
    )


@dataclass
class TableRun:
    """One AMB table's runs: the trained bank, ``records[scenario][seed]`` (fault-free first)
    and the rows of :func:`~benchmarks.table.fault_row`."""

    table: str
    snr_db: float
    train_snr_db: float
    trained: Trained
    records: list[list[EpisodeRecord]]
    rows: list[dict[str, Any]]
    seeds: list[int]
    sensor_origin: str = "rest"


def train_bank(table: str, params: dict[str, Any] | None = None, sensor_origin: str = "rest") -> Trained:
    """The bank for ``table``: its training SNR, ``AMB_PARAMS`` (with ``params`` over them)."""
    if table not in PRESETS:
        raise ValueError(f"table must be one of {sorted(PRESETS)}, got {table!r}")
    kwargs = {"snr_db": PRESETS[table][1], **env_kwargs(sensor_origin)}
    return train("bank", ENV, kwargs, params={**AMB_PARAMS, **(params or {})})


def run_table(
    table: str,
    seeds: list[int],
    params: dict[str, Any] | None = None,
    quiet: bool = False,
    sensor_origin: str = "rest",
) -> TableRun:
    """Train the bank at the table's training SNR and run every fault (and fault-free) per seed."""
    from rich.console import Console

    if table not in PRESETS:
        raise ValueError(f"table must be one of {sorted(PRESETS)}, got {table!r}")
    snr, train_snr = PRESETS[table]
    err = Console(stderr=True, quiet=quiet)
    with err.status(f"training bank on {ENV} at SNR {train_snr}"):
        trained = train_bank(table, params, sensor_origin)
    schema = trained.diagnoser.schema
    scenarios = [[], *([FaultSpec(c, m)] for c, m in schema.system_states[1:])]
    t0 = time.perf_counter()
    with err.status(f"running {len(scenarios) * len(seeds)} episodes"):
        records = evaluate(ENV, trained.diagnoser, scenarios, seeds, {"snr_db": snr, **env_kwargs(sensor_origin)})
    err.print(f"trained in {trained.train_seconds:.1f} s, ran in {time.perf_counter() - t0:.0f} s")
    rows = [fault_row(r, schema) for r in records]
    return TableRun(table, snr, train_snr, trained, records, rows, list(seeds), sensor_origin)


def reproduce(table: str, args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    out = Console()
    origin, extra = args.sensor_origin, COLLECTED_PARAMS if getattr(args, "collected", False) else {}
    agent = "bank-collected" if extra else "bank"
    result = run_table(table, list(range(args.seeds)), extra, sensor_origin=origin)
    snr, train_snr, trained, rows, seeds = result.snr_db, result.train_snr_db, result.trained, result.rows, result.seeds
    schema, kwargs = trained.diagnoser.schema, env_kwargs(origin)
    view = Table(
        title=f"Table {table}: {agent} on {ENV}, SNR {snr}, sensor zero: {origin} ({len(seeds)} seeds; ours | seed)",
        title_justify="left",
    )
    for name in ("fault", "detected", "detection delay", "diagnostic accuracy %", "false positives"):
        view.add_column(name, justify="left" if name in ("fault", "false positives") else "right")
    for row in rows[1:]:
        delay, acc, fps = SEED[table][row["scenario"]]
        ours = "ND" if row["detection_delay"] is None else f"{row['detection_delay']:.0f}"
        view.add_row(
            row["scenario"],
            f"{row['detected_runs']}/{row['runs']}",
            f"{ours} | {'ND' if delay is None else delay}",
            f"{row['diagnostic_accuracy']:.1f} | {acc}",
            f"{', '.join(row['false_positives']) or '-'} | {fps or '-'}",
        )
    out.print(view)
    diagnose = [r.diagnose_seconds for row in result.records for r in row]
    # Per a whole episode's worth of signal: an episode the plant ends early (a rotor down)
    # takes less time, which must not flatter the median.
    per_episode = [r.diagnose_seconds * schema.episode_length / r.length for row in result.records for r in row]
    out.print(
        f"mean accuracy {summary(rows)['diagnostic_accuracy']:.1f} %, training {trained.train_seconds:.1f} s, "
        f"diagnosis per {schema.episode_length * schema.dt * 1e3:.0f} ms of signal {1e3 * np.median(per_episode):.0f} ms "
        f"(median; slowest episode {1e3 * max(per_episode):.0f} ms)"
    )
    doc = {"env": ENV, "env_kwargs": kwargs, "table": table, "snr_db": snr, "train_snr_db": train_snr, "agent": agent,
           "params": {**AMB_PARAMS, **extra}, "seeds": seeds, "train_seconds": trained.train_seconds,
           "diagnose_seconds_median": float(np.median(diagnose)),
           "diagnose_seconds_per_episode_length": {"median": float(np.median(per_episode)), "max": max(per_episode)},
           "rows": rows}  # fmt: skip
    if getattr(args, "robustness", False):
        doc["robustness"] = {}
        err = Console(stderr=True)
        for label, scen in variants(schema, ONSETS).items():
            with err.status(f"robustness: {label}"):
                records = evaluate(ENV, trained.diagnoser, scen, seeds, {"snr_db": snr, **kwargs})
            vrows = [fault_row(r, schema) for r in records]
            doc["robustness"][label] = {"rows": vrows, **summary(vrows)}
            s = doc["robustness"][label]
            out.print(
                f"{label}: detection {s['detection_pct']:.0f} %, accuracy {s['diagnostic_accuracy']:.1f} %, "
                f"false-positive rows {s['false_positive_rows']}"
            )
    if args.json is not None:
        write_json(args.json, doc)
    return 0


def run(args: argparse.Namespace) -> int:
    return reproduce("5.1", args)
