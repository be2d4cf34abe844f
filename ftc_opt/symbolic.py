"""Temporary alias of ftc_opt.model.symbolic (removed when the MPC refactor lands)."""

from .model.symbolic import *  # noqa: F403
