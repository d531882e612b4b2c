"""The arm's bodies and the sphere at each controller's closest approach, on one Panda campaign problem.

Run:  python experiments/paper_methods_3d_figure.py [--problem 2] [--controllers pinv,gpm,ejm-newton,qp,hqp]
      [--set max_iter=10 ...] [--out docs/figures/paper_methods_3d.png]

Each controller runs the problem with the campaign's settings (experiments/panda_campaign.py: d_s = 0.02 m,
d_infl = 0.10 m, ξ = 0.04 m, GPM's η and ρ0 of ``qpik.scenarios.arms.PAPER_METHODS_3D``; ``--set`` as the
campaign's). Its sample of closest approach is the one where a collision body is nearest the sphere, measured
with coal on the convex hulls the controllers use (a fresh model, not the controller's). One panel per
controller: every collision body at that sample (its convex hull, the nearest in red), the sphere, the path and
the hand's trace up to that sample.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from panda_campaign import SETTINGS
from scipy.spatial import ConvexHull

from qpik.collision import CoalDistanceModel
from qpik.plots.style import plt, save_figure
from qpik.runs import PreparedRun, build_controller, controller_settings, execute, parameter_names, split_settings
from qpik.state import KinematicState
from qpik.studies.campaign.panda import draw, problem_scenario


def vertices(geometry) -> np.ndarray:
    """Points (K, 3) whose convex hull is the collision geometry (in its own frame) [m]."""
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide)
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    if isinstance(geometry, (coal.Capsule, coal.Cylinder)):
        r, h = geometry.radius, geometry.halfLength
        a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], axis=1)
        caps = [ring + np.array([0.0, 0.0, z]) for z in (-h, h)]
        if isinstance(geometry, coal.Capsule):
            caps += [np.array([[0, 0, -h - r], [0, 0, h + r]])]
        return np.concatenate(caps)
    if isinstance(geometry, coal.Sphere):
        u, v = np.meshgrid(np.linspace(0, np.pi, 7), np.linspace(0, 2 * np.pi, 12))
        return geometry.radius * np.stack([np.sin(u) * np.cos(v), np.sin(u) * np.sin(v), np.cos(u)], -1).reshape(-1, 3)
    return np.asarray(geometry.points())


def bodies_at(robot, q: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, world points, hull triangles) of every moving collision body at q."""
    model, gmodel = robot.model, robot.collision_model
    data, gdata = model.createData(), gmodel.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, gmodel, gdata)
    out = []
    for i, obj in enumerate(gmodel.geometryObjects):
        if obj.parentJoint == 0:
            continue
        local = vertices(obj.geometry)
        M = gdata.oMg[i]
        world = local @ np.asarray(M.rotation).T + np.asarray(M.translation)
        out.append((model.frames[obj.parentFrame].name, world, ConvexHull(world).simplices))
    return out


def closest_approach(scene, traj) -> tuple[int, float, str]:
    """(sample, clearance [m], body) where a collision body is nearest the sphere (coal, a fresh model)."""
    model = CoalDistanceModel(scene.robot, scene.obstacles)
    state = KinematicState(scene.robot, scene.q0)
    best = (0, np.inf, "")
    for k, q in enumerate(traj.q):
        state.update(q)
        d = model.evaluate(state, with_rows=False).d
        j = int(np.argmin(d))
        if d[j] < best[1]:
            best = (k, float(d[j]), model.names[j].split("/")[0])
    return best


def panel(ax, scene, traj, name: str, sample: int, clearance: float, nearest: str, success: bool) -> None:
    for body, points, triangles in bodies_at(scene.robot, traj.q[sample]):
        color = "C3" if body == nearest else "0.65"
        ax.add_collection3d(Poly3DCollection(points[triangles], facecolor=color, edgecolor="none", alpha=0.55))
    sphere = scene.obstacles[0]
    u, v = np.meshgrid(np.linspace(0, np.pi, 16), np.linspace(0, 2 * np.pi, 24))
    c, r = np.asarray(sphere.center3), sphere.radius
    ax.plot_surface(c[0] + r * np.sin(u) * np.cos(v), c[1] + r * np.sin(u) * np.sin(v), c[2] + r * np.cos(u),
                    color="C0", alpha=0.35, linewidth=0)  # fmt: skip
    path = np.array([scene.path.at(float(k))[0] for k in range(scene.samples + 1)])
    ax.plot(*path.T, color="k", lw=0.8, ls="--")
    ax.plot(*traj.x[: sample + 1].T, color="C2", lw=1.2)
    center = c
    span = 0.28
    ax.set_xlim(center[0] - span, center[0] + span)
    ax.set_ylim(center[1] - span, center[1] + span)
    ax.set_zlim(center[2] - span, center[2] + span)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-60)
    ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
    verdict = "success" if success else "failed"
    ax.set_title(f"{name} ({verdict})\nsample {sample}: {nearest} at {clearance * 1e3:.1f} mm", fontsize=9)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", type=int, default=2)
    parser.add_argument("--controllers", default="pinv,gpm,ejm-newton,qp,hqp")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", type=Path, default=Path("docs/figures/paper_methods_3d.png"))
    args = parser.parse_args()
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    extra = controller_settings(names, split_settings(args.set))
    scene = problem_scenario(draw(7, args.problem))
    fig = plt.figure(figsize=(3.2 * len(names), 3.9))
    for i, name in enumerate(names):
        params = {**{k: v for k, v in SETTINGS.items() if k in parameter_names(name)}, **extra[name]}
        traj, row = execute(PreparedRun(scene, build_controller(scene, name, params, None)))
        sample, clearance, nearest = closest_approach(scene, traj)
        reason = row["failure_reason"] or "success"
        print(f"{name}: closest approach at sample {sample}, {nearest} {clearance * 1e3:.1f} mm; {reason}")
        panel(fig.add_subplot(1, len(names), i + 1, projection="3d"), scene, traj, name, sample, clearance, nearest,
              bool(row["success"]))  # fmt: skip
    fig.suptitle(f"Panda campaign problem {args.problem}: the bodies at each controller's closest approach to the "
                 "sphere (nearest body red; path dashed, hand's trace green)", fontsize=10)  # fmt: skip
    save_figure(fig, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
