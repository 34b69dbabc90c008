"""A sweep's results on disk: one SQLite file, a manifest and one row per finished task.

Each task's result is committed in its own transaction as soon as it arrives, so a sweep killed
at any point leaves every finished task and nothing half-written (SQLite's journal); started
again it skips them. The manifest holds the sweep's settings and the versions that made it; a
folder started with other settings is refused rather than mixed.
"""

from __future__ import annotations

import contextlib
import json
import platform
import sqlite3
import time
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from benchmarks.sweep import Task

FILE = "sweep.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS manifest (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS tasks (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, env TEXT NOT NULL, agent TEXT, snr REAL, magnitude REAL,
    scenario TEXT NOT NULL, seed_index INTEGER NOT NULL, seed INTEGER NOT NULL,
    status TEXT NOT NULL, error TEXT, result TEXT NOT NULL, finished REAL NOT NULL
);
"""


def versions() -> dict[str, str]:
    """Versions of what produced the results (recorded, not compared)."""
    out = {"python": platform.python_version()}
    for dist in ("fdd-bench", "numpy", "scipy", "gymnasium", "torch"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[dist] = metadata.version(dist)
    return out


class StoreError(ValueError):
    """The store cannot be read or written; one line, and the file is left as it was (every
    task's result is its own transaction: a failed write loses that one row, nothing else)."""


class SweepStore:
    """The results of one sweep in folder ``path``."""

    def __init__(self, path: str | Path, settings: dict[str, Any] | None = None, *, read_only: bool = False):
        """Open ``path``; with ``settings``, create it or check that it was started with them
        (and that it can be written); without, open an existing store (nothing is created), and
        with ``read_only`` through SQLite's read-only mode (a report: nothing can change)."""
        self.folder = Path(path)
        self.file = file = self.folder / FILE
        if read_only and settings is not None:
            raise ValueError("a store opened read-only takes no settings")
        if settings is None and not file.is_file():
            what = "is not a file" if file.exists() else "is missing"
            raise ValueError(f"{self.folder} holds no sweep ({FILE} {what})")
        try:
            if read_only:
                self.db = sqlite3.connect(f"{file.resolve().as_uri()}?mode=ro", uri=True, timeout=30)
            elif settings is None:
                self.db = sqlite3.connect(file, timeout=30)
            else:
                self.folder.mkdir(parents=True, exist_ok=True)
                self.db = sqlite3.connect(file, timeout=30)
        except (OSError, sqlite3.Error) as exc:
            raise StoreError(f"{file} cannot be opened: {_reason(exc)}") from None
        try:
            self._check(settings)
        except BaseException:
            self.db.close()
            raise

    def _check(self, settings: dict[str, Any] | None) -> None:
        with self._errors("cannot be read as a sweep store"):
            if settings is None:
                tables = {row[0] for row in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
                if not {"manifest", "tasks"} <= tables:
                    raise StoreError(f"{self.file} holds no sweep results (no manifest and tasks tables)")
            else:
                self.db.executescript(_SCHEMA)
            stored = self.manifest.get("settings")
        if settings is None:
            if not isinstance(stored, dict):
                raise StoreError(f"{self.file} holds no sweep settings in its manifest")
            return
        if stored is None:
            with self._errors("cannot be written"), self.db:
                self.db.execute("INSERT INTO manifest VALUES ('settings', ?)", (json.dumps(settings),))
                self.db.execute("INSERT INTO manifest VALUES ('versions', ?)", (json.dumps(versions()),))
                self.db.execute("INSERT INTO manifest VALUES ('started', ?)", (json.dumps(time.time()),))
        elif stored != settings:
            diff = [
                f"{k}: {stored.get(k)!r} there, {settings.get(k)!r} now"
                for k in settings
                if stored.get(k) != settings.get(k)
            ]
            raise ValueError(
                f"{self.folder} holds a sweep started with other settings ({'; '.join(diff)}); "
                "give the same arguments to resume it, or another --out"
            )
        else:  # resumed: find out now, not after the first task's work, that it cannot be written
            with self._errors("cannot be written"):
                self.db.execute("BEGIN IMMEDIATE")
                self.db.execute("ROLLBACK")

    @contextlib.contextmanager
    def _errors(self, what: str) -> Iterator[None]:
        try:
            yield
        except (sqlite3.Error, json.JSONDecodeError, OSError) as exc:
            raise StoreError(f"{self.file} {what}: {_reason(exc)}") from None

    @property
    def manifest(self) -> dict[str, Any]:
        with self._errors("cannot be read"):
            return {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM manifest")}

    def put_manifest(self, key: str, value: Any) -> None:
        """Record (or replace) one manifest entry, e.g. what a training job cost."""
        with self._errors("cannot be written"), self.db:
            self.db.execute("INSERT OR REPLACE INTO manifest VALUES (?, ?)", (key, json.dumps(value)))

    def finished(self, failed: bool = True) -> set[str]:
        """Ids of the tasks with a result (done or, with ``failed``, failed)."""
        query = "SELECT id FROM tasks" + ("" if failed else " WHERE status = 'done'")
        with self._errors("cannot be read"):
            return {row[0] for row in self.db.execute(query)}

    def put(self, task: Task, result: dict[str, Any]) -> None:
        """Record one task's result in its own transaction."""
        with self._errors(f"cannot record task {task.id} (the results stored before it are intact)"), self.db:
            self.db.execute(
                "INSERT OR REPLACE INTO tasks VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    task.id, task.kind, task.env, task.agent, task.snr, task.magnitude, task.scenario_name,
                    task.seed_index, task.seed, result["status"], result.get("error"), json.dumps(result), time.time(),
                ),
            )  # fmt: skip

    def rows(self, kind: str | None = None) -> Iterator[dict[str, Any]]:
        """Every stored task as a dict of its columns, ``result`` parsed, in a stable order."""
        query = (
            "SELECT * FROM tasks"
            + (" WHERE kind = ?" if kind else "")
            + " ORDER BY env, agent, snr, magnitude, scenario, seed_index"
        )
        with self._errors("cannot be read"):
            cursor = self.db.execute(query, (kind,) if kind else ())
            names = [c[0] for c in cursor.description]
            for values in cursor:
                row = dict(zip(names, values, strict=True))
                row["result"] = json.loads(row["result"])
                yield row

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _reason(exc: BaseException) -> str:
    text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
    return " ".join(text.split()) or type(exc).__name__
