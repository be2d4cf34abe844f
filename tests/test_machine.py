"""Machine and code-version description: provenance of a git work tree, clean or dirty."""

from __future__ import annotations

import platform
import shutil
import subprocess
from pathlib import Path

import pytest

from ftc_opt.app.provenance import git_commit, git_describe, provenance
from ftc_opt.machine import blas_core, machine_description

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(repo: Path, *args: str) -> str:
    """Run git in ``repo`` with a throw-away identity, ignoring the user's global settings."""
    out = subprocess.run(
        [
            "git",
            "-C",
            str(repo),
            "-c",
            "user.name=ftc test",
            "-c",
            "user.email=ftc@example.invalid",
            "-c",
            "commit.gpgsign=false",
            *args,
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


@pytest.fixture
def isolated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A temporary folder that git does not look above (so no enclosing repository is found)."""
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    monkeypatch.setenv("GIT_CONFIG_NOSYSTEM", "1")
    monkeypatch.setenv("GIT_CONFIG_GLOBAL", "/dev/null")
    folder = tmp_path / "work"
    folder.mkdir()
    return folder


@needs_git
def test_provenance_goes_from_clean_to_dirty(isolated: Path) -> None:
    _git(isolated, "init", "-q")
    (isolated / "a.txt").write_text("one\n")
    _git(isolated, "add", "a.txt")
    _git(isolated, "commit", "-q", "-m", "first")
    short = _git(isolated, "rev-parse", "--short", "HEAD")

    assert provenance(isolated) == {"commit": short, "dirty": False}
    assert git_describe(isolated) == short
    assert git_commit(isolated) == short

    (isolated / "untracked.txt").write_text("not part of the tree\n")
    assert provenance(isolated)["dirty"] is False  # untracked files do not count

    (isolated / "a.txt").write_text("two\n")
    assert provenance(isolated) == {"commit": short, "dirty": True}
    assert git_describe(isolated) == f"{short}-dirty"

    _git(isolated, "add", "a.txt")  # staged but not committed is still dirty
    assert provenance(isolated)["dirty"] is True

    _git(isolated, "commit", "-q", "-m", "second")
    second = _git(isolated, "rev-parse", "--short", "HEAD")
    assert provenance(isolated) == {"commit": second, "dirty": False}
    assert git_describe(isolated) == second


@needs_git
def test_provenance_of_a_repository_without_commits_is_none(isolated: Path) -> None:
    _git(isolated, "init", "-q")
    assert provenance(isolated) == {"commit": None, "dirty": None}
    assert git_describe(isolated) is None


def test_provenance_outside_a_checkout_is_none(isolated: Path) -> None:
    assert provenance(isolated) == {"commit": None, "dirty": None}
    assert git_describe(isolated) is None
    assert git_commit(isolated) is None


def test_machine_description_names_cores_and_python() -> None:
    text = machine_description()
    assert "cores" in text and "Python" in text


def _in_fresh_python(code: str, **env: str | None) -> str:
    """stdout of ``code`` in a new interpreter, with ``env`` set (None: removed)."""
    import os
    import sys

    environ = {**os.environ}
    for key, value in env.items():
        if value is None:
            environ.pop(key, None)
        else:
            environ[key] = value
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=environ, check=True
    )
    return out.stdout.strip()


CORE = "from ftc_opt.machine import blas_core, machine_description; print(blas_core())"
"""Prints the OpenBLAS kernels in use (ftc_opt imported first: they are pinned)."""


@pytest.mark.skipif(blas_core() is None, reason="numpy's BLAS is not its bundled OpenBLAS")
def test_openblas_kernels_are_pinned_unless_the_user_chose() -> None:
    """Imported first, ftc_opt pins OpenBLAS's kernels (the CPU's own are read by OpenBLAS
    itself, in a process that never imports ftc_opt); a user's OPENBLAS_CORETYPE is kept; with
    numpy loaded first the CPU's own stay, and the machine description names what is in use."""
    from ftc_opt._blas import PINNED_CORE, X86_64, cpu_flags

    native = _in_fresh_python(
        "import ctypes, glob, os, numpy\n"
        "libs = os.path.join(os.path.dirname(os.path.dirname(numpy.__file__)), 'numpy.libs')\n"
        "lib = ctypes.CDLL(sorted(glob.glob(os.path.join(libs, '*openblas*')))[0])\n"
        "get = lib.scipy_openblas_get_corename64_\n"
        "get.restype = ctypes.c_char_p\n"
        "print(get().decode())",
        OPENBLAS_CORETYPE=None,
    )
    capable = platform.machine() in X86_64 and {"avx2", "fma"} <= cpu_flags()
    assert _in_fresh_python(CORE, OPENBLAS_CORETYPE=None) == (PINNED_CORE if capable else native)
    if platform.machine() in X86_64:  # any x86-64 CPU runs the SSE4.2 kernels
        assert _in_fresh_python(CORE, OPENBLAS_CORETYPE="Nehalem") == "Nehalem"
    late = "import numpy\n" + CORE
    assert _in_fresh_python(late, OPENBLAS_CORETYPE=None) == native
    described = _in_fresh_python(
        "import ftc_opt.machine as m; print(m.machine_description())", OPENBLAS_CORETYPE=None
    )
    assert described.endswith(f", OpenBLAS {PINNED_CORE if capable else native}")
