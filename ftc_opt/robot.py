"""Temporary alias of ftc_opt.model.robot (removed when the MPC refactor lands)."""

from .model.robot import *  # noqa: F403
