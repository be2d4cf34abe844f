"""The benchmark report refreshes only its own tables, and only in the repository it measured."""

from __future__ import annotations

from pathlib import Path

import pytest

from ftc_opt.app.bench import refresh_bench_docs

PAGE = """# Timing
<!-- BEGIN bench/indices -->
OLD BENCH
<!-- END bench/indices -->
text between
<!-- BEGIN campaign_run/standard -->
OLD CAMPAIGN
<!-- END campaign_run/standard -->
"""


def _repo(tmp_path: Path) -> Path:
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    (root / "results" / "bench").mkdir(parents=True)
    (root / "docs" / "timing.md").write_text(PAGE)
    return root


def test_benchmarks_written_elsewhere_leave_the_docs_alone(tmp_path: Path) -> None:
    root = _repo(tmp_path)
    elsewhere = tmp_path / "scratch" / "bench"
    elsewhere.mkdir(parents=True)
    assert refresh_bench_docs(elsewhere, root=root) == []
    assert (root / "docs" / "timing.md").read_text() == PAGE


def test_only_the_bench_tables_are_rendered(tmp_path: Path) -> None:
    root = _repo(tmp_path)
    changed = refresh_bench_docs(root / "results" / "bench", root=root)
    text = (root / "docs" / "timing.md").read_text()
    assert changed == [root / "docs" / "timing.md"]
    assert "OLD BENCH" not in text and "indices.json missing" in text  # no file: it says so
    assert "OLD CAMPAIGN" in text and "text between" in text  # not a benchmark table: kept


def test_the_relative_path_the_cli_passes_is_the_repository_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = _repo(tmp_path)
    monkeypatch.chdir(root)  # ftc-opt bench solvers' default --out is results/bench
    assert refresh_bench_docs(Path("results/bench"), root=root) == [root / "docs" / "timing.md"]
