"""Pin OpenBLAS's kernels before anything loads numpy, so that results do not depend on the CPU.

numpy's OpenBLAS is built for every x86-64 CPU at once (``DYNAMIC_ARCH``) and picks its kernels
by the CPU it finds when it is loaded: on an Intel Xeon with AVX-512 the SkylakeX kernels, on an
AMD EPYC without AVX-512 the Haswell ones. They add up the terms of a product in different
orders, so matrix products in a scenario draw or an episode differ in their last bits between
the two hosts, and an episode's trajectory with them. Between those two hosts nothing else
differed in what was checked: with the kernels pinned, 320 of 320 scenario draws and 16 of 16
episode logs were bit-identical (``results/campaigns/standard/host_digests_hqp_gfs_pinned.json``
and ``results/campaigns/standard_observer_torque/scenario_ids.json``).

``ftc_opt`` imports this module first. Unless ``OPENBLAS_CORETYPE`` is already set (the user's
choice is kept), it is set to ``Haswell`` (AVX2 and FMA) on a Linux x86-64 CPU that has both;
on other CPUs and systems nothing is pinned. OpenBLAS reads the variable once, when numpy loads
it, so it is only set while numpy is not loaded yet: a process that imported numpy before
``ftc_opt`` keeps the CPU's own kernels, and so do the processes it starts (a warning says so
where pinning would have acted). :func:`ftc_opt.machine.blas_core` names the kernels in use, and
every result file's machine description carries that name.
"""

from __future__ import annotations

import os
import platform
import sys
import warnings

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


def pin_openblas(numpy_loaded: bool | None = None) -> str | None:
    """Set ``OPENBLAS_CORETYPE`` to :data:`PINNED_CORE` where it is unset and the CPU runs those
    kernels, unless numpy is already loaded (``numpy_loaded``; default: whether it is in
    ``sys.modules``), then warn instead. Returns the variable's value afterwards (None: unset)."""
    if "OPENBLAS_CORETYPE" in os.environ or platform.machine() not in X86_64:
        return os.environ.get("OPENBLAS_CORETYPE")
    if not {"avx2", "fma"} <= cpu_flags():
        return None
    if numpy_loaded if numpy_loaded is not None else "numpy" in sys.modules:
        warnings.warn(
            "numpy was imported before ftc_opt, so OpenBLAS keeps this CPU's own kernels and "
            "results may differ in their last bits from other hosts'; import ftc_opt first, or "
            f"set OPENBLAS_CORETYPE={PINNED_CORE} before starting Python",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    os.environ["OPENBLAS_CORETYPE"] = PINNED_CORE
    return PINNED_CORE


pin_openblas()
