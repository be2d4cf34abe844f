"""Where robot model files are: the shipped models, ``package://`` URIs, ``erd:`` paths, and
a first check that a file is the URDF or MJCF it claims to be."""

from __future__ import annotations

import site
import sys
import sysconfig
import xml.etree.ElementTree as ET
from importlib.resources import files
from pathlib import Path

from ..errors import (
    ArgumentTypeError,
    ModelError,
    ModelFileError,
)

ROBOTS_DIR = Path(str(files("ftc_opt") / "robots"))
"""Folder of the shipped robot descriptions (``ftc_opt/robots/<name>/robot.json``), package data
of ``ftc_opt`` located with :func:`importlib.resources.files`."""


def package_share_dirs() -> list[Path]:
    """Folders where ``package://<pkg>/...`` URIs are looked up (cmeel's ``share`` folders)."""
    roots = {Path(p) for p in (*site.getsitepackages(), site.getusersitepackages(), *sys.path) if p}
    roots.add(Path(sysconfig.get_paths()["purelib"]))
    dirs = [
        r / "cmeel.prefix" / "share" for r in sorted(roots) if (r / "cmeel.prefix/share").is_dir()
    ]
    return dirs


def resolve_package_uri(uri: str, base: Path | None = None) -> Path:
    """Resolve a ``package://`` URI (or a path relative to ``base``) to an existing file."""
    if uri.startswith("package://"):
        rel = uri[len("package://") :]
        for share in package_share_dirs():
            cand = share / rel
            if cand.exists():
                return cand
        raise ModelError(f"cannot resolve {uri!r}: not found under {package_share_dirs()}")
    path = Path(uri)
    if not path.is_absolute() and base is not None:
        path = base / path
    return path


def resolve_model_path(path: str | Path, base: Path | None = None) -> Path:
    """Resolve a model file given as a path, a ``package://`` URI, or ``erd:<path>`` (a file of
    the example-robot-data package's ``robots`` folder)."""
    if not isinstance(path, (str, Path)):
        raise ArgumentTypeError(
            f"a model file is given as a path, 'package://' URI or 'erd:<path>', got {path!r}"
        )
    text = str(path)
    if text.startswith("erd:"):
        resolved = resolve_package_uri("package://example-robot-data/robots/" + text[4:])
    else:
        resolved = resolve_package_uri(text, base)
    if not resolved.exists():
        raise ModelFileError(f"model file {resolved} does not exist")
    if resolved.is_dir():
        raise ModelFileError(
            f"model path {resolved} is a folder; give the URDF (.urdf) or MJCF (.xml) file itself"
        )
    return resolved


_ROOT_TAG = {"URDF": "robot", "MJCF": "mujoco"}
_LOADER = {
    "URDF": "RobotModel.from_urdf ('urdf' in robot.json)",
    "MJCF": "RobotModel.from_mjcf ('mjcf' in robot.json)",
}


def read_model_xml(src: Path, kind: str) -> str:
    """The text of a URDF or MJCF file (``kind``), checked to be non-empty, well-formed XML with
    the root element of that format, so that Pinocchio and MuJoCo only see plausible input."""
    try:
        text = src.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ModelFileError(f"cannot read {kind} file {src}: {e}") from e
    if not text.strip():
        raise ModelFileError(f"{kind} file {src} is empty")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ModelFileError(f"{kind} file {src} is not well-formed XML: {e}") from e
    want = _ROOT_TAG[kind]
    if root.tag != want:
        other = next((k for k, tag in _ROOT_TAG.items() if tag == root.tag), None)
        hint = f"; it looks like {other}: load it with {_LOADER[other]}" if other else ""
        article = {"URDF": "a", "MJCF": "an"}[kind]
        raise ModelFileError(
            f"{src} is not {article} {kind} file: its root element is <{root.tag}>, "
            f"{article} {kind} file has <{want}>{hint}"
        )
    return text
