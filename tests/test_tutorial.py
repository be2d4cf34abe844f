"""docs/tutorial.md runs as written: its code blocks, executed in page order in a fresh folder.

``python`` blocks are executed in one shared namespace; ``bash`` blocks may hold only
``ftc-opt ...`` command lines (and ``#`` comments), each run in-process through
:func:`ftc_opt.app.cli.main` and required to exit 0. Any other fenced block language fails the test,
so a block the page shows cannot silently escape it.
"""

from __future__ import annotations

import re
import shlex
import time
from pathlib import Path

import numpy as np

from ftc_opt.app.cli import main as cli_main

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```\s*$", re.S | re.M)


def blocks() -> list[tuple[str, str]]:
    return [(m.group(1), m.group(2)) for m in FENCE.finditer(TUTORIAL.read_text())]


def run_shell_block(code: str) -> None:
    for line in code.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        argv = shlex.split(line, comments=True)
        assert argv[0] == "ftc-opt", f"tutorial shell line is not an ftc-opt command: {line!r}"
        with np.printoptions():  # the CLI sets print options; keep the test process's
            rc = cli_main(argv[1:])
        assert rc == 0, f"{line!r} exited {rc}"


def test_tutorial_blocks_run(tmp_path, monkeypatch):
    found = blocks()
    langs = [lang for lang, _ in found]
    assert set(langs) <= {"python", "bash"}, f"unexpected code block languages: {set(langs)}"
    assert langs.count("python") >= 4 and langs.count("bash") >= 1, langs
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__tutorial__"}
    start = time.perf_counter()
    for i, (lang, code) in enumerate(found):
        if lang == "python":
            exec(compile(code, f"{TUTORIAL.name}[block {i}]", "exec"), namespace)
        else:
            run_shell_block(code)
    assert (tmp_path / "results" / "campaigns" / "smoke" / "summary.json").is_file()
    print(f"tutorial ran in {time.perf_counter() - start:.1f} s")


def test_readme_python_blocks_run(tmp_path, monkeypatch):
    """README.md's python blocks run as written, in order, in one namespace."""
    readme = TUTORIAL.parents[1] / "README.md"
    code = [m.group(2) for m in FENCE.finditer(readme.read_text()) if m.group(1) == "python"]
    assert len(code) >= 2
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    for block in code:
        exec(compile(block, str(readme), "exec"), namespace)
    assert namespace["res"].completed  # type: ignore[attr-defined]
