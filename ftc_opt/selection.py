"""Temporary alias of ftc_opt.model.selection (removed when the MPC refactor lands)."""

from .model.selection import *  # noqa: F403
