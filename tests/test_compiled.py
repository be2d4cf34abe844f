"""The compile cache: concurrent builds, damaged files, names independent of the hash seed.

Every load that could crash runs in a subprocess, so a bus error or segmentation fault shows as a
nonzero exit status instead of killing pytest.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ftc_opt.compiled import CHECKSUM_SUFFIX, c_compiler, library_path

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler")

# A function big enough that its build takes a noticeable time (so concurrent builds overlap).
FUNCTION = """
import casadi as ca
x = ca.SX.sym("x", 12)
y = x
for i in range(60):
    y = ca.sin(y * (1.0 + 0.01 * i)) + ca.cos(y[::-1]) * 0.5
fun = ca.Function("cache_probe", [x], [ca.densify(y)])
"""

WORKER = (
    FUNCTION
    + """
import sys, time
from ftc_opt.compiled import FastFunction
start = float(sys.argv[1])
while time.time() < start:  # all workers begin their build at the same moment
    time.sleep(0.001)
ff = FastFunction(fun, mode="c")
out = ff([0.1 * i for i in range(12)])[0]
print(" ".join(v.hex() for v in out))
"""
)


def _probe() -> ca.Function:
    scope: dict[str, ca.Function] = {}
    exec(FUNCTION, scope)  # the same definition as the workers'
    return scope["fun"]


def _env(cache: Path, hash_seed: str = "0") -> dict[str, str]:
    return {**os.environ, "FTC_OPT_CACHE": str(cache), "PYTHONHASHSEED": hash_seed}


def _spawn(cache: Path, start: float) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", WORKER, str(start)],
        env=_env(cache),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _run_worker(cache: Path) -> str:
    proc = _spawn(cache, 0.0)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, f"worker exited with {proc.returncode}:\n{err[-3000:]}"
    return out.strip()


def _expected_values() -> str:
    out = np.asarray(_probe()(np.array([0.1 * i for i in range(12)]))).ravel()
    return " ".join(float(v).hex() for v in out)


def _lib_of(cache: Path) -> Path:
    """The probe's library in ``cache`` (the file name does not depend on the folder)."""
    return cache / library_path(_probe()).name


def _assert_consistent_cache(cache: Path, lib: Path) -> None:
    sidecar = lib.with_name(lib.name + CHECKSUM_SUFFIX)
    assert lib.is_file() and sidecar.is_file()
    assert sidecar.read_text().strip() == hashlib.sha256(lib.read_bytes()).hexdigest()
    # nothing but the published pair: no temporary build folders or private load links left
    assert sorted(p.name for p in cache.iterdir()) == sorted([lib.name, sidecar.name])


def test_concurrent_builds_of_one_function_all_succeed(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    start = time.time() + 2.0  # leaves every interpreter time to start
    procs = [_spawn(cache, start) for _ in range(4)]
    results = []
    for proc in procs:
        out, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, f"worker exited with {proc.returncode}:\n{err[-3000:]}"
        results.append(out.strip())
    assert results == [_expected_values()] * 4
    _assert_consistent_cache(cache, _lib_of(cache))


def _truncate(lib: Path) -> None:
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 3])


def _flip_bytes(lib: Path) -> None:
    data = bytearray(lib.read_bytes())
    for i in range(64, len(data), 97):
        data[i] ^= 0xFF
    lib.write_bytes(bytes(data))


def _drop_sidecar(lib: Path) -> None:
    lib.with_name(lib.name + CHECKSUM_SUFFIX).unlink()


def _garble_sidecar(lib: Path) -> None:
    lib.with_name(lib.name + CHECKSUM_SUFFIX).write_text("not a checksum\n")


def _empty_library(lib: Path) -> None:
    lib.write_bytes(b"")


@pytest.mark.parametrize(
    "damage", [_truncate, _flip_bytes, _empty_library, _drop_sidecar, _garble_sidecar]
)
def test_damaged_cache_entry_is_rebuilt_not_loaded(
    tmp_path: Path, damage: Callable[[Path], None]
) -> None:
    cache = tmp_path / "cache"
    expected = _expected_values()
    assert _run_worker(cache) == expected
    lib = _lib_of(cache)
    good = lib.read_bytes()
    damage(lib)
    assert _run_worker(cache) == expected  # a crash would be a nonzero exit status
    assert lib.read_bytes() == good  # rebuilt (the compiler is deterministic for one source)
    _assert_consistent_cache(cache, lib)


def test_cached_library_is_reused_without_rebuilding(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _run_worker(cache)
    lib = _lib_of(cache)
    inode = lib.stat().st_ino
    assert _run_worker(cache) == _expected_values()
    assert lib.stat().st_ino == inode  # a verified entry is loaded, not replaced


NAMES = """
import numpy as np
from ftc_opt.compiled import library_path
from ftc_opt.control.hqp.limits import _bounds_function
from ftc_opt.model.robot import load_robot
robot = load_robot("panda")
fun = _bounds_function(robot, np.full(robot.nq, 20.0), 0.002, (0.02, 0.25))
from ftc_opt.control.hqp import HqpSettings
from ftc_opt.control.hqp.compiled_gfs import assembly_function
from ftc_opt.indices import GfsIndex
assembly = assembly_function(robot, HqpSettings(), GfsIndex(robot, [1], mode="vm"))
print(fun.name(), library_path(fun).name, assembly.name(), library_path(assembly).name)
"""


def test_function_and_library_names_do_not_depend_on_the_hash_seed(tmp_path: Path) -> None:
    names = []
    for seed in ("1", "2", "3"):
        proc = subprocess.run(
            [sys.executable, "-c", NAMES],
            env=_env(tmp_path / "cache", seed),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        names.append(proc.stdout.split())
    assert names[0][0].startswith("limit_bounds_panda_")
    assert names[0][2].startswith("hqp_gfs_assembly_panda_")
    assert names == [names[0]] * 3


def test_library_name_follows_the_content(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FTC_OPT_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    a = library_path(ca.Function("same_name", [x], [ca.sin(x)]))
    b = library_path(ca.Function("same_name", [x], [ca.cos(x)]))
    assert a != b and a.name.startswith("same_name_") and b.name.startswith("same_name_")
    assert a == library_path(ca.Function("same_name", [x], [ca.sin(x)]))
    assert library_path(ca.Function("same_name", [x], [ca.sin(x)]), ("-O1",)) != a


def test_a_shared_input_is_read_in_place() -> None:
    """FastFunction.share_input: the function reads another function's output buffer as it is
    at each call (a matrix in CasADi's column-major order), and refuses arrays it cannot read
    in place."""
    from ftc_opt.compiled import FastFunction
    from ftc_opt.errors import ShapeError

    x = ca.SX.sym("x", 2)
    producer = FastFunction(ca.Function("p", [x], [ca.vertcat(ca.horzcat(x[0], 2 * x[1]),
                                                             ca.horzcat(3.0, x[0] * x[1]))]),
                            "vm")  # fmt: skip
    M, v = ca.SX.sym("M", 2, 2), ca.SX.sym("v", 2)
    consumer = FastFunction(ca.Function("c", [M, v], [ca.mtimes(M, v)]), "vm")
    consumer.share_input(0, producer.outputs[0])
    consumer.inputs[1][:] = [1.0, -1.0]
    for a, b in ((1.0, 2.0), (-0.5, 4.0)):
        (P,) = producer(np.array([a, b]))
        (out,) = consumer.evaluate()
        np.testing.assert_allclose(out, np.array([[a, 2 * b], [3.0, a * b]]) @ [1.0, -1.0])
        np.testing.assert_array_equal(P, [[a, 2 * b], [3.0, a * b]])
    for bad in (np.zeros((2, 2)), np.zeros(3), np.zeros((2, 2), dtype=np.float32), [0.0] * 4):
        with pytest.raises(ShapeError, match="input 0 of c"):
            consumer.share_input(0, bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("mode", ["vm", "c"])
def test_a_clone_keeps_buffers_of_its_own(mode: str) -> None:
    """FastFunction.clone: the same function, not built again, whose inputs and outputs are
    other arrays (sharing an input of the clone leaves the original's alone)."""
    from ftc_opt.compiled import FastFunction, c_compiler

    if mode == "c" and c_compiler() is None:
        pytest.skip("no C compiler")
    x, y = ca.SX.sym("x", 2), ca.SX.sym("y")
    fun = ca.Function("clone_me", [x, y], [ca.sin(x) * y, ca.horzcat(x, 2 * x)])
    a = FastFunction(fun, mode)  # type: ignore[arg-type]
    b = a.clone()
    assert b.function is a.function and b.compiled == a.compiled
    assert all(not np.shares_memory(p, q) for p, q in zip(a.inputs, b.inputs, strict=True))
    assert all(not np.shares_memory(p, q) for p, q in zip(a.outputs, b.outputs, strict=True))
    shared = np.array([0.3, -1.2])
    b.share_input(0, shared)
    b.inputs[1][:] = 2.0
    a(np.array([1.0, 2.0]), np.array([0.5]))
    b.evaluate()
    np.testing.assert_array_equal(a.outputs[0], np.sin([1.0, 2.0]) * 0.5)
    np.testing.assert_array_equal(b.outputs[0], np.sin(shared) * 2.0)
    np.testing.assert_array_equal(b.outputs[1], np.c_[shared, 2 * shared])
    np.testing.assert_array_equal(a.inputs[0], [1.0, 2.0])
