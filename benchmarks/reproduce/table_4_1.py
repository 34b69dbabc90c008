"""Table 4.1 (SeriesPlant): the four chapter-4 approaches beside the dissertation's rows.

Each bank is trained ``--train-runs`` times (the median training time is reported: the
machine may be shared) and run causally on every fault and a fault-free run at seeds
0..N-1. Detection is the share of fault runs detected, diagnostic accuracy the mean over
fault runs (the scores of benchmarks.metrics). ``--robustness`` adds runs the banks were not trained on:
half and double fault magnitudes, incipient faults, early and late onsets. ``--out DIR``
writes the dissertation's figures 4.7 and 4.8 (residual energies and labels of one episode with a
fault in each block).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

from agents.presets import table_preset
from benchmarks.plots import save_figure
from benchmarks.reproduce import chapter4
from benchmarks.reproduce.common import console, summary, variants
from benchmarks.reproduce.figure_4_5 import plot_pattern_episode
from benchmarks.results import write_json
from benchmarks.runner import evaluate, run_episode, train
from benchmarks.table import fault_row, render_rows
from fdd_envs import FaultSpec

ENV = chapter4.ENV
ONSETS = (150, 580)  # other onsets than the default, for --robustness [samples]
SEED_ROWS = {a: (r["train"], r["detection"], r["accuracy"]) for a, r in chapter4.SEED.items()}
FIGURES = {
    "bank": "figure-4.7",
    "bank-collected": "figure-4.8",
    "pattern": "figure-4.5",
    "pattern-collected": "figure-4.6",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--train-runs", type=int, default=3, metavar="N", help="trainings timed per bank (median)")
    parser.add_argument("--robustness", action="store_true", help="also: magnitudes x0.5 and x2, incipient, onsets")
    parser.add_argument(
        "--agents", default=",".join(chapter4.SEED), help=f"approaches to run (default {','.join(chapter4.SEED)})"
    )


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    agents = chosen_agents(args)
    err, out = Console(stderr=True), console()
    seeds = list(range(args.seeds))
    results: dict[str, Any] = {"env": ENV, "seeds": seeds, "agents": {}}
    table = Table(
        title=f"Table 4.1 on {ENV} ({len(seeds)} seeds, SNR 60 dB; ours | seed, noise-free)", title_justify="left"
    )
    for name in ("approach", "training time (s)", "detection (%)", "diagnostic accuracy (%)", "false-positive rows",
                 "learned numbers", "settings"):  # fmt: skip
        table.add_column(name, justify="left" if name == "approach" else "right", no_wrap=name == "approach")
    schema = None
    for agent in agents:
        diagnoser, entry = run_agent(agent, args, seeds, err, out)
        schema = diagnoser.schema
        seed_time, seed_det, seed_acc = SEED_ROWS[agent]
        median = entry["train_seconds_median"]
        table.add_row(
            chapter4.SEED[agent]["approach"],
            f"{median:.1f} | {seed_time}",
            f"{entry['detection_pct']:.0f} | {seed_det}",
            f"{entry['diagnostic_accuracy']:.1f} | {seed_acc}",
            f"{entry['false_positive_rows']} of {len(entry['rows'])} | -",
            str(entry["learned_numbers"]),
            str(entry["settings"]),
        )
        results["agents"][agent] = entry
        if args.out is not None:
            path = args.out / f"{FIGURES[agent]}.png"
            if agent.startswith("bank"):
                plot_bank_episode(diagnoser, path, f"{FIGURES[agent]}: {agent}")
            else:
                plot_pattern_episode(diagnoser, path, f"{FIGURES[agent]}: {agent}")
            err.print(f"wrote {path}")
    out.print(table)
    out.print(
        "'learned numbers' (the arrays a trained diagnoser keeps) and 'settings' (its constructor arguments) "
        "replace the dissertation's subjective 'simplicity' column."
    )
    if args.robustness:
        out.print(robustness_table(results, agents, schema))
    if args.json is not None:
        write_json(args.json, results)
    return 0


def chosen_agents(args: argparse.Namespace) -> list[str]:
    """The approaches of ``--agents``, checked (with ``--train-runs``)."""
    if args.train_runs < 1:
        raise ValueError(f"--train-runs must be >= 1, got {args.train_runs}")
    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    unknown = [a for a in agents if a not in SEED_ROWS]
    if unknown:
        raise ValueError(f"--agents: unknown {unknown}; allowed: {', '.join(SEED_ROWS)}")
    return agents


def run_agent(agent: str, args: argparse.Namespace, seeds: list[int], err: Any, out: Any) -> tuple[Any, dict]:
    """Train ``agent`` ``--train-runs`` times, run the last one on every fault (and with
    ``--robustness`` the variants); the diagnoser and its JSON entry."""
    times = []
    for _ in range(args.train_runs):
        with err.status(f"training {agent}"):
            trained = train(agent, ENV, {}, params=table_preset(agent, "SeriesPlant"))
        times.append(trained.train_seconds)
    diagnoser = trained.diagnoser
    schema = diagnoser.schema
    scenarios = [[], *([FaultSpec(c, m)] for c, m in schema.system_states[1:])]
    t0 = time.perf_counter()
    with err.status(f"running {agent} on {len(scenarios) * len(seeds)} episodes"):
        records = evaluate(ENV, diagnoser, scenarios, seeds)
    err.print(
        f"{agent}: trained in {statistics.median(times):.1f} s (median of {len(times)}), ran in {time.perf_counter() - t0:.0f} s"
    )
    rows = [fault_row(r, schema) for r in records]
    entry: dict[str, Any] = {
        "train_seconds": times,
        "train_seconds_median": statistics.median(times),
        "rows": rows,
        **summary(rows),
        "diagnose_seconds": sum(r.diagnose_seconds for row in records for r in row),
        "samples": sum(r.length for row in records for r in row),
    }
    out.print(render_rows(rows, f"{agent} on {ENV}"))
    if args.robustness:
        entry["robustness"] = {}
        for label, scen in variants(schema, ONSETS).items():
            with err.status(f"{agent}: {label}"):
                vrows = [fault_row(r, schema) for r in evaluate(ENV, diagnoser, scen, seeds)]
            entry["robustness"][label] = {"rows": vrows, **summary(vrows)}
            err.print(
                f"{agent} {label}: detection {entry['robustness'][label]['detection_pct']:.0f}%, accuracy {entry['robustness'][label]['diagnostic_accuracy']:.1f}%"
            )
    approach = chapter4.Approach(agent, diagnoser, statistics.median(times), {}, rows)
    entry["learned_numbers"], entry["settings"] = approach.learned_numbers, approach.settings
    return diagnoser, entry


def robustness_table(results: dict[str, Any], agents: list[str], schema: Any) -> Any:
    """Per variant the agents' diagnostic accuracy (detection)."""
    from rich.table import Table

    rob = Table(title="Robustness (not trained on): diagnostic accuracy % (detection %)", title_justify="left")
    rob.add_column("variant")
    for agent in agents:
        rob.add_column(agent, justify="right")
    for label in variants(schema, ONSETS):
        cells = [results["agents"][a]["robustness"][label] for a in agents]
        rob.add_row(label, *(f"{c['diagnostic_accuracy']:.1f} ({c['detection_pct']:.0f})" for c in cells))
    return rob


def plot_bank_episode(diagnoser: Any, path: Any, title: str) -> Any:
    """The dissertation's figures 4.7/4.8: per bank the residual energy of every model (log scale)
    and the label against the truth, for one episode with a fault in each block."""
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = gym.make(ENV, disable_env_checker=True)
    faults = [
        FaultSpec("tf1", "gain", onset=150, duration=250, profile="incipient", rise=40),
        FaultSpec("tf2", "bias", onset=550, duration=250),
    ]
    diagnoser.trace = []
    try:
        record = run_episode(env, diagnoser, faults, seed=0)
    finally:
        env.close()
    trace, diagnoser.trace = diagnoser.trace, None
    schema = diagnoser.schema
    t = (np.array([step["t"] for step in trace]) - 1) * schema.dt  # each decision's last sample
    x = np.array([step["x"] for step in trace])
    units = diagnoser.units
    fig, axes = plt.subplots(
        len(units) + len(schema.components),
        1,
        sharex=True,
        figsize=(10, 2.2 * (len(units) + len(schema.components))),
        constrained_layout=True,
    )
    for ax, (u, unit) in zip(axes, enumerate(units), strict=False):
        for i, m in enumerate(np.flatnonzero(diagnoser.models.unit_of == u)):
            ax.semilogy(t, np.maximum(x[:, m], 1e-3), lw=0.9, label=unit.modes[i])
        ax.axhline(1.0, color="k", lw=0.5, ls=":")
        ax.set_ylabel(f"{unit.name}\nresidual energy x")
        ax.legend(loc="upper right", fontsize=7, ncol=len(unit.modes))
    for ax, (c, comp) in zip(axes[len(units) :], enumerate(schema.components), strict=True):
        samples = np.arange(record.length) * schema.dt
        ax.step(samples, record.truth[: record.length, c], where="post", color="k", lw=1.5, label="truth")
        ax.step(samples, record.labels[: record.length, c], where="post", color="tab:orange", lw=1, label="label")
        ax.set_yticks(range(len(comp.labels)), comp.labels, fontsize=7)
        ax.set_ylabel(comp.name)
        ax.legend(loc="upper left", fontsize=7)
    for ax in axes:
        for spec in faults:
            ax.axvspan(spec.onset * schema.dt, spec.end * schema.dt, color="tab:red", alpha=0.08, lw=0)
    axes[-1].set_xlabel("time [s]  (red: fault; tf1 gain incipient, tf2 bias abrupt)")
    fig.suptitle(title)
    return save_figure(fig, path)
