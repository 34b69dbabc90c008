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


class SweepStore:
    """The results of one sweep in folder ``path``."""

    def __init__(self, path: str | Path, settings: dict[str, Any] | None = None):
        """Open ``path``; with ``settings``, create it or check that it was started with them."""
        self.folder = Path(path)
        file = self.folder / FILE
        if settings is None and not file.exists():
            raise ValueError(f"{self.folder} holds no sweep ({FILE} is missing)")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(file, timeout=30)
        self.db.executescript(_SCHEMA)
        stored = self.manifest.get("settings")
        if settings is not None:
            if stored is None:
                with self.db:
                    self.db.execute("INSERT INTO manifest VALUES ('settings', ?)", (json.dumps(settings),))
                    self.db.execute("INSERT INTO manifest VALUES ('versions', ?)", (json.dumps(versions()),))
                    self.db.execute("INSERT INTO manifest VALUES ('started', ?)", (json.dumps(time.time()),))
            elif stored != settings:
                diff = [
                    f"{k}: {stored.get(k)!r} there, {settings.get(k)!r} now"
                    for k in settings
                    if stored.get(k) != settings.get(k)
                ]
                self.db.close()
                raise ValueError(
                    f"{self.folder} holds a sweep started with other settings ({'; '.join(diff)}); "
                    "give the same arguments to resume it, or another --out"
                )

    @property
    def manifest(self) -> dict[str, Any]:
        return {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM manifest")}

    def put_manifest(self, key: str, value: Any) -> None:
        """Record (or replace) one manifest entry, e.g. what a training job cost."""
        with self.db:
            self.db.execute("INSERT OR REPLACE INTO manifest VALUES (?, ?)", (key, json.dumps(value)))

    def finished(self) -> set[str]:
        """Ids of the tasks with a result (done or failed)."""
        return {row[0] for row in self.db.execute("SELECT id FROM tasks")}

    def put(self, task: Task, result: dict[str, Any]) -> None:
        """Record one task's result in its own transaction."""
        with self.db:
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
