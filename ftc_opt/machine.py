"""Name the machine that produced a result (for result files, logs and benches).

Timings quoted in ``docs/`` are only comparable on the same machine, so every result file carries
:func:`machine_description`: CPU model, core count, OS, Python and key package versions. The code
version (commit, dirty work tree) is the application's to stamp (``ftc_opt.app.provenance``).
"""

from __future__ import annotations

import functools
import os
import platform
from importlib import metadata

KEY_PACKAGES: tuple[str, ...] = ("numpy", "mujoco", "pin", "casadi", "proxsuite", "qpsolvers")
"""Distributions whose versions :func:`machine_description` reports (when installed)."""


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


_OPENBLAS_CORENAME = (
    "scipy_openblas_get_corename64_",  # numpy ≥ 2 wheels (scipy-openblas, 64-bit integers)
    "scipy_openblas_get_corename",
    "openblas_get_corename64_",  # numpy 1.26 wheels
    "openblas_get_corename",
)


def blas_core() -> str | None:
    """Name of the OpenBLAS kernels numpy uses in this process (e.g. ``"Haswell"``; pinned by
    :mod:`ftc_opt._blas`), read from the OpenBLAS that numpy's wheel bundles and has loaded;
    None when there is none (a numpy built against another BLAS, or against a system OpenBLAS,
    whose kernels :mod:`ftc_opt._blas` may still have pinned)."""
    import ctypes
    import glob

    import numpy

    root = os.path.dirname(numpy.__file__)
    found = [os.path.join(os.path.dirname(root), "numpy.libs"), os.path.join(root, ".dylibs")]
    no_load = getattr(os, "RTLD_NOLOAD", None)  # only a copy already loaded, never a new one
    if no_load is None:
        return None
    for path in sorted(p for d in found for p in glob.glob(os.path.join(d, "*openblas*"))):
        try:
            lib = ctypes.CDLL(path, mode=no_load)
        except OSError:
            continue
        for symbol in _OPENBLAS_CORENAME:
            get = getattr(lib, symbol, None)
            if get is not None:
                get.restype = ctypes.c_char_p
                name = get()
                return name.decode().strip() if name else None
    return None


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
    where available), which is what bounds a benchmark. The last part names numpy's OpenBLAS
    kernels (:func:`blas_core`): results are bit-identical between hosts only with the same ones.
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
    core = blas_core()
    if core is not None:
        parts.append(f"OpenBLAS {core}")
    return ", ".join(parts)
