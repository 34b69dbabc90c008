"""What every ``fdd-bench`` subcommand shares: the usage error, the parser that raises it, flag parsing."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, NoReturn


class UsageError(ValueError):
    """A bad argument: reported in one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """An argparse parser that raises :class:`UsageError` instead of exiting, so ``main`` reports it."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def key_values(items: list[str], flag: str) -> dict[str, Any]:
    """``key=value`` pairs; values are read as JSON when they parse (numbers, lists, null)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise UsageError(f"{flag} takes key=value, got {item!r}")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


def pending_tasks(store: Any, tasks: list[Any], retry_failed: bool) -> tuple[list[Any], str]:
    """The tasks a resumed run still has to do (with ``retry_failed``, the failed ones too) and
    a line saying what is done."""
    done, finished = store.finished(failed=False), store.finished()
    failed = len((finished - done) & {t.id for t in tasks})
    pending = [t for t in tasks if t.id not in (done if retry_failed else finished)]
    state = f"{len(tasks) - len(pending)} already done"
    if retry_failed:
        state += f", {failed} failed to run again"
    elif failed:
        state += f" ({failed} failed)"
    return pending, state


def stdout_console():
    """A console for tables; wide when the output is a file or a pipe, where nothing wraps it."""
    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=120)


def task_progress(console: Any) -> Any:
    """A transient bar of tasks done, with the time taken and left (rich), on ``console``."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    return Progress(*columns, TimeRemainingColumn(), console=console, transient=True)
