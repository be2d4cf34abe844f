"""Atomic file output: a reader (or an interrupted run) never sees a half-written file.

Each function writes to a temporary file in the destination's own folder (same file system),
flushes it to disk, then renames it over the destination with :func:`os.replace`, which POSIX
and Windows make atomic. On any error the temporary file is removed and the destination is left
as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from .errors import FtcError


class OutputPathError(FtcError, OSError):
    """An output location that does not exist as a folder or cannot be written."""


def check_output_dir(path: str | Path) -> Path:
    """Create ``path`` (and parents) if needed and check it is a writable folder.

    Raises :class:`OutputPathError` naming the path otherwise, so a run fails before its first
    episode rather than after its last one.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"output path {p} exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".probe-"):
            pass
    except OSError as exc:
        raise OutputPathError(f"output folder {p} cannot be written: {exc}") from exc
    return p


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on a clean exit it replaces ``path`` atomically."""
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)  # mkstemp's 0600 would survive the rename
    encoding = None if "b" in mode else "utf-8"
    try:
        with os.fdopen(fd, mode, encoding=encoding) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_json(path: str | Path, data: Any, default: Callable[[Any], Any] | None = None) -> Path:
    """Write ``data`` as indented JSON with a final newline, atomically."""
    return write_text(path, json.dumps(data, indent=2, default=default) + "\n")
