"""One Panda campaign problem where tracking the clock fails and following the path succeeds: a figure.

Run:  python experiments/path_following_figure.py [--problem 36] [--out docs/figures/path_following.png]

The problem is drawn as in ``experiments/panda_campaign.py`` (seed 7). ``qp`` runs it twice, with
follow=trajectory and follow=path (qpik.tasks.path); the figure shows the reference's progress s against
the clock, the contour error (distance from the hand to the path) of both runs, and the lag (k − s) dt.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from qpik.metrics import compute_metrics
from qpik.plots.style import plt, save_figure
from qpik.runs import build_controller, parameter_names
from qpik.simulation import simulate
from qpik.studies.campaign.panda import SETTINGS, draw, problem_scenario


def run(problem: int, follow: str):
    scene = problem_scenario(draw(7, problem))
    params = {k: v for k, v in SETTINGS.items() if k in parameter_names("qp")}
    params["follow"] = follow
    traj = simulate(build_controller(scene, "qp", params, None), scene)
    return scene, traj, compute_metrics(traj)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", type=int, default=36)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/path_following.png"))
    args = parser.parse_args()
    runs = {f: run(args.problem, f) for f in ("trajectory", "path")}
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    for follow, (scene, traj, m) in runs.items():
        t = np.arange(len(traj.q)) * scene.dt
        label = f"follow={follow}: success {m.success}, contour max {m.contour_error_max * 1e3:.0f} mm"
        axes[0].plot(t, traj.progress * scene.dt, label=f"follow={follow}")
        axes[1].plot(t, traj.contour_error * 1e3, label=label)
        axes[2].plot(t, (np.arange(len(traj.q)) - traj.progress) * scene.dt, label=f"follow={follow}")
        print(f"{follow}: {m.completed_steps} samples (nominal {scene.samples}), success {m.success}, "
              f"contour max {m.contour_error_max * 1e3:.1f} mm, tracking max {m.tracking_error_max * 1e3:.1f} mm, "
              f"lag max {m.lag_max:.2f} s, min clearance {m.min_clearance_links * 1e3:.1f} mm")  # fmt: skip
    scene = runs["path"][0]
    axes[0].plot([0, scene.samples * scene.dt], [0, scene.samples * scene.dt], "k:", lw=0.8, label="the clock")
    axes[0].set_ylabel("progress s · dt [s]")
    axes[1].set_ylabel("contour error [mm]")
    axes[1].axhline(2.0, color="k", lw=0.6, ls=":")
    axes[2].set_ylabel("lag (k − s) dt [s]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"Panda campaign problem {args.problem} (seed 7), qp: the clock against the path")
    fig.tight_layout()
    print(f"wrote {save_figure(fig, args.out)}")


if __name__ == "__main__":
    main()
