"""Pieces every reproduction uses: the agents option, consoles, a progress bar, the
robustness scenarios (what the diagnosers were not trained on) and their summary."""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import numpy as np

from fdd_envs import FaultSpec, PlantSchema


def agents_argument(parser: argparse.ArgumentParser, default: list[str]) -> None:
    parser.add_argument(
        "--agents",
        nargs="+",
        default=default,
        metavar="AGENT",
        help=f"approaches to run (default: {' '.join(default)})",
    )


def console():
    """Stdout console, wide when piped (nothing wraps it there)."""
    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=140)


@contextlib.contextmanager
def progress_bar(what: str, total: int) -> Iterator[Callable[[], None]]:
    """A transient progress bar on stderr; yields the function that advances it."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(what, total=total)
        yield lambda: bar.advance(task)


def variants(schema: PlantSchema, onsets: tuple[int, ...]) -> dict[str, list[list[FaultSpec]]]:
    """Scenario sets the diagnosers were not trained on, by name: every fault at half and
    twice its default size (within its range), incipient, and at other onsets [samples]."""
    base = [FaultSpec(c, m) for c, m in schema.system_states[1:]]

    def scaled(spec: FaultSpec, k: float) -> FaultSpec:
        mode = schema.component(spec.component).fault(spec.mode)
        size = mode.magnitude_at(k)
        return replace(spec, magnitude=float(np.clip(size, mode.low, mode.high)))

    out = {
        "magnitude x0.5": [[scaled(s, 0.5)] for s in base],
        "magnitude x2": [[scaled(s, 2.0)] for s in base],
        "incipient (rise 100)": [[replace(s, profile="incipient", rise=100)] for s in base],
    }
    out.update({f"onset {t}": [[replace(s, onset=t)] for s in base] for t in onsets})
    return out


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Detection (% of fault runs), mean diagnostic accuracy, rows with false positives."""
    faults = [r for r in rows if r["mode"] != "healthy"]
    runs = sum(r["runs"] for r in faults)
    return {
        "detection_pct": 100.0 * sum(r["detected_runs"] for r in faults) / runs,
        "diagnostic_accuracy": float(np.mean([r["diagnostic_accuracy"] for r in faults])),
        "false_positive_rows": sum(bool(r["false_positives"]) for r in rows),
    }
