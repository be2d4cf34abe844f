"""Quadratic programs: a plain problem description (:mod:`.problem`) and the backends that
solve it (:mod:`.backends`: proxsuite by default, any ``qpsolvers`` solver by name).

Importing this package imports proxsuite's portable build first (see :mod:`.backends`), which
keeps QP solves bit-reproducible; ``ftc_opt`` imports it before anything else.
"""

from .backends import (  # isort: skip  (proxsuite's build is chosen here, before qpsolvers)
    PROXSUITE_BUILD,
    ProxsuiteBackend,
    QpBackend,
    QpsolversBackend,
    available_backends,
    make_backend,
    proxsuite_is_reproducible,
)
from .problem import QpProblem, QpSolution, QpStatus

__all__ = [
    "PROXSUITE_BUILD",
    "ProxsuiteBackend",
    "QpBackend",
    "QpProblem",
    "QpSolution",
    "QpStatus",
    "QpsolversBackend",
    "available_backends",
    "make_backend",
    "proxsuite_is_reproducible",
]
