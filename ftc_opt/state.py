"""Temporary alias of ftc_opt.model.state (removed when the MPC refactor lands)."""

from .model.state import *  # noqa: F403
