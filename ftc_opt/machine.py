"""Name the machine and the code version that produced a result (for result files and benches).

Timings quoted in ``docs/`` are only comparable on the same machine, so every result file carries
:func:`machine_description` (CPU model, core count, OS, Python and key package versions) and
:func:`git_commit` (short hash of the repository, when the package runs from a git checkout);
:func:`provenance` and :func:`git_describe` add whether the work tree had uncommitted changes.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

KEY_PACKAGES: tuple[str, ...] = ("numpy", "mujoco", "pin", "casadi", "proxsuite", "qpsolvers")
"""Distributions whose versions :func:`machine_description` reports (when installed)."""

REPO_ROOT = Path(__file__).resolve().parent.parent
"""Folder holding the ``ftc_opt`` package (the repository root for an editable install)."""


def cpu_model() -> str:
    """CPU model name from ``/proc/cpuinfo`` (Linux), else :func:`platform.processor`."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Model", "Hardware") and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


@functools.cache
def machine_description() -> str:
    """One line naming the machine, e.g.
    ``"Intel(R) Xeon(R) Processor, 2 cores, Linux-6.1 x86_64, Python 3.11.7, numpy 2.4.6, ..."``.

    The core count is the number of CPUs this process may run on (``os.sched_getaffinity``
    where available), which is what bounds a benchmark.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    parts = [
        cpu_model(),
        f"{cores} cores",
        f"{platform.system()}-{platform.release().split('-')[0]} {platform.machine()}",
        f"Python {platform.python_version()}",
    ]
    for dist in KEY_PACKAGES:
        v = _version(dist)
        if v is not None:
            parts.append(f"{dist} {v}")
    return ", ".join(parts)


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
