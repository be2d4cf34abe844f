"""The library never imports the application layer.

Application: the ``ftc_opt.app`` package (method registry, the paper's experiments, campaign
runner, report, figures, benchmarks, provenance, CLI) and ``ftc_opt.__main__``. Library:
everything else, the campaign's scenario distribution and plant model included. The import graph
is read from the source (every ``import`` statement, those inside functions too), so a lazy
import counts as well.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ftc_opt

ROOT = Path(ftc_opt.__file__).resolve().parent


def _is_application(module: str) -> bool:
    return module in ("ftc_opt.app", "ftc_opt.__main__") or module.startswith("ftc_opt.app.")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """ftc_opt modules imported by the file (relative imports resolved)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("ftc_opt")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("ftc_opt"):
                continue
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}  # `from pkg import module`
    return out


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in ROOT.rglob("*.py")}
    return {m: {i for i in _imports(p) if i in files and i != m} for m, p in files.items()}


def test_the_graph_is_read_from_the_source() -> None:
    g = _graph()
    assert "ftc_opt.control.hqp.solver" in g["ftc_opt.control.hqp"]
    assert "ftc_opt.app.methods" in g["ftc_opt.app.campaign.episode"]  # the application does
    assert _is_application("ftc_opt.app.cli") and not _is_application("ftc_opt.apply")
    assert "ftc_opt.model.robot" in g["ftc_opt.campaign.sampling"]


def test_library_modules_never_reach_the_application() -> None:
    g = _graph()
    bad = {}
    for mod in g:
        if _is_application(mod):
            continue
        seen, stack = set(), [mod]
        while stack:
            m = stack.pop()
            for n in g.get(m, ()):
                if n not in seen:
                    seen.add(n)
                    stack.append(n)
        reached = sorted(n for n in seen if _is_application(n))
        if reached:
            bad[mod] = reached
    assert not bad, bad


def test_modules_and_classes_stay_readable() -> None:
    """No module of ftc_opt over ~600 lines and no class over ~300 (10 % slack)."""
    long_modules, long_classes = {}, {}
    for p in ROOT.rglob("*.py"):
        src = p.read_text(encoding="utf-8")
        if src.count("\n") > 660:
            long_modules[_module_name(p)] = src.count("\n")
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.ClassDef) and node.end_lineno is not None:
                size = node.end_lineno - node.lineno + 1
                if size > 330:
                    long_classes[f"{_module_name(p)}.{node.name}"] = size
    assert not long_modules and not long_classes, (long_modules, long_classes)
