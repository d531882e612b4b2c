"""Figures of a comparison: several controllers' runs on one scene, one figure per quantity.

arms.png (Fig. 4.2 style, one panel per controller), clearance.png (links and control points
against α), joints.png (joint angles against α), tracking.png (tracking error against α),
step_time.png (time per sample per controller), singularities.png (EJM indicators) and
residuals.png (HQP level residuals), the last two when recorded.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qpik.plots.run import draw_scene, path_angle, succeeded
from qpik.plots.style import grid_shape, plt, save_figure
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory

#: indicator figures: file name → (title, indicator names or the prefix of their names)
INDICATOR_FIGURES = {
    "singularities.png": ("singularity indicators (EJM)", ("sigma_min_JE", "det_Ja", "det_Jext")),
    "residuals.png": ("HQP level residuals", "residual_"),
}

DPI = 100


def _colors() -> list[str]:
    return list(plt.rcParams["axes.prop_cycle"].by_key()["color"])


def comparison_figures(scenario: Scenario, trajs: Sequence[Trajectory], out: str | Path) -> list[Path]:
    """The comparison's figures (module docstring), written into ``out``; returns their paths."""
    out = Path(out)
    trajs = list(trajs)
    written = [
        arms_figure(scenario, trajs, out / "arms.png"),
        clearance_figure(trajs, out / "clearance.png"),
        joints_figure(trajs, out / "joints.png"),
        tracking_figure(trajs, out / "tracking.png"),
        step_time_figure(trajs, out / "step_time.png"),
    ]
    for filename, (title, names) in INDICATOR_FIGURES.items():
        if isinstance(names, str):
            found = sorted({k for t in trajs for k in t.info if k.startswith(names)})
        else:
            found = [n for n in names if any(n in t.info for t in trajs)]
        if found:
            written.append(indicator_figure(trajs, found, title, out / filename))
    return written


def arms_figure(scenario: Scenario, trajs: Sequence[Trajectory], path: Path) -> Path:
    """The arm along the path, one panel per run, titled by controller and success."""
    rows, cols = grid_shape(len(trajs))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.8 * rows), squeeze=False)
    for ax, traj in zip(axes.flat, trajs, strict=False):
        draw_scene(ax, scenario, traj)
        ax.set_title(f"{traj.controller} ({'success' if succeeded(traj) else 'failed'})")
    for ax in list(axes.flat)[len(trajs) :]:
        ax.axis("off")
    fig.suptitle(f"{scenario.name}: the arm every {360 // 12}° of the path")
    return save_figure(fig, path, DPI)


def clearance_figure(trajs: Sequence[Trajectory], path: Path) -> Path:
    """Link and control-point clearance against α, every run on the same axes."""
    colors = _colors()
    fig, (ax_l, ax_c) = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True)
    for i, traj in enumerate(trajs):
        color = colors[i % len(colors)]
        ax_l.plot(path_angle(traj), traj.clearance_links, color=color, label=traj.controller)
        if np.any(np.isfinite(traj.clearance_control_points)):
            ax_c.plot(path_angle(traj), traj.clearance_control_points, color=color, label=traj.controller)
    for ax, title in ((ax_l, "links (min over links)"), (ax_c, "control points (min)")):
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel("α [deg]")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
    ax_l.set_ylabel("clearance [m]")
    ax_l.legend(fontsize=8)
    return save_figure(fig, path, DPI)


def joints_figure(trajs: Sequence[Trajectory], path: Path) -> Path:
    """Every joint angle against α, one panel per joint."""
    colors = _colors()
    nq = trajs[0].q.shape[1]
    fig, axes = plt.subplots(1, nq, figsize=(3.6 * nq, 3.6), squeeze=False)
    for j, ax in enumerate(axes.flat):
        for i, traj in enumerate(trajs):
            ax.plot(path_angle(traj), np.degrees(traj.q[:, j]), color=colors[i % len(colors)], label=traj.controller)
        ax.set_title(f"joint {j + 1}")
        ax.set_xlabel("α [deg]")
        ax.grid(True, alpha=0.3)
    axes.flat[0].set_ylabel("θ [deg]")
    axes.flat[0].legend(fontsize=7)
    return save_figure(fig, path, DPI)


def tracking_figure(trajs: Sequence[Trajectory], path: Path) -> Path:
    """The tracking error against α (log scale), with the scene's tolerance."""
    colors = _colors()
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for i, traj in enumerate(trajs):
        error = np.maximum(traj.tracking_error[1:], 1e-12)
        ax.semilogy(path_angle(traj)[1:], error, color=colors[i % len(colors)], label=traj.controller)
    ax.axhline(trajs[0].tolerance, color="k", ls=":", lw=1, label="tolerance")
    ax.set_xlabel("α [deg]")
    ax.set_ylabel("tracking error [m]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path, DPI)


def step_time_figure(trajs: Sequence[Trajectory], path: Path) -> Path:
    """Box plots of the time per sample, one per run."""
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.boxplot([traj.step_time * 1e6 for traj in trajs], showfliers=False)
    ax.set_xticks(range(1, len(trajs) + 1), [t.controller for t in trajs])
    ax.set_yscale("log")
    ax.set_ylabel("time per sample [µs]")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    return save_figure(fig, path, DPI)


def indicator_figure(trajs: Sequence[Trajectory], names: Sequence[str], title: str, path: Path) -> Path:
    """Per-sample indicators against α, one panel each (at most three per row)."""
    colors = _colors()
    rows, cols = grid_shape(len(names))
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.8 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        for i, traj in enumerate(trajs):
            if name in traj.info:
                ax.plot(path_angle(traj)[1:], traj.info[name], color=colors[i % len(colors)], label=traj.controller)
        ax.axhline(0, color="k", lw=0.8)
        if name == "det_Jext":
            ax.set_yscale("symlog", linthresh=10.0)
        ax.set_title(name)
        ax.set_xlabel("α [deg]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(names) :]:
        ax.axis("off")
    fig.suptitle(title)
    return save_figure(fig, path, DPI)
