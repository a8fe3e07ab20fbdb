"""Files of the agents' commands: atomic writes (a run killed at any moment leaves the old file or the new one),
the JSON documents they keep (``metrics.json``), and the check of a folder to write into."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def read_json_document(path: str | Path) -> dict[str, Any]:
    """The JSON object in ``path`` ({} if there is no file); ``ValueError`` naming the file if it is not one."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        document = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}): repair it, or move it away to start it afresh") from err
    if not isinstance(document, dict):
        raise ValueError(f"{path} must hold a JSON object, got {type(document).__name__}: move it away")
    return document


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Have ``write(tmp)`` write a temporary file beside ``path``, then rename it onto ``path``.

    The rename is atomic, so a run killed at any moment leaves either the old file or the new one, never a
    torn one. The temporary name keeps the suffix (SB3 appends ``.zip`` to names without it).
    """
    path = Path(path)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        with tmp.open("rb") as f:
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)  # mkstemp makes the file private; give it the permissions of a new file
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def check_parent_folder(path: str | Path, option: str) -> Path:
    """``path``, a folder to make files in (it may not exist yet); ``FileExistsError`` naming ``option`` if it,
    or the nearest of its parents that exists, is a file."""
    path = Path(path)
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        where = f"{option} {path}" if existing == path else f"{option} {path}: {existing}"
        raise FileExistsError(f"{where} is a file, not a folder: choose another {option}")
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))
