"""Pieces every reproduction uses: the agents option, consoles, a progress bar."""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Callable, Iterator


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
