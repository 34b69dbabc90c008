"""``fdd-bench list`` (envs and diagnosers) and ``fdd-bench run`` (train a diagnoser, run it on every fault and score it)."""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym

import fdd_envs
from agents import Budget, available
from benchmarks.cli.common import UsageError, key_values, stdout_console
from benchmarks.results import check_output, write_json
from benchmarks.runner import evaluate, train
from benchmarks.table import fault_row, render_rows
from fdd_envs import schema_of
from fdd_envs.core.faults import parse_fault_list


def add_parser(sub: argparse._SubParsersAction) -> None:
    sub.add_parser("list", help="envs with their components and modes; diagnosers").set_defaults(func=cmd_list)
    run = sub.add_parser("run", help="train a diagnoser, run it on every fault and score it")
    run.set_defaults(func=cmd_run)
    run.add_argument("--env", default="fdd_envs/SeriesPlant-v0", help="env id (see `fdd-bench list`)")
    run.add_argument("--agent", default="cusum", help="diagnoser: short name or module:Class")
    run.add_argument(
        "--snr",
        type=float,
        default=None,
        metavar="DB",
        help="SNR in dB for every noise group (env default if left out)",
    )
    run.add_argument("--seeds", type=int, default=5, metavar="N", help="evaluation seeds 0..N-1 per fault (default 5)")
    run.add_argument("--faults", default="all", metavar="all|LIST", help="'all' or component.mode,... (default all)")
    run.add_argument(
        "--budget", type=int, default=None, metavar="EPISODES", help="training episodes (diagnoser default if left out)"
    )
    run.add_argument(
        "--env-param", action="append", default=[], metavar="KEY=VALUE", help="env config override (repeatable)"
    )
    run.add_argument(
        "--agent-param", action="append", default=[], metavar="KEY=VALUE", help="diagnoser argument (repeatable)"
    )
    run.add_argument("--out", type=Path, default=None, metavar="DIR", help="write results.json and episode.png here")
    run.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the results as JSON")


def cmd_list(args: argparse.Namespace) -> int:
    from rich.table import Table

    console = stdout_console()
    envs = Table(title="envs", title_justify="left")
    for name in ("id", "component", "inputs -> outputs", "modes"):
        envs.add_column(name)
    for env_id in fdd_envs.ENV_IDS:
        env = gym.make(env_id, disable_env_checker=True)
        schema = schema_of(env)
        env.close()
        for i, c in enumerate(schema.components):
            envs.add_row(
                env_id if i == 0 else "", c.name, f"{', '.join(c.inputs)} -> {', '.join(c.outputs)}", ", ".join(c.modes)
            )
    console.print(envs)
    agents = Table(title="diagnosers", title_justify="left")
    agents.add_column("name")
    agents.add_column("class")
    for name, target in available().items():
        agents.add_row(name, target)
    console.print(agents)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    if args.env not in gym.registry:
        raise UsageError(f"unknown env {args.env!r}; known: {', '.join(fdd_envs.ENV_IDS)}")
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.budget is not None and args.budget < 1:
        raise UsageError(f"--budget must be >= 1, got {args.budget}")
    check_output(args.json, "--json")
    if check_output(args.out, "--out", folder=True) is not None:
        check_output(args.out / "results.json", "--out")
        check_output(args.out / "episode.png", "--out")
    env_kwargs = key_values(args.env_param, "--env-param")
    if args.snr is not None:
        env_kwargs["snr_db"] = args.snr
    probe = gym.make(args.env, disable_env_checker=True, **env_kwargs)  # checks the env arguments
    schema = schema_of(probe)
    snr_db = probe.unwrapped.config.get("snr_db")
    probe.close()
    faults = parse_fault_list(args.faults, schema)
    scenarios = [[], *([f] for f in faults)]
    seeds = list(range(args.seeds))
    err = Console(stderr=True)
    with err.status(f"training {args.agent} on {args.env}"):
        trained = train(
            args.agent,
            args.env,
            env_kwargs,
            Budget(episodes=args.budget),
            key_values(args.agent_param, "--agent-param"),
        )
    err.print(f"trained {args.agent} in {trained.train_seconds:.1f} s")
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    records: list = []
    interrupted = False
    with Progress(*columns, console=err, transient=True) as bar:
        task = bar.add_task("episodes", total=len(scenarios) * len(seeds))
        try:
            for scenario in scenarios:
                records += evaluate(
                    args.env, trained.diagnoser, [scenario], seeds, env_kwargs, lambda: bar.advance(task)
                )
        except KeyboardInterrupt:
            interrupted = True  # keep the finished scenarios: write them, marked incomplete
    rows = [fault_row(r, schema) for r in records]
    result = {
        "env": args.env,
        "agent": args.agent,
        "snr_db": snr_db,
        "seeds": seeds,
        "env_kwargs": env_kwargs,
        "complete": not interrupted,
        "train_seconds": trained.train_seconds,
        "diagnose_seconds": sum(r.diagnose_seconds for row in records for r in row),
        "rows": rows,
    }
    title = f"{args.agent} on {args.env} (SNR {snr_db} dB, {len(seeds)} seeds)" + (
        " - INTERRUPTED" if interrupted else ""
    )
    if rows:
        stdout_console().print(render_rows(rows, title))
    if args.json is not None:
        write_json(args.json, result)
    if args.out is not None:
        write_json(args.out / "results.json", result)
        if records:
            from benchmarks.plots import plot_episode

            shown = records[1][0] if len(records) > 1 else records[0][0]
            png = plot_episode(shown, schema, args.out / "episode.png", f"{args.agent} on {args.env}")
            err.print(f"wrote {args.out / 'results.json'} and {png}")
    if interrupted:
        err.print(f"interrupted: {len(rows)} of {len(scenarios)} rows finished and written")
        return 130
    return 0
