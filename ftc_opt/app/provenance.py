"""The code version that produced a result: the commit and whether the work tree was dirty.

Every result file the application writes carries :func:`provenance` (``{"commit", "dirty"}``);
:func:`git_describe` gives the same as one string. Outside a git checkout (an installed wheel)
both are None.
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
"""Folder holding the ``ftc_opt`` package (the repository root for an editable install)."""


def _git(root: Path | None, *args: str) -> str | None:
    """Stdout of ``git -C <root> <args>`` (stripped), or None when git is missing, fails, or
    ``root`` is not a git work tree.

    With ``root=None`` the folder is :data:`REPO_ROOT`, and only when it is the top of a
    checkout (it holds ``.git``): an installed package's parent (``site-packages``) may sit
    inside an unrelated repository, e.g. a virtual environment inside a checkout, whose commit
    does not describe the installed code.
    """
    if root is None:
        if not (REPO_ROOT / ".git").exists():
            return None
        root = REPO_ROOT
    try:
        out = subprocess.run(
            ["git", "-C", str(root), *args],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.cache
def git_commit(root: Path | None = None) -> str | None:
    """Short git hash of HEAD of the repository at ``root`` (default :data:`REPO_ROOT`).

    None when git is missing or ``root`` is not inside a git work tree. Cached per process and
    ``root``; :func:`provenance` asks git afresh.
    """
    return _git(root, "rev-parse", "--short", "HEAD") or None


def provenance(root: Path | None = None) -> dict[str, str | bool | None]:
    """The code version at ``root`` (default :data:`REPO_ROOT`) as
    ``{"commit": <short hash>, "dirty": <bool>}``.

    ``dirty`` is True when tracked files have uncommitted changes, staged or not
    (``git status --porcelain --untracked-files=no`` is not empty); untracked files do not
    count. Both are None outside a git checkout (or without git). Nothing is cached: the commit
    and the work tree may change while a process runs, and the two values describe the same
    moment.
    """
    commit = _git(root, "rev-parse", "--short", "HEAD") or None
    if commit is None:
        return {"commit": None, "dirty": None}
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def git_describe(root: Path | None = None) -> str | None:
    """The short hash of HEAD, suffixed ``-dirty`` when tracked files have uncommitted changes
    (e.g. ``"4a6a599"`` or ``"4a6a599-dirty"``); None outside a git checkout."""
    prov = provenance(root)
    commit = prov["commit"]
    if not isinstance(commit, str):
        return None
    return f"{commit}-dirty" if prov["dirty"] else commit
