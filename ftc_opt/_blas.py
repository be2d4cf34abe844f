"""Pin OpenBLAS's kernels before anything loads numpy, so that results do not depend on the CPU.

numpy's OpenBLAS is built for every x86-64 CPU at once (``DYNAMIC_ARCH``) and picks its kernels
by the CPU it finds when it is loaded: on an Intel Xeon with AVX-512 the SkylakeX kernels, on an
AMD EPYC without AVX-512 the Haswell ones. They add up the terms of a product in different
orders, so every matrix product of a scenario draw, a control tick or a simulation step differs
in its last bits between the two hosts, and an episode's trajectory with it. That was the only
difference between those hosts: with the kernels pinned, scenario draws and episode logs are
bit-identical (``results/campaigns/standard/host_digests_hqp_gfs_pinned.json``).

``ftc_opt`` imports this module first. Unless ``OPENBLAS_CORETYPE`` is already set (the user's
choice is kept), it is set to ``Haswell`` (AVX2 and FMA) on an x86-64 CPU that has both; on
other CPUs nothing is pinned. OpenBLAS reads the variable once, when numpy loads it, so a
process that imported numpy before ``ftc_opt`` keeps the CPU's own kernels, and child processes
(Ray workers) inherit the variable. :func:`ftc_opt.machine.blas_core` names the kernels in use,
and every result file's machine description carries that name.
"""

from __future__ import annotations

import os
import platform
import sys

PINNED_CORE = "Haswell"
"""OpenBLAS kernels pinned on x86-64 CPUs with AVX2 and FMA (any x86-64 CPU since 2013-2015)."""

X86_64 = frozenset({"x86_64", "AMD64", "amd64"})


def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags from ``/proc/cpuinfo`` (Linux; empty elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.partition(":")[2].split())
    except OSError:
        pass
    return frozenset()


def pin_openblas() -> str | None:
    """Set ``OPENBLAS_CORETYPE`` to :data:`PINNED_CORE` where it is unset and the CPU runs those
    kernels; returns the value then in the environment (None: nothing pinned)."""
    if "OPENBLAS_CORETYPE" not in os.environ and platform.machine() in X86_64:
        if {"avx2", "fma"} <= cpu_flags():
            os.environ["OPENBLAS_CORETYPE"] = PINNED_CORE
    return os.environ.get("OPENBLAS_CORETYPE")


NUMPY_LOADED_FIRST = "numpy" in sys.modules
"""Whether numpy was loaded before ``ftc_opt`` (then the variable does not act in this process)."""

pin_openblas()
