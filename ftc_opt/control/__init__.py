"""Torque controllers: the interface (:mod:`.base`), the paper's operational-space controllers
(:mod:`.osf`, on the quantities of :mod:`.operational`) and the hierarchical QP (:mod:`.hqp`).
The MPC (:mod:`ftc_opt.mpc`) runs over the hierarchical QP."""

from .base import Controller, TaskGains
from .hqp import CompiledGfsHqp, HierarchicalQP, HqpSettings, HqpStatus, gfs_hqp
from .osf import IndexGradient, NoSelfMotion, NullSpaceDamping, OsfController, SelfMotion

__all__ = [
    "CompiledGfsHqp",
    "Controller",
    "HierarchicalQP",
    "HqpSettings",
    "HqpStatus",
    "IndexGradient",
    "NoSelfMotion",
    "NullSpaceDamping",
    "OsfController",
    "SelfMotion",
    "TaskGains",
    "gfs_hqp",
]
