"""What ``VelocityDamper.set_obstacles`` costs per call when a control loop hands it moved obstacles every cycle.

The damper is the one of the peers' sphere scene (``peer-panda-sphere``, as benchmarks/bench_peers.py builds
it: example-robot-data's Panda with its collision meshes as convex hulls, the scene's 0.05 m sphere, the 15
link pairs, the scene's d_s, d_infl and ξ). Each call gets a new sphere, moved along the scene's circle
(as a loop would build it from a tracker's estimate, with a velocity): only its position and velocity
change. The spheres are made before the timer (``Sphere.moved`` validates its fields, which is the
caller's cost), one per call, so that nothing the damper derives from an obstacle is reused across calls.

    python benchmarks/bench_set_obstacles.py [--calls 20000] [--rounds 5] [--core 1]

It prints the median over the rounds of the time per call [µs]; run it with ``PYTHONPATH`` on another
checkout of qpik to compare two versions.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

import qpik
from qpik.constraints import VelocityDamper
from qpik.runs import prepare_run
from qpik.scenarios import load_scenario

SCENE = "peer-panda-sphere"


def scene_damper() -> tuple[VelocityDamper, list]:
    """The scene's damper (bench_peers.QpikRunner's) and its obstacles."""
    scenario = load_scenario(SCENE)
    p = prepare_run(scenario.name, "qp", "daqp", {})[1].params
    bodies = scenario.link_distances().body_names
    obstacles = list(scenario.obstacles)
    damper = VelocityDamper(scenario.robot, obstacles, d_s=p.d_s, d_infl=p.d_infl, xi=p.xi, bodies=bodies)
    return damper, obstacles


def moved_spheres(sphere, calls: int, dt: float = 0.01) -> list:
    """``calls`` copies of ``sphere`` along a horizontal circle of radius 0.02 m (period 4 s), with their
    velocity [m/s]: one new obstacle per call."""
    out = []
    omega = 2 * np.pi / 4.0
    for k in range(calls):
        t = k * dt
        offset = 0.02 * np.array([np.cos(omega * t) - 1.0, np.sin(omega * t), 0.0])
        velocity = 0.02 * omega * np.array([-np.sin(omega * t), np.cos(omega * t), 0.0])
        out.append(type(sphere)(sphere.name, center=sphere.center + offset, radius=sphere.radius, velocity=velocity))
    return out


def time_calls(damper: VelocityDamper, spheres: list) -> float:
    """Mean time of ``damper.set_obstacles([s])`` over the spheres [µs per call]."""
    t0 = time.perf_counter()
    for s in spheres:
        damper.set_obstacles([s])
    return (time.perf_counter() - t0) / len(spheres) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000, help="set_obstacles calls per round (default 20000)")
    parser.add_argument("--rounds", type=int, default=5, help="rounds (default 5)")
    parser.add_argument("--core", type=int, default=1, help="core to pin to (default 1; the last one if absent)")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    core = args.core if args.core in cores else cores[-1]
    os.sched_setaffinity(0, {core})
    damper, (sphere,) = scene_damper()
    rows = len(damper.names)
    time_calls(damper, moved_spheres(sphere, 1000))  # warm-up
    figures = [time_calls(damper, moved_spheres(sphere, args.calls)) for _ in range(args.rounds)]
    assert len(damper.names) == rows
    print(f"qpik from {os.path.dirname(qpik.__file__)}; pinned to core {core}; load average {os.getloadavg()[0]:.2f}")
    print(f"{SCENE}: VelocityDamper.set_obstacles with a moved sphere ({rows} rows), {args.calls} calls per round")
    print(f"per round [us/call]: {', '.join(f'{t:.1f}' for t in figures)}")
    print(f"median: {statistics.median(figures):.1f} us per call")


if __name__ == "__main__":
    main()
