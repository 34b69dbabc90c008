"""Result files: JSON written atomically, so a crash leaves the old file or the new one; output
paths checked before any work, so that no run's results are lost to a path that cannot be written."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def jsonable(value: Any) -> Any:
    """JSON form of numpy values and FaultSpecs (``default=`` of ``json.dumps``)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "to_dict"):
        return value.to_dict()
    raise TypeError(f"not JSON-serialisable: {value!r}")


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=jsonable))
    tmp.replace(path)
    return path


def check_output(path: Path | None, flag: str, folder: bool = False) -> Path | None:
    """Refuse ``path`` in one line if it cannot be written: a folder given for a file (or a file
    for a folder), a path under a file, or a place this process may not write. Nothing is created.

    ``folder``: ``path`` is a folder to write into (made if missing); else a file (replaced if
    it exists).
    """
    if path is None:
        return None
    path = Path(path)
    want = "folder" if folder else "file"
    if path.exists() or path.is_symlink():
        if folder and not path.is_dir():
            raise ValueError(f"{flag} {path} is a file, not a folder")
        if not folder and path.is_dir():
            raise ValueError(f"{flag} {path} is a folder; give a file name")
        if not folder and not path.is_file():
            raise ValueError(f"{flag} {path} is not a regular file")
    base = path if folder and path.is_dir() else path.parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise ValueError(f"{flag} {path}: {base} is a file, so no {want} can be made under it")
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as exc:
        raise ValueError(f"{flag} {path} cannot be written: {base}: {exc.strerror or exc}") from None
    return path
