"""``fdd-bench suite``: the held-out scenario suite of an env (:mod:`benchmarks.suite`), every diagnoser scored on it."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from benchmarks.backends import BACKENDS, run_tasks
from benchmarks.cli.common import UsageError, key_values, pending_tasks, stdout_console, task_progress
from benchmarks.store import SweepStore
from benchmarks.suite.spec import BUILTIN


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "suite",
        help="score diagnosers on the env's held-out scenario suite (the standard score)",
        description="Train each diagnoser through its own fit, then play every episode of the env's "
        "versioned held-out suite (fault sizes over ranges in both directions, onsets anywhere, "
        "abrupt/incipient/intermittent, two faults, fault-free and healthy-variation runs; seeds no "
        "diagnoser trains on) and write the score card: scorecard.json, scorecard.md, PNGs.",
    )
    p.set_defaults(func=cmd_suite)
    p.add_argument("--env", default="fdd_envs/SeriesPlant-v0", metavar="ID", help=f"env id ({', '.join(BUILTIN)})")
    p.add_argument(
        "--agent", nargs="+", default=["cusum"], metavar="NAME", help="diagnosers: short names, module:Class, sb3:DIR"
    )
    p.add_argument(
        "--suite", default=None, metavar="FILE", help="a suite file (TOML) instead of the env's built-in one"
    )
    p.add_argument("--scale", type=float, default=1.0, metavar="X", help="episodes per group times X (default 1)")
    p.add_argument("--snr", type=float, default=None, metavar="DB", help="nominal SNR in dB (env default if left out)")
    p.add_argument(
        "--decision-interval",
        type=int,
        default=None,
        metavar="K",
        help="samples per decision (the env's decision_interval) over the suite's: the same episodes, labelled every K samples",
    )
    p.add_argument(
        "--agent-param", action="append", default=[], metavar="KEY=VALUE", help="diagnoser argument over its preset"
    )
    p.add_argument("--budget", type=int, default=None, metavar="EPISODES", help="training episodes")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle bound (no delay / oracle figures)")
    p.add_argument(
        "--bound",
        action="store_true",
        help="also the isolation bound: the most of each fault's samples a diagnoser could name (slower)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="results folder, resumed if it exists (default results/suite-ENV)",
    )
    p.add_argument("--backend", choices=BACKENDS, default="serial", help="where episodes run (default serial)")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="processes / Ray CPUs (default: all cores)")
    p.add_argument("--ray-address", default=None, metavar="ADDR", help="existing Ray cluster")
    p.add_argument(
        "--validation",
        action="store_true",
        help="the development split: the same distribution at training-range seeds (tune here, report the suite)",
    )
    p.add_argument("--retry-failed", action="store_true", help="on resume, run the failed tasks again")
    p.add_argument("--show", action="store_true", help="print the suite's distribution and episode counts, run nothing")


def cmd_suite(args: argparse.Namespace) -> int:
    from rich.console import Console

    from benchmarks.suite.run import plan, suite_section, suite_settings

    if not args.scale > 0:
        raise UsageError(f"--scale must be > 0, got {args.scale}")
    if args.budget is not None and args.budget < 1:
        raise UsageError(f"--budget must be >= 1, got {args.budget}")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.decision_interval is not None and args.decision_interval < 1:
        raise UsageError(f"--decision-interval must be >= 1, got {args.decision_interval}")
    err = Console(stderr=True)
    settings = suite_settings(
        args.env,
        args.agent,
        args.suite,
        scale=args.scale,
        snr_db=args.snr,
        decision_interval=args.decision_interval,
        agent_params=key_values(args.agent_param, "--agent-param"),
        budget=args.budget,
        oracle=not args.no_oracle,
        bound=args.bound,
        validation=args.validation,
    )
    p = plan(settings)
    if args.show:
        # The distribution as its file gives it, and what this command would play of it.
        section = suite_section(p, settings)
        print(json.dumps(section.pop("distribution") | {"run": section}, indent=2))
        return 0
    out = args.out or Path("results") / f"suite-{p.suite.name.lower()}{'-validation' if args.validation else ''}"
    _check_folder(out)
    from benchmarks.suite.report import headline

    err.print(
        headline({"suite": suite_section(p, settings) | {"split": None}})  # the split said below
        + (
            "; validation seeds from 2**39 (the development split)"
            if args.validation
            else "; seeds from 2**40 (never trained on)"
        )
        + f"; agents {', '.join(args.agent)}"
    )
    with SweepStore(out, settings.to_dict()) as store:
        pending, state = pending_tasks(store, p.tasks, args.retry_failed)
        err.print(f"{out}: {len(p.tasks)} tasks, {state}, {len(pending)} to run on {args.backend}")
        seconds, interrupted = _run(store, p, pending, args, err)
    if interrupted:
        err.print("interrupted: every finished episode is stored; run the same command again to go on")
    cards = write_score_card(out)
    from benchmarks.suite.report import summary_rows

    _print_summary(cards, summary_rows)
    err.print(f"ran {len(pending)} tasks in {seconds:.0f} s; wrote {out / 'scorecard.json'}, scorecard.md and PNGs")
    return 130 if interrupted else 0


def _check_folder(out: Path) -> None:
    """Fail before any work if the results cannot be written."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder")
    probe = out if out.exists() else next((q for q in out.parents if q.exists()), Path("."))
    import os

    if not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: {probe} is not writable")


def _run(store: SweepStore, p: Any, pending: list, args: argparse.Namespace, err: Any) -> tuple[float, bool]:
    failed = 0
    t0 = time.perf_counter()
    trained = dict(store.manifest.get("trained", {}))
    with task_progress(err) as bar:
        progress = bar.add_task("episodes", total=len(pending))

        def on_result(task, result) -> None:
            nonlocal failed
            store.put(task, result)
            failed += result["status"] != "done"
            bar.update(progress, advance=1, description=f"episodes ({failed} failed)" if failed else "episodes")

        def on_trained(job, result) -> None:
            entry = {
                "agent": job.agent,
                "params": job.params,
                "seconds": result.get("seconds"),
                "error": result.get("error"),
            }
            trained[job.key] = entry
            store.put_manifest("trained", trained)
            if result["status"] == "done":
                bar.console.print(f"trained {job.agent} in {result['seconds']:.1f} s")
            else:
                bar.console.print(f"[red]{result['error']}[/red]")

        try:
            run_tasks(args.backend, p.jobs, pending, on_result, on_trained, args.workers, args.ray_address)
        except KeyboardInterrupt:
            return time.perf_counter() - t0, True
    return time.perf_counter() - t0, False


def write_score_card(out: Path) -> dict[str, Any]:
    """Score the run stored in ``out`` and write scorecard.json, scorecard.md and the PNGs there."""
    from benchmarks.results import write_json
    from benchmarks.suite.report import markdown, plot, plot_confusion
    from benchmarks.suite.run import score_cards

    cards = score_cards(out)
    write_json(out / "scorecard.json", cards)
    (out / "scorecard.md").write_text(markdown(cards))
    plot(cards, out / "scorecard.png")
    for agent, card in cards["agents"].items():
        if card["episodes_played"]:
            plot_confusion(card, agent, out / f"confusion-{_file_name(agent)}.png")
    return cards


def _file_name(agent: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in agent)


def _print_summary(cards: dict[str, Any], summary_rows) -> None:
    from rich.table import Table

    from benchmarks.suite.report import headline

    head, rows = summary_rows(cards)
    # The terminal gets the columns people compare first; scorecard.md has them all.
    keep = [i for i, h in enumerate(head) if not h.startswith(("after ramp", "detected within"))]
    table = Table(title=headline(cards), title_justify="left")
    for i in keep:
        table.add_column(head[i], justify="left" if i == 0 else "right")
    for r in rows:
        table.add_row(*(r[i].split(" [")[0] for i in keep))  # the intervals: in scorecard.md
    stdout_console().print(table)
