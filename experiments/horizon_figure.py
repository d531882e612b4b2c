"""One Panda campaign problem where qp is pinned by the sphere and the horizon controller goes round early.

Run:  python experiments/horizon_figure.py [--problem 36] [--out docs/figures/horizon.png]

The problem is drawn as in ``experiments/panda_campaign.py`` (seed 7). ``qp`` and ``mpc`` (its defaults) run it
tracking the clock; the figure shows, seen from above, the path, the sphere (and its d_s shell at the sphere's
height) and the hand's path of both, with the samples where each is more than 2 mm off a far and reachable
reference marked and the point of the arm held at d_s from the sphere dotted; below, the tracking error of
both against time, the far and reachable samples shaded.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from qpik.collision import CoalDistanceModel
from qpik.plots.style import plt, save_figure
from qpik.runs import build_controller, parameter_names
from qpik.simulation import simulate
from qpik.state import KinematicState
from qpik.studies.campaign.panda import SETTINGS, draw, path_body_clearance, problem_scenario

#: the margin over d_s of a reachable sample [m] (experiments/panda_campaign.py's --reach-margin default)
REACH_MARGIN = 0.010


def run(scene, controller: str):
    params = {k: v for k, v in SETTINGS.items() if k in parameter_names(controller)}
    return simulate(build_controller(scene, controller, params, None), scene)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", type=int, default=36)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/horizon.png"))
    args = parser.parse_args()
    problem = draw(7, args.problem)
    scene = problem_scenario(problem)
    sphere = scene.obstacles[0]
    runs = {name: run(scene, name) for name in ("qp", "mpc")}
    x_ref = runs["qp"].x_ref
    far = sphere.segment_distance(x_ref, x_ref).d > SETTINGS["d_infl"]
    reachable = far & (path_body_clearance(scene) >= SETTINGS["d_s"] + REACH_MARGIN)
    c = np.array(problem.center)
    fig, (top, err) = plt.subplots(2, 1, figsize=(7.5, 9.0), gridspec_kw={"height_ratios": [1.4, 1.0]})
    a = np.linspace(0, 2 * np.pi, 200)
    top.plot(problem.radius * np.cos(a) * 1e3, problem.radius * np.sin(a) * 1e3, "k:", lw=0.8, label="the path")
    s = np.array(sphere.center3) - c
    for radius, style in ((sphere.radius, "-"), (sphere.radius + SETTINGS["d_s"], "--")):
        top.plot((s[0] + radius * np.cos(a)) * 1e3, (s[1] + radius * np.sin(a)) * 1e3, "r" + style, lw=1.0)
    top.plot([], [], "r-", label=f"the sphere ({sphere.radius * 1e3:.0f} mm), its d_s shell")
    model = CoalDistanceModel(scene.robot, scene.obstacles)
    state = KinematicState(scene.robot, scene.q0)
    for (name, traj), color in zip(runs.items(), ("tab:blue", "tab:green"), strict=True):
        contact = []  # the robot's point closest to the sphere, where a body is within 2 mm of d_s
        for q in traj.q:
            state.update(q)
            distances = model.evaluate(state, with_rows=False)
            i = int(np.argmin(distances.d))
            if distances.d[i] < SETTINGS["d_s"] + 2e-3:
                contact.append(distances.p_robot[i] - c)
        if contact:
            points = np.array(contact) * 1e3
            top.plot(points[:, 0], points[:, 1], ".", color=color, ms=2, alpha=0.5)
        x = (traj.x - c) * 1e3
        miss = reachable & (traj.tracking_error > 2e-3)
        worst = traj.tracking_error[reachable].max()
        label = f"{name}: worst far & reachable error {worst * 1e3:.1f} mm"
        top.plot(x[:, 0], x[:, 1], color=color, lw=1.4, label=label)
        top.plot(x[miss, 0], x[miss, 1], "x", color=color, ms=4)
        t = np.arange(len(traj.q)) * scene.dt
        err.plot(t, np.maximum(traj.tracking_error * 1e3, 1e-3), color=color, label=name)
        print(f"{name}: worst far & reachable error {worst * 1e3:.2f} mm, {int(miss.sum())} of {int(reachable.sum())} "
              f"far & reachable samples beyond 2 mm, tracking max {traj.tracking_error.max() * 1e3:.1f} mm, "
              f"min link clearance {traj.clearance_links.min() * 1e3:.2f} mm")  # fmt: skip
    top.plot([], [], "kx", label="beyond 2 mm at a far & reachable sample")
    top.plot([], [], "k.", label="the body's point held at d_s (the gripper, below and beside the hand frame)")
    top.annotate("start", (x_ref[0, 0] * 1e3 - c[0] * 1e3, x_ref[0, 1] * 1e3 - c[1] * 1e3), fontsize=7)
    top.set_aspect("equal")
    top.set_xlabel("x − circle centre [mm]")
    top.set_ylabel("y − circle centre [mm]")
    top.legend(fontsize=7, loc="best")
    t = np.arange(len(x_ref)) * scene.dt
    err.fill_between(t, 0, 1, where=reachable, transform=err.get_xaxis_transform(), color="0.9",
                     label="far & reachable samples")  # fmt: skip
    err.axhline(2.0, color="k", lw=0.6, ls=":")
    err.set_yscale("log")
    err.set_xlabel("time [s]")
    err.set_ylabel("tracking error [mm]")
    err.legend(fontsize=8)
    fig.suptitle(f"Panda campaign problem {args.problem} (seed 7), seen from above: qp and the horizon controller")
    fig.tight_layout()
    print(f"wrote {save_figure(fig, args.out)}")


if __name__ == "__main__":
    main()
