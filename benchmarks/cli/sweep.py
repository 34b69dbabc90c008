"""``fdd-bench sweep``: many envs, agents, SNRs, magnitudes, faults and seeds, resumable, on any backend."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from benchmarks.backends import BACKENDS, run_tasks
from benchmarks.cli.common import UsageError, key_values, pending_tasks, task_progress
from benchmarks.results import check_output
from benchmarks.store import SweepStore
from benchmarks.sweep import Settings, Task, TrainJob, build_grid


def _grid(items: list[str]) -> dict[str, list[Any]]:
    """``KEY=V1,V2,...`` -> ``{KEY: [V1, V2, ...]}`` (values read as JSON when they parse)."""
    out: dict[str, list[Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key or not raw:
            raise UsageError(f"--agent-grid takes KEY=V1,V2,..., got {item!r}")
        values = []
        for text in raw.split(","):
            try:
                values.append(json.loads(text))
            except json.JSONDecodeError:
                values.append(text)
        out[key] = values
    return out


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a grid of envs x agents x SNR x magnitudes x faults x seeds into a folder")
    p.set_defaults(func=cmd_sweep)
    p.add_argument("--env", nargs="+", default=["fdd_envs/SeriesPlant-v0"], metavar="ID", help="env ids")
    p.add_argument(
        "--agent", nargs="+", default=["cusum"], metavar="NAME", help="diagnosers (short name or module:Class)"
    )
    p.add_argument(
        "--snr", nargs="+", type=float, default=None, metavar="DB", help="SNRs in dB (env default if left out)"
    )
    p.add_argument(
        "--magnitude",
        nargs="+",
        type=float,
        default=[1.0],
        metavar="X",
        help="fault sizes relative to each mode's default (1 = default, 0.5 = half its deviation from no fault)",
    )
    p.add_argument("--faults", default="all", metavar="all|LIST", help="'all' or component.mode,... (default all)")
    p.add_argument("--seeds", type=int, default=5, metavar="N", help="episodes per scenario (default 5)")
    p.add_argument("--root-seed", type=int, default=0, metavar="S", help="root of every episode seed (default 0)")
    p.add_argument("--env-param", action="append", default=[], metavar="KEY=VALUE", help="env config override")
    p.add_argument(
        "--agent-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="diagnoser argument, to each agent that takes it",
    )
    p.add_argument(
        "--agent-grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="one agent variant per value, e.g. false_alarm_rate=1e-2,1e-4,1e-6 (the delay/false-alarm trade-off)",
    )
    p.add_argument(
        "--train-snr", type=float, default=None, metavar="DB", help="train at this SNR (default: each --snr)"
    )
    p.add_argument("--budget", type=int, default=None, metavar="EPISODES", help="training episodes")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle-bound tasks")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="results folder (resumed if it exists)")
    p.add_argument("--backend", choices=BACKENDS, default="serial", help="where tasks run (default serial)")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="processes / Ray CPUs (default: all cores)")
    p.add_argument(
        "--ray-address", default=None, metavar="ADDR", help="existing Ray cluster (default: RAY_ADDRESS or a local Ray)"
    )
    p.add_argument(
        "--task-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop a task that runs longer and record it as failed (default: no limit; training has none)",
    )
    p.add_argument("--retry-failed", action="store_true", help="on resume, run the failed tasks again")


def settings_from_args(args: argparse.Namespace) -> Settings:
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.root_seed < 0:
        raise UsageError(f"--root-seed must be >= 0, got {args.root_seed}")
    if args.budget is not None and args.budget < 1:
        raise UsageError(f"--budget must be >= 1, got {args.budget}")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.task_timeout is not None and not 0 < args.task_timeout < math.inf:
        raise UsageError(f"--task-timeout must be a positive number of seconds, got {args.task_timeout:g}")
    return Settings(
        envs=tuple(args.env),
        agents=tuple(args.agent),
        snrs=tuple(args.snr) if args.snr else (None,),
        magnitudes=tuple(args.magnitude),
        faults=args.faults,
        seeds=args.seeds,
        root_seed=args.root_seed,
        env_params=key_values(args.env_param, "--env-param"),
        agent_params=key_values(args.agent_param, "--agent-param"),
        agent_grid=_grid(args.agent_grid),
        train_snr=args.train_snr,
        budget=args.budget,
        oracle=not args.no_oracle,
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    from rich.console import Console

    settings = settings_from_args(args)
    check_output(args.out, "--out", folder=True)
    jobs, tasks = build_grid(settings)
    err = Console(stderr=True)
    with SweepStore(args.out, settings.to_dict()) as store:
        pending, state = pending_tasks(store, tasks, args.retry_failed)
        err.print(f"sweep {args.out}: {len(tasks)} tasks, {state}, {len(pending)} to run on {args.backend}")
        failed = 0
        t0 = time.perf_counter()
        with task_progress(err) as bar:
            progress = bar.add_task("tasks", total=len(pending))

            def on_result(task: Task, result: dict[str, Any]) -> None:
                nonlocal failed
                store.put(task, result)
                failed += result["status"] != "done"
                bar.update(progress, advance=1, description=f"tasks ({failed} failed)" if failed else "tasks")

            def on_trained(job: TrainJob, result: dict[str, Any]) -> None:
                if result["status"] == "done":
                    bar.console.print(
                        f"trained {job.agent} {job.params or ''} on {job.env} in {result['seconds']:.1f} s"
                    )
                else:
                    bar.console.print(f"[red]{result['error']}[/red]")

            run_tasks(
                args.backend, jobs, pending, on_result, on_trained, args.workers, args.ray_address, args.task_timeout
            )
        seconds = time.perf_counter() - t0
    err.print(
        f"ran {len(pending)} tasks in {seconds:.1f} s ({failed} failed); "
        f"`fdd-bench report {args.out}` writes the tables and plots"
    )
    return 0
