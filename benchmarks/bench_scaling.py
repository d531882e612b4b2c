"""Time per control step of qpik's QP controller against the number of obstacle pairs and of joints.

Two curves against the number of robot-primitive × obstacle pairs P:

- ``coal``: the Panda of ``peer-panda-sphere`` (coal distances on convex hulls, broadphase on) with b of its 15
  collision bodies and m spheres (radius 0.03 m) on a ring of radius 0.30 m around the path's centre, at
  the path's height, so that P = b·m;
- ``analytic``: the paper's planar 4-joint arm (4 link segments, vectorised analytic distances) with m
  circles (radius 0.2 m) on a ring of radius 4.5 m around the path's centre, P = 4·m.

One curve against the number of joints n: a planar chain of n revolute joints (total length 8 m, written as
a URDF in a temporary folder), position task on its tip along a circle of radius 1 m, one circle obstacle,
n link segments.

Each point is the median (and 95th percentile) over ``--passes`` passes of ``--steps`` samples after one
warm-up pass, on one pinned core, with the default backend (daqp). A step is the whole control step as
:func:`qpik.simulation.simulate` measures it.

    python benchmarks/bench_scaling.py [--steps 200] [--passes 3] [--core 1] [--out docs/figures/performance]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from qpik.collision import coal_distance_factory
from qpik.geometry import Circle, Sphere
from qpik.paths import CirclePath
from qpik.presets import make_controller
from qpik.robot import Robot
from qpik.scenarios import load_scenario
from qpik.scenarios.base import Scenario
from qpik.simulation import simulate


def pin_to_core(core: int) -> int:
    cores = sorted(os.sched_getaffinity(0))
    chosen = core if core in cores else cores[-1]
    os.sched_setaffinity(0, {chosen})
    return chosen


def time_scene(scenario: Scenario, params: dict, steps: int, passes: int) -> dict:
    """Median and p95 [µs] of the qp step over ``passes`` passes of ``steps`` samples (after a warm-up)."""
    make = lambda: make_controller("qp", scenario, params)  # noqa: E731
    simulate(make(), scenario, steps=steps)
    times, clear, statuses = [], [], []
    for _ in range(passes):
        traj = simulate(make(), scenario, steps=steps)
        times.append(traj.step_time)
        clear.append(traj.clearance_links.min())
        statuses.extend(traj.status)
    t = np.concatenate(times) * 1e6
    return {
        "median_us": float(np.median(t)),
        "p95_us": float(np.percentile(t, 95)),
        "min_clearance_m": float(min(clear)),
        "relaxed_fraction": float(np.mean([s != "ok" for s in statuses])),
    }


def ring(center: np.ndarray, radius: float, count: int, z: float | None) -> list[np.ndarray]:
    angles = np.linspace(0.0, 2 * np.pi, count, endpoint=False) + np.pi / 7
    pts = []
    for a in angles:
        p = np.array([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a), center[2] if z is None else z])
        pts.append(p)
    return pts


def coal_curve(steps: int, passes: int) -> list[dict]:
    base = load_scenario("peer-panda-sphere")
    bodies = base.link_distances().body_names
    out = []
    for b, m in ((1, 1), (2, 1), (5, 1), (10, 1), (15, 1), (10, 2), (15, 2), (10, 5), (15, 4), (10, 10), (15, 7)):
        centers = ring(np.array([0.45, 0.0, 0.40]), 0.30, m, None)
        spheres = tuple(Sphere(f"s{i}", center=c, radius=0.03) for i, c in enumerate(centers))
        scene = dataclasses.replace(
            base, obstacles=spheres, distance_model=coal_distance_factory(bodies=bodies[:b]), name=f"coal-{b}x{m}"
        )
        r = time_scene(scene, {"d_s": 0.02, "posture": 1e-3, "posture_gain": 1.0}, steps, passes)
        r.update(pairs=b * m, bodies=b, obstacles=m)
        out.append(r)
        print(
            f"coal      P={b * m:4d} ({b:2d} bodies x {m:2d} spheres): median {r['median_us']:7.1f} us, "
            f"p95 {r['p95_us']:7.1f} us, min clearance {r['min_clearance_m']:.3f} m"
        )
    return out


def analytic_curve(steps: int, passes: int) -> list[dict]:
    base = load_scenario("paper")
    center = np.array([2 * np.sqrt(3.0), 2.0, 0.0])
    out = []
    for m in (1, 2, 3, 5, 8, 12, 18, 25):
        circles = tuple(Circle(f"c{i}", center=c[:2], radius=0.2) for i, c in enumerate(ring(center, 4.5, m, 0.0)))
        scene = dataclasses.replace(base, obstacles=circles, name=f"analytic-{m}")
        r = time_scene(scene, {}, steps, passes)
        r.update(pairs=4 * m, obstacles=m)
        out.append(r)
        print(f"analytic  P={4 * m:4d} ({m:2d} circles): median {r['median_us']:7.1f} us, p95 {r['p95_us']:7.1f} us")
    return out


def chain_urdf(n: int, length: float) -> str:
    """A planar chain of n revolute z joints, links of length/n along x, tip frame ``tip``."""
    seg = length / n
    parts = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '  <link name="base"/>']
    parent = "base"
    for i in range(1, n + 1):
        origin = "0 0 0" if i == 1 else f"{seg} 0 0"
        parts += [
            f'  <joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{origin}" rpy="0 0 0"/><axis xyz="0 0 1"/>'
            '<limit lower="-3.1" upper="3.1" effort="10" velocity="5"/></joint>',
            f'  <link name="l{i}"><inertial><mass value="1"/><origin xyz="{seg / 2} 0 0"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>',
        ]
        parent = f"l{i}"
    parts += [
        f'  <joint name="tip_fixed" type="fixed"><parent link="{parent}"/><child link="tip"/>'
        f'<origin xyz="{seg} 0 0" rpy="0 0 0"/></joint>',
        '  <link name="tip"/>',
        "</robot>",
    ]
    return "\n".join(parts)


def dof_curve(steps: int, passes: int) -> list[dict]:
    out = []
    length = 8.0
    with tempfile.TemporaryDirectory() as tmp:
        for n in (3, 4, 6, 8, 12, 16, 24, 32):
            path = Path(tmp) / f"chain{n}.urdf"
            path.write_text(chain_urdf(n, length))
            robot = Robot.from_urdf(path)
            q0 = np.full(n, 0.6 / n * 4)  # a curled chain
            q0[0] = 0.3
            from qpik.state import KinematicState

            tip = KinematicState(robot, q0).frame_position(robot.frame_id("tip"))
            center = tip - np.array([1.0, 0.0, 0.0])
            scene = Scenario(
                name=f"chain{n}",
                description=f"planar chain of {n} joints",
                robot=robot,
                q0=q0,
                end_effector="tip",
                task_type="position2d",
                path=CirclePath(center=center, radius=1.0, start_angle=0.0, arc=2 * np.pi, samples=steps, dt=0.01),
                obstacles=(Circle("c0", center=(center[0] + 0.2, center[1] - 2.5), radius=0.5),),
                links=tuple(robot.chain_segments("tip")),
                control_points=(),
                tolerance=0.05,
            )
            r = time_scene(scene, {"d_s": 0.05}, steps, passes)
            r.update(dof=n)
            out.append(r)
            print(f"dof       n={n:3d}: median {r['median_us']:7.1f} us, p95 {r['p95_us']:7.1f} us")
    return out


def plot(results: dict, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, label in (("coal", "Panda, coal (convex hulls)"), ("analytic", "planar arm, analytic circles")):
        rows = results[key]
        P = [r["pairs"] for r in rows]
        ax.plot(P, [r["median_us"] for r in rows], "o-", label=f"{label}: median")
        ax.plot(P, [r["p95_us"] for r in rows], ":", color=ax.lines[-1].get_color(), label=f"{label}: p95")
    ax.set_xlabel("robot × obstacle pairs")
    ax.set_ylabel("time per control step [µs]")
    ax.set_title("qpik qp [daqp]: step time vs pairs")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    files.append(out / "scaling_pairs.png")
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    rows = results["dof"]
    n = [r["dof"] for r in rows]
    ax.plot(n, [r["median_us"] for r in rows], "o-", label="median")
    ax.plot(n, [r["p95_us"] for r in rows], ":", label="p95")
    ax.set_xlabel("joints (planar chain, one circle obstacle)")
    ax.set_ylabel("time per control step [µs]")
    ax.set_title("qpik qp [daqp]: step time vs DoF")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    files.append(out / "scaling_dof.png")
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)
    return files


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="samples per pass (default 200)")
    parser.add_argument("--passes", type=int, default=3, help="timed passes per point (default 3)")
    parser.add_argument("--core", type=int, default=1)
    parser.add_argument("--out", default="docs/figures/performance", help="folder for the plots and scaling.json")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    core = pin_to_core(args.core)
    print(f"pinned to core {core}; load average {os.getloadavg()[0]:.2f}")
    results = {
        "coal": coal_curve(args.steps, args.passes),
        "analytic": analytic_curve(args.steps, args.passes),
        "dof": dof_curve(args.steps, args.passes),
    }
    out = Path(args.out)
    files = plot(results, out)
    (out / "scaling.json").write_text(json.dumps(results, indent=2))
    print(f"load average after the run {os.getloadavg()[0]:.2f}; wrote", ", ".join(str(f) for f in files))


if __name__ == "__main__":
    main()
