"""Machine and code-version description: provenance of a git work tree, clean or dirty."""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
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


def test_pin_openblas_sets_the_kernels_only_where_they_run_and_numpy_is_not_loaded(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The branches of the pin: a capable x86-64 CPU with numpy not loaded gets Haswell; a
    user's value is kept; another architecture, a CPU without AVX2 or FMA, and numpy already
    loaded (a warning) get nothing."""
    import ftc_opt._blas as blas

    monkeypatch.delenv("OPENBLAS_CORETYPE", raising=False)
    monkeypatch.setattr(blas.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(blas, "cpu_flags", lambda: frozenset({"sse2", "avx2", "fma"}))
    assert blas.pin_openblas(numpy_loaded=False) == blas.PINNED_CORE == "Haswell"
    assert os.environ["OPENBLAS_CORETYPE"] == "Haswell"
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Nehalem")
    assert blas.pin_openblas(numpy_loaded=False) == "Nehalem"  # the user's choice
    monkeypatch.delenv("OPENBLAS_CORETYPE")
    with pytest.warns(RuntimeWarning, match="numpy was imported before ftc_opt"):
        assert blas.pin_openblas(numpy_loaded=True) is None
    assert "OPENBLAS_CORETYPE" not in os.environ  # children would run other kernels
    monkeypatch.setattr(blas, "cpu_flags", lambda: frozenset({"sse2", "avx"}))
    assert blas.pin_openblas(numpy_loaded=False) is None
    monkeypatch.setattr(blas.platform, "machine", lambda: "aarch64")
    monkeypatch.setattr(blas, "cpu_flags", lambda: frozenset({"avx2", "fma"}))
    assert blas.pin_openblas(numpy_loaded=False) is None
    assert "OPENBLAS_CORETYPE" not in os.environ


def _in_fresh_python(code: str, **env: str | None) -> str:
    """stdout of ``code`` in a new interpreter, with ``env`` set (None: removed)."""
    environ = {**os.environ}
    for key, value in env.items():
        if value is None:
            environ.pop(key, None)
        else:
            environ[key] = value
    out = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", code],
        capture_output=True,
        text=True,
        env=environ,
        check=True,
    )
    return out.stdout.strip()


CORE = "from ftc_opt.machine import blas_core; print(blas_core())"
"""Prints the OpenBLAS kernels in use (ftc_opt imported first: they are pinned)."""


@pytest.mark.skipif(blas_core() is None, reason="numpy's BLAS is not its bundled OpenBLAS")
def test_openblas_kernels_are_pinned_in_a_new_process() -> None:
    """In new interpreters: imported first, ftc_opt pins the kernels (on a CPU that runs them);
    a user's OPENBLAS_CORETYPE is kept; with numpy loaded first the CPU's own stay (as OpenBLAS
    chooses them in a process that never imports ftc_opt) and the variable is not set for the
    children; the machine description names the kernels in use."""
    from ftc_opt._blas import PINNED_CORE, X86_64, cpu_flags

    native = _in_fresh_python(
        "import numpy, os\n"
        "from ftc_opt.machine import blas_core\n"
        "print(blas_core(), os.environ.get('OPENBLAS_CORETYPE'))",
        OPENBLAS_CORETYPE=None,
    ).split()
    assert native[1] == "None"  # numpy first: nothing set for child processes
    capable = platform.machine() in X86_64 and {"avx2", "fma"} <= cpu_flags()
    pinned = PINNED_CORE if capable else native[0]
    assert _in_fresh_python(CORE, OPENBLAS_CORETYPE=None) == pinned
    if platform.machine() in X86_64:  # any x86-64 CPU runs the SSE4.2 kernels
        assert _in_fresh_python(CORE, OPENBLAS_CORETYPE="Nehalem") == "Nehalem"
    described = _in_fresh_python(
        "import ftc_opt.machine as m; print(m.machine_description())", OPENBLAS_CORETYPE=None
    )
    assert described.endswith(f", OpenBLAS {pinned}")
