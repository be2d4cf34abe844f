"""ftc_opt: optimisation-centric fault-tolerant control of torque-controlled redundant arms."""

# proxsuite must be imported through ftc_opt.qp before anything else imports it (directly or via
# qpsolvers): ftc_opt.qp selects proxsuite's placement-independent build, without which QP
# solves are not bit-reproducible (see ftc_opt.qp).
from . import qp as _qp  # noqa: F401
