"""Griffe extension for the API pages: Sphinx cross-reference roles in docstrings as links.

The docstrings of ftc_opt are Google style but name other objects with Sphinx roles
(``:class:`~ftc_opt.errors.ModelError```, ``:meth:`update```, ``:func:`.summary.figures```).
Markdown has no such syntax, so they would render literally. This extension, run once the
package is loaded, rewrites each role into an *optional* cross-reference of mkdocs-autorefs: a
link where the target is documented on the site, plain code (no warning) where it is not
(private helpers, other libraries). Targets are resolved like Sphinx does: a full ``ftc_opt.``
path as is, a leading ``.`` relative to the module's package, any other name in the scope of
the documented object (its members, its module's imports, its parents). ``~`` shows only the
last component. Only the rendering changes; the docstrings in the code are left alone.

Loaded by mkdocs.yml (``extensions: [docs/api/_sphinx_roles.py]``); excluded from the site.
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|meth|func|data|attr|mod|exc|obj|const):`([^`]+)`")
TITLED = re.compile(r"^(?P<title>.*?)\s*<(?P<target>[^<>]+)>$")


def _relative(obj: griffe.Object, target: str) -> str:
    level = len(target) - len(target.lstrip("."))
    module = obj.module
    package = module if module.is_init_module else module.parent
    for _ in range(level - 1):
        package = package.parent if package is not None and package.parent else package
    rest = target[level:]
    base = package.path if package is not None else module.path
    return f"{base}.{rest}" if rest else base


def _resolve(obj: griffe.Object, target: str) -> str:
    if target.startswith("."):
        return _relative(obj, target)
    if target.startswith("ftc_opt.") or target == "ftc_opt":
        return target
    first, _, rest = target.partition(".")
    try:
        base = obj.resolve(first)
    except Exception:  # unknown name: keep it, rendered as code
        return target
    return f"{base}.{rest}" if rest else base


def _rewrite(obj: griffe.Object, text: str) -> str:
    def sub(m: re.Match[str]) -> str:
        body = m.group(1).strip()
        titled = TITLED.match(body)
        title = titled.group("title") if titled else None
        target = titled.group("target") if titled else body
        short = target.startswith("~")
        target = target.lstrip("~")
        if title is None:
            title = target.rsplit(".", 1)[-1] if short else target
        identifier = html.escape(_resolve(obj, target), quote=True)
        return f'<autoref identifier="{identifier}" optional>`{title}`</autoref>'

    return ROLE.sub(sub, text)


def _walk(obj: griffe.Object, seen: set[str]) -> None:
    if obj.path in seen:
        return
    seen.add(obj.path)
    if obj.docstring is not None and ":" in obj.docstring.value:
        obj.docstring.value = _rewrite(obj, obj.docstring.value)
    for member in obj.members.values():
        if not member.is_alias:
            _walk(member, seen)  # type: ignore[arg-type]


class SphinxRoles(griffe.Extension):
    """Rewrite Sphinx roles of every docstring in the loaded package."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        _walk(pkg, set())
