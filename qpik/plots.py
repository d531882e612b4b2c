"""Matplotlib figures of runs (imported lazily: the core never imports matplotlib).

``plot_run`` draws the paper's Fig. 4.2 style: the arm at regular samples around the path, the
obstacles and the reference, with the end-effector trace; and the clearance of the links and of the
control points against the path angle α. Views are the xy-plane (a top view for 3D scenes).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from qpik.distances import DistanceModel
from qpik.geometry import Circle, Sphere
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


def draw_obstacles(ax, scenario: Scenario, color: str = "tab:red") -> None:
    """Obstacles as filled shapes in the xy-plane."""
    for o in scenario.obstacles:
        if isinstance(o, (Circle, Sphere)):
            ax.add_patch(plt.Circle(o.center[:2], o.radius, color=color, alpha=0.35, lw=0))
            ax.add_patch(plt.Circle(o.center[:2], o.radius, fill=False, color=color, lw=1.5))
        else:  # other shapes draw their own outline
            draw = getattr(o, "draw_xy", None)
            if draw is not None:
                draw(ax, color)


def draw_scene(ax, scenario: Scenario, traj: Trajectory, snapshots: int = 12, color: str = "tab:orange") -> None:
    """The arm at ``snapshots`` regular samples, obstacles, the reference path and the trace."""
    draw_obstacles(ax, scenario)
    ax.plot(traj.x_ref[:, 0], traj.x_ref[:, 1], "--", color="0.4", lw=1, label="reference")
    ax.plot(traj.x[:, 0], traj.x[:, 1], "-", color="tab:blue", lw=1.2, label="end-effector")
    n = len(traj.q)
    picks = np.unique(np.linspace(0, n - 1, snapshots + 1).round().astype(int))
    for i, chain in zip(picks, arm_polylines(scenario, traj.q[picks]), strict=True):
        start = i == 0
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


def draw_clearance(ax, traj: Trajectory, d_s: float | None = None) -> None:
    """Link and control-point clearance against the path angle α [deg]."""
    alpha = np.arange(len(traj.clearance_links)) * traj.step_angle_deg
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
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _alpha(traj: Trajectory) -> np.ndarray:
    return np.arange(len(traj.q)) * traj.step_angle_deg


def _grid(n: int) -> tuple[int, int]:
    cols = min(3, n)
    return (n + cols - 1) // cols, cols


def comparison_figures(scenario: Scenario, trajs: list[Trajectory], out: str | Path) -> list[Path]:
    """The comparison's figures, written into ``out``; returns their paths.

    arms.png (Fig. 4.2 style, one panel per controller), clearance.png (links and control points
    against α), joints.png (joint angles against α), tracking.png (tracking error against α),
    step_time.png (time per sample per controller), singularities.png (EJM indicators, when recorded).
    """
    out = Path(out)
    written = []
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    rows, cols = _grid(len(trajs))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.8 * rows), squeeze=False)
    for ax, traj in zip(axes.flat, trajs, strict=False):
        draw_scene(ax, scenario, traj)
        ok = "success" if _success(traj) else "failed"
        ax.set_title(f"{traj.controller} ({ok})")
    for ax in list(axes.flat)[len(trajs) :]:
        ax.axis("off")
    fig.suptitle(f"{scenario.name}: the arm every {360 // 12}° of the path")
    fig.tight_layout()
    written.append(_save(fig, out / "arms.png"))

    fig, (ax_l, ax_c) = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True)
    for i, traj in enumerate(trajs):
        ax_l.plot(_alpha(traj), traj.clearance_links, color=colors[i % len(colors)], label=traj.controller)
        if np.any(np.isfinite(traj.clearance_control_points)):
            ax_c.plot(_alpha(traj), traj.clearance_control_points, color=colors[i % len(colors)], label=traj.controller)
    for ax, title in ((ax_l, "links (min over links)"), (ax_c, "control points (min)")):
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel("α [deg]")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
    ax_l.set_ylabel("clearance [m]")
    ax_l.legend(fontsize=8)
    fig.tight_layout()
    written.append(_save(fig, out / "clearance.png"))

    nq = trajs[0].q.shape[1]
    fig, axes = plt.subplots(1, nq, figsize=(3.6 * nq, 3.6), squeeze=False)
    for j, ax in enumerate(axes.flat):
        for i, traj in enumerate(trajs):
            ax.plot(_alpha(traj), np.degrees(traj.q[:, j]), color=colors[i % len(colors)], label=traj.controller)
        ax.set_title(f"joint {j + 1}")
        ax.set_xlabel("α [deg]")
        ax.grid(True, alpha=0.3)
    axes.flat[0].set_ylabel("θ [deg]")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    written.append(_save(fig, out / "joints.png"))

    fig, ax = plt.subplots(figsize=(8, 4.2))
    for i, traj in enumerate(trajs):
        ax.semilogy(
            _alpha(traj)[1:],
            np.maximum(traj.tracking_error[1:], 1e-12),
            color=colors[i % len(colors)],
            label=traj.controller,
        )
    ax.axhline(trajs[0].tolerance, color="k", ls=":", lw=1, label="tolerance")
    ax.set_xlabel("α [deg]")
    ax.set_ylabel("tracking error [m]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    written.append(_save(fig, out / "tracking.png"))

    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.boxplot([traj.step_time * 1e6 for traj in trajs], showfliers=False)
    ax.set_xticks(range(1, len(trajs) + 1), [t.controller for t in trajs])
    ax.set_yscale("log")
    ax.set_ylabel("time per sample [µs]")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    written.append(_save(fig, out / "step_time.png"))

    groups = {
        "singularities.png": ("singularity indicators (EJM)", ["sigma_min_JE", "det_Ja", "det_Jext"]),
        "residuals.png": (
            "HQP level residuals",
            sorted({k for t in trajs for k in t.info if k.startswith("residual_")}),
        ),
    }
    for filename, (title, names) in groups.items():
        names = [n for n in names if any(n in t.info for t in trajs)]
        if names:
            written.append(_indicator_figure(trajs, names, title, out / filename, colors))
    return written


def _indicator_figure(trajs: list[Trajectory], names: list[str], title: str, path: Path, colors) -> Path:
    """Per-sample indicators against α, one panel each (at most three per row)."""
    rows, cols = _grid(len(names))
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.8 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        for i, traj in enumerate(trajs):
            if name in traj.info:
                ax.plot(_alpha(traj)[1:], traj.info[name], color=colors[i % len(colors)], label=traj.controller)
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
    fig.tight_layout()
    return _save(fig, path)


def _success(traj: Trajectory) -> bool:
    from qpik.metrics import compute_metrics

    return compute_metrics(traj).success


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
