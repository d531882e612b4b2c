"""Soak test: 10,000 control steps with a moving obstacle; no penetration, no memory growth.

Run: python experiments/soak.py [--steps 10000] [--controller qp]

The paper's arm sweeps its circle back and forth (α from 0° to 300° and back, 1° per sample, repeated:
a chain fixed at its base cannot wind around the obstacle more than once, so full turns do not repeat)
while a second circle, an intruder of radius 0.2 m, oscillates above the arm
(centre (1.0 + 0.5 sin(2π t / 7 s), 5.8)), its velocity fed to the controller every sample.
Prints the minimum link clearance to each obstacle, the samples that penetrate beyond 1e-6 m, the
step statuses, and the process's memory (tracemalloc's traced size and the resident set) at the start
and every 2,000 samples, with the growth between the first checkpoint and the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import resource
import time
import tracemalloc

import numpy as np
import pinocchio as pin

from qpik.distances import DistanceModel
from qpik.geometry import Circle
from qpik.paths import WaypointsPath
from qpik.presets import make_controller
from qpik.scenarios import load_scenario
from qpik.state import KinematicState

TOLERANCE = 1e-6


def intruder_at(t: float) -> Circle:
    """The oscillating circle at time t [s], with its instantaneous velocity."""
    omega = 2 * math.pi / 7.0
    x = 1.0 + 0.5 * math.sin(omega * t)
    vx = 0.5 * omega * math.cos(omega * t)
    return Circle("intruder", center=(x, 5.8), radius=0.2, velocity=(vx, 0.0))


def back_and_forth(scenario, steps: int):
    """The scenario with its circle swept 0° → 300° → 0°, repeated, over ``steps`` samples."""
    circle = scenario.path
    sweep = np.radians(np.concatenate([np.arange(0, 300), np.arange(300, 0, -1)]))
    turns = steps // len(sweep) + 1
    alpha = np.tile(sweep, turns)[: steps + 1]
    u, v = circle.basis
    points = circle.center + circle.radius * (np.cos(alpha)[:, None] * u + np.sin(alpha)[:, None] * v)
    return dataclasses.replace(scenario, path=WaypointsPath(points, samples=steps, dt=circle.dt))


def rss_mb() -> float:
    """Resident set size [MB] (from /proc/self/statm)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--controller", default="qp")
    args = parser.parse_args()

    base = back_and_forth(load_scenario("paper"), args.steps)
    controller = make_controller(args.controller, base)
    obstacles = (base.obstacles[0], intruder_at(0.0))
    controller.set_obstacles(obstacles)
    metrics_model = DistanceModel(base.links, obstacles)
    state = KinematicState(base.robot, base.q0)
    controller.reset(state)
    model = base.robot.model
    frame = base.robot.frame_id(base.end_effector)

    tracemalloc.start()
    min_clear = np.full(2, np.inf)
    penetrations = 0
    statuses: dict[str, int] = {}
    worst_error = 0.0
    checkpoints = []
    t0 = time.perf_counter()
    for k in range(1, args.steps + 1):
        obstacles = (base.obstacles[0], intruder_at(k * base.dt))
        controller.set_obstacles(obstacles)
        result = controller.step(state, base.path.reference(k))
        if not np.all(np.isfinite(result.dq)):
            raise SystemExit(f"step {k}: non-finite dq ({result.status})")
        state.update(pin.integrate(model, state.q, result.dq))
        statuses[result.status] = statuses.get(result.status, 0) + 1
        metrics_model.set_obstacles(obstacles)
        d = metrics_model.evaluate(state, with_rows=False)
        per_obstacle = d.d.reshape(2, -1).min(axis=1)
        min_clear = np.minimum(min_clear, per_obstacle)
        penetrations += int(per_obstacle.min() < -TOLERANCE)
        worst_error = max(
            worst_error, float(np.linalg.norm(base.path.reference(k).position - state.frame_position(frame)))
        )
        if k == 1 or k % 2000 == 0:
            traced, _ = tracemalloc.get_traced_memory()
            checkpoints.append((k, traced / 1e6, rss_mb()))
    wall = time.perf_counter() - t0

    print(f"soak: {args.controller} on the paper arm, {args.steps} samples with an oscillating intruder, {wall:.1f} s")
    print(f"  min link clearance: circle0 {min_clear[0]:.4f} m, intruder {min_clear[1]:.4f} m")
    print(f"  samples penetrating beyond {TOLERANCE:g} m: {penetrations}")
    print(f"  tracking error max {worst_error:.3e} m; statuses {statuses}")
    for k, traced, rss in checkpoints:
        print(f"  sample {k:6d}: traced {traced:8.3f} MB, resident {rss:8.1f} MB")
    (k0, t_first, r_first), (k1, t_last, r_last) = checkpoints[1 if len(checkpoints) > 2 else 0], checkpoints[-1]
    print(f"  growth from sample {k0} to {k1}: traced {t_last - t_first:+.3f} MB, resident {r_last - r_first:+.1f} MB")


if __name__ == "__main__":
    main()
