"""Figures of one run: the paper's Fig. 4.2 style scene and the clearance against the path angle.

``plot_run`` draws the arm at regular samples around the path, the obstacles and the reference, with
the end-effector trace; and the clearance of the links and of the control points against the path
angle α. Views are the xy-plane (a top view for 3D scenes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from qpik.distances import DistanceModel
from qpik.geometry import Circle, Sphere
from qpik.metrics import compute_metrics
from qpik.plots.style import plt, save_figure
from qpik.scenarios.base import Scenario
from qpik.simulation import Trajectory
from qpik.state import KinematicState


def arm_polylines(scenario: Scenario, qs: np.ndarray) -> list[np.ndarray]:
    """For each configuration, the chain of link segment end points ((links + 1) × 3 [m])."""
    state = KinematicState(scenario.robot, scenario.q0)
    model = DistanceModel(scenario.links, [])
    out = []
    for q in qs:
        state.update(q)
        a, b = model.world_segments(state)
        out.append(np.vstack([a, b[-1:]]))
    return out


def draw_obstacles(ax: Any, scenario: Scenario, color: str = "tab:red") -> None:
    """Obstacles as filled shapes in the xy-plane."""
    for o in scenario.obstacles:
        if isinstance(o, (Circle, Sphere)):
            ax.add_patch(plt.Circle(tuple(o.center3[:2]), o.radius, color=color, alpha=0.35, lw=0))
            ax.add_patch(plt.Circle(tuple(o.center3[:2]), o.radius, fill=False, color=color, lw=1.5))
        else:  # other shapes draw their own outline
            draw = getattr(o, "draw_xy", None)
            if draw is not None:
                draw(ax, color)


def draw_scene(ax: Any, scenario: Scenario, traj: Trajectory, snapshots: int = 12, color: str = "tab:orange") -> None:
    """The arm at ``snapshots`` regular samples, obstacles, the reference path and the trace."""
    draw_obstacles(ax, scenario)
    ax.plot(traj.x_ref[:, 0], traj.x_ref[:, 1], "--", color="0.4", lw=1, label="reference")
    ax.plot(traj.x[:, 0], traj.x[:, 1], "-", color="tab:blue", lw=1.2, label="end-effector")
    n = len(traj.q)
    picks = np.unique(np.linspace(0, n - 1, snapshots + 1).round().astype(int))
    for i, chain in zip(picks, arm_polylines(scenario, traj.q[picks]), strict=True):
        start = bool(i == 0)
        ax.plot(
            chain[:, 0],
            chain[:, 1],
            "-o",
            color="tab:green" if start else color,
            lw=2.0 if start else 1.2,
            ms=3,
            alpha=1.0 if start else 0.75,
            label="start" if start else None,
        )
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_clearance(ax: Any, traj: Trajectory, d_s: float | None = None) -> None:
    """Link and control-point clearance against the path angle α [deg]."""
    alpha = path_angle(traj)
    ax.plot(alpha, traj.clearance_links, label="links (min)", color="tab:orange")
    if np.any(np.isfinite(traj.clearance_control_points)):
        ax.plot(alpha, traj.clearance_control_points, label="control points (min)", color="tab:purple")
    ax.axhline(0.0, color="tab:red", lw=1, label="surface")
    if d_s is not None:
        ax.axhline(d_s, color="tab:red", lw=1, ls=":", label=f"d_s = {d_s:g} m")
    ax.set_xlabel("α [deg]")
    ax.set_ylabel("clearance [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def plot_run(scenario: Scenario, traj: Trajectory, path: str | Path) -> Path:
    """Save the scene and clearance figure of one run to ``path`` (PNG)."""
    fig, (ax_scene, ax_clear) = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1.1, 1]})
    draw_scene(ax_scene, scenario, traj)
    ax_scene.legend(loc="upper left", fontsize=8)
    ax_scene.set_title(f"{traj.scenario} / {traj.controller}")
    draw_clearance(ax_clear, traj, traj.params.get("d_s"))
    ax_clear.set_title("clearance to the obstacles")
    return save_figure(fig, path)


def path_angle(traj: Trajectory) -> np.ndarray:
    """The path angle α [deg] of every sample of ``traj``."""
    return np.arange(len(traj.q)) * traj.step_angle_deg


def succeeded(traj: Trajectory) -> bool:
    """The run's ``success`` (DESIGN §2)."""
    return compute_metrics(traj).success
