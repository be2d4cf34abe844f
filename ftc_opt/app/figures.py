"""Figures in the style of the paper's Fig. 4 and Fig. 6, methods overlaid, failure shaded.

Drawn from the compressed logs that :mod:`ftc_opt.app.experiments` writes beside the JSON files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..atomic import atomic_open
from ..sim import EpisodeResult
from .methods import COLOURS

COLORS = COLOURS  # the registry's (ftc_opt.app.methods)


FAILURE_FIGURES = ("figure_tracking.png", "figure_error_torque.png")
TABLE1_FIGURE = "figure_table1.png"


def figure_paths(experiment: str, robot: str, out_dir: Path) -> list[Path]:
    """The figure files :func:`plot_experiment` writes for ``experiment`` on ``robot``."""
    names = (TABLE1_FIGURE,) if experiment == "table1" else FAILURE_FIGURES
    return [out_dir / experiment / robot / n for n in names]


def _save(fig: plt.Figure, path: Path) -> None:
    """Write ``fig`` as a PNG atomically and close it."""
    with atomic_open(path, "wb") as f:
        fig.savefig(f, dpi=110, format="png")
    plt.close(fig)


def _load(out_dir: Path, experiment: str, robot: str, name: str) -> EpisodeResult | None:
    path = out_dir / experiment / robot / f"{name}.npz"
    return EpisodeResult.load_log(path) if path.exists() else None


def _shade(ax: plt.Axes, res: EpisodeResult) -> None:
    t0, t1 = res.phase_bounds
    if t0 is not None:
        ax.axvspan(t0, t1 if t1 is not None else res.duration, color="red", alpha=0.08, lw=0)


def _halt_mark(ax: plt.Axes, res: EpisodeResult, color: str) -> None:
    if res.halt is not None:
        ax.axvline(res.halt["t"], color=color, ls=":", lw=1)


def plot_failure_experiment(
    experiment: str, robot: str, methods: Sequence[str], out_dir: Path
) -> list[Path]:
    """Fig. 4 / Fig. 6 style: (a) hand position vs reference, (b) 𝓕, (c) failed joint."""
    runs = {m: r for m in methods if (r := _load(out_dir, experiment, robot, m)) is not None}
    if not runs:
        return []
    fig, axes = plt.subplots(5, 1, figsize=(9, 12), sharex=True)
    any_run = next(iter(runs.values()))
    for i, lab in enumerate("xyz"):
        ax = axes[i]
        ax.plot(any_run.t, any_run.x_d[:, i], "k--", lw=1.2, label="reference")
        for m, r in runs.items():
            ax.plot(r.t, r.x[:, i], color=COLORS.get(m), lw=1, label=m)
            _halt_mark(ax, r, COLORS.get(m, "k"))
        ax.set_ylabel(f"hand {lab} [m]")
        _shade(ax, any_run)
    axes[0].legend(ncol=4, fontsize=8, loc="upper left")
    axes[0].set_title(f"{experiment} on {robot}: hand position (failure shaded, halts dotted)")
    ax = axes[3]
    for m, r in runs.items():
        ax.semilogy(r.t, np.maximum(r.gfs, 1e-8), color=COLORS.get(m), lw=1, label=m)
    ax.set_ylabel("GFS F [(m/s²)²]")
    _shade(ax, any_run)
    ax = axes[4]
    failing = [any_run.joint_names.index(j) for j in any_run.anticipated]
    for m, r in runs.items():
        for j in failing:
            ax.plot(r.t, r.qd[:, j], color=COLORS.get(m), lw=1, label=m)
    ax.axhline(3.0, color="k", lw=0.8, ls="--")
    ax.axhline(-3.0, color="k", lw=0.8, ls="--")
    ax.set_ylabel(f"{', '.join(any_run.anticipated)} speed [rad/s]")
    ax.set_xlabel("t [s]")
    _shade(ax, any_run)
    fig.tight_layout()
    paths = figure_paths(experiment, robot, out_dir)
    _save(fig, paths[0])

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for m, r in runs.items():
        err = 1e3 * r.error
        axes[0].plot(r.t, err, color=COLORS.get(m), lw=1, label=m)
        for j in failing:
            axes[1].plot(r.t, r.tau_cmd[:, j], color=COLORS.get(m), lw=1, label=m)
    axes[0].set_ylabel("hand error [mm]")
    axes[0].set_yscale("log")
    axes[0].legend(ncol=4, fontsize=8)
    axes[1].set_ylabel("commanded torque, failing joint [N m]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        _shade(ax, any_run)
    fig.tight_layout()
    _save(fig, paths[1])
    return paths


def plot_table1(robot: str, methods: Sequence[str], out_dir: Path) -> list[Path]:
    """𝓕 and the anticipated joint's commanded torque over time, for q4 and q6."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    found = False
    for col, (tag, joint) in enumerate((("q4", 3), ("q6", 5))):
        for m in methods:
            r = _load(out_dir, "table1", robot, f"{m}_{tag}")
            if r is None:
                continue
            found = True
            axes[0, col].semilogy(r.t, np.maximum(r.gfs, 1e-10), color=COLORS.get(m), label=m)
            axes[1, col].plot(r.t, r.tau_cmd[:, joint], color=COLORS.get(m), label=m)
        axes[0, col].set_title(f"{robot}: anticipated {tag}")
        axes[0, col].set_ylabel("GFS F [(m/s²)²]")
        axes[1, col].set_ylabel(f"torque {tag} [N m]")
        axes[1, col].set_xlabel("t [s]")
    if not found:
        plt.close(fig)
        return []
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    paths = figure_paths("table1", robot, out_dir)
    _save(fig, paths[0])
    return paths


def plot_experiment(
    experiment: str, robot: str, methods: Sequence[str], out_dir: Path
) -> list[Path]:
    if experiment == "table1":
        return plot_table1(robot, methods, out_dir)
    return plot_failure_experiment(experiment, robot, methods, out_dir)
