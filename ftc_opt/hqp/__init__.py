"""Temporary alias of ftc_opt.control.hqp (removed when the MPC refactor lands)."""

from ..control.hqp import *  # noqa: F403
