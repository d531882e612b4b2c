"""What far tracking on the Panda campaign costs in orientation: position above orientation in a cascade.

Run:  python experiments/panda_orientation_priority.py [--problems 200] [--seed 7] [--workers 2]

In most of the campaign's problems the hand's own body, placed exactly on a far path sample with its
orientation held, is within d_s of the sphere (experiments/hand_reach_figure.py), so the pose task cannot be
met there. This composes, with the library API, the problem that gives the orientation up first: level 1 the
dampers (d_s = 0.02 m, d_infl = 0.10 m, ξ = 0.04, SRDF self pairs) and the joint and velocity limits; level 2
the hand's position following the path (qpik.tasks.PathTask, rows "position", the defaults of follow=path);
level 3 the hand's start orientation (a FrameTask of orientation rows); level 4 the posture (gain 0.05), as
the hqp preset's cascade. The cascade keeps first-order priorities (``priority_tolerance=None``, as the hqp
preset). Per run: completed (the path done within 2× its nominal samples, no failed step), contour error
within 0.12 m, safe (every body ≥ d_s − 1 mm from the sphere, every self pair ≥ d_s_self − 1 mm), contour
error ≤ 2 mm where the reference is farther than d_infl from the sphere ("far"), and
the hand's rotation away from its start orientation, ‖log(R₀ᵀR)‖ [rad], at the far samples. Rates come with
95% Wilson intervals.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem
from qpik.constraints import JointPositionLimits, VelocityLimits
from qpik.constraints.damper import SELF_SAFETY_DISTANCE
from qpik.presets.qp import QPParams, scene_damper
from qpik.simulation import path_distances
from qpik.studies.campaign.panda import SETTINGS, draw, problem_scenario
from qpik.studies.campaign.statistics import wilson_interval
from qpik.studies.parallel import run_tasks
from qpik.tasks import FrameTask, PathTask, PostureTask


def run_one(task: tuple[int, int]) -> dict[str, Any]:
    """One problem through the four-level cascade (module doc)."""
    seed, index = task
    scene = problem_scenario(draw(seed, index))
    robot, dt = scene.robot, scene.dt
    state = KinematicState(robot, scene.q0)
    hand = robot.frame_id(scene.end_effector)
    start = np.array(state.frame_placement(hand).rotation)
    damper = scene_damper(scene, QPParams(d_s=SETTINGS["d_s"], d_infl=SETTINGS["d_infl"], xi=SETTINGS["xi"]))
    path = PathTask(robot, scene.end_effector, scene.path, rows="position")
    orientation = FrameTask(robot, scene.end_effector, rows="orientation")
    orientation.set_target(position=np.zeros(3), rotation=start)
    problem = Problem(
        robot,
        [
            Level(constraints=[damper, JointPositionLimits(robot), VelocityLimits(robot)]),
            Level(tasks=[path]),
            Level(tasks=[orientation]),
            Level(tasks=[PostureTask(robot, scene.q0, gain=0.05)]),
        ],
        priority_tolerance=None,
    )
    positions, references, turned, failed = [state.frame_position(hand).copy()], [path.reference_position()], [0.0], 0
    distances = scene.link_distances()
    obstacle_pairs = np.array([name.endswith("/" + scene.obstacles[0].name) for name in distances.names])
    clearance = [np.inf, np.inf]  # [to the sphere, of the self pairs] [m]
    while not path.completed and path.cycle < 2 * scene.samples:
        result = path.step(problem, state, dt)
        path.advance(result)
        failed += result.status == "failed"
        state.update(pin.integrate(robot.model, state.q, result.dq))
        positions.append(state.frame_position(hand).copy())
        references.append(path.reference_position())
        turned.append(float(np.linalg.norm(pin.log3(start.T @ np.array(state.frame_placement(hand).rotation)))))
        d = distances.evaluate(state, with_rows=False).d
        own = d[~obstacle_pairs].min(initial=np.inf)
        clearance = [min(clearance[0], d[obstacle_pairs].min()), min(clearance[1], own)]
    contour = path_distances(scene.path, np.array(positions))
    points = np.array(references)
    far = scene.obstacles[0].segment_distance(points, points).d > SETTINGS["d_infl"]
    rotation = np.array(turned)
    return {
        "problem": index,
        "completed": bool(path.completed and not failed),
        "contour_error_max": float(contour.max()),
        "far_contour_error_max": float(contour[far].max()) if far.any() else None,
        "far_rotation_max": float(rotation[far].max()) if far.any() else None,
        "completion_ratio": path.cycle / scene.samples,
        "safe": bool(clearance[0] >= SETTINGS["d_s"] - 1e-3 and clearance[1] >= SELF_SAFETY_DISTANCE - 1e-3),
    }


def failed(task: tuple[int, int], message: str) -> dict[str, Any]:
    """The row of a problem whose run raised."""
    return {"problem": task[1], "error": message}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=200)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    t0 = time.perf_counter()
    batch = run_tasks(run_one, [(args.seed, i) for i in range(args.problems)], failure=failed,
                      workers=args.workers, progress=True, label="orientation priority")  # fmt: skip
    rows = [r for r in batch.results if r is not None and "error" not in r]
    n = len(rows)
    completed = sum(r["completed"] for r in rows)
    success = sum(r["completed"] and r["contour_error_max"] <= 0.12 for r in rows)
    safe = sum(r["safe"] for r in rows)
    far = [r for r in rows if r["far_contour_error_max"] is not None]
    far_ok = sum(r["far_contour_error_max"] <= 2e-3 for r in far)
    turned = np.array([r["far_rotation_max"] for r in far])

    def rate(k: int, m: int) -> str:
        lo, hi = wilson_interval(k, m)
        return f"{k}/{m} ({lo:.2f}–{hi:.2f})"

    print(f"{args.problems} problems (seed {args.seed}), {args.workers} workers: {time.perf_counter() - t0:.0f} s; "
          f"{args.problems - n} raised")  # fmt: skip
    print("| completed (95% CI) | success (95% CI) | safe (95% CI) | far ≤ 2 mm (95% CI) | hand turned at far samples, "
          "median / p90 [rad] | completion ratio median |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    print(f"| {rate(completed, n)} | {rate(success, n)} | {rate(safe, n)} | {rate(far_ok, len(far))} "
          f"| {np.median(turned):.2f} / {np.percentile(turned, 90):.2f} "
          f"| {np.median([r['completion_ratio'] for r in rows]):.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
