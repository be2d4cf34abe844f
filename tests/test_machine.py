"""Machine and code-version description: provenance of a git work tree, clean or dirty."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from ftc_opt.app.provenance import git_commit, git_describe, provenance
from ftc_opt.machine import machine_description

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
