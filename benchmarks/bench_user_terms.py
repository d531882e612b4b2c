"""What a user's own task or constraint costs per step beyond its own evaluation (pinned, interleaved).

On the peers' Panda scene with its sphere (pose task, posture, the dampers of 15 pairs, limits; one level),
four problems are timed step by step, interleaved round-robin: the built-in terms alone; with a user Task
whose error and Jacobian return precomputed arrays (its own evaluation ≈ two Python calls); with a user
Constraint returning a precomputed Inequality of one inactive row (stacked under the dampers' rows, one more
row for the solver); and with both. The overhead of a term is the step time with it minus the step time
without it, minus the time of its own methods measured alone.

    python benchmarks/bench_user_terms.py [--steps 2000] [--rounds 5] [--core 1]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import pinocchio as pin

from qpik import KinematicState, Level, Problem
from qpik.constraints import Constraint, Inequality, JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.scenarios import load_scenario
from qpik.tasks import FrameTask, PostureTask, Task


class ConstantTask(Task):
    """A user's task whose error and Jacobian cost nothing to compute (returned as they are)."""

    def __init__(self, nv: int):
        self.dim, self.name = 1, "user_task"
        self._J, self._e = np.zeros((1, nv)), np.zeros(1)
        self._J[0, 0] = 1.0

    def error(self, state):
        return self._e

    def jacobian(self, state):
        return self._J


class ConstantConstraint(Constraint):
    """A user's constraint of one inactive row (h = +inf), returned as it is."""

    def __init__(self, nv: int):
        self.names = ("user_row",)
        self._value = Inequality(np.zeros((1, nv)), np.array([np.inf]), self.names)

    def evaluate(self, state, dt):
        return self._value


def problems(scene) -> dict[str, tuple[Problem, FrameTask]]:
    robot = scene.robot
    bodies = scene.link_distances().body_names
    out = {}
    for label, extra_task, extra_row in (("built-in", False, False), ("+ task", True, False),
                                         ("+ constraint", False, True), ("+ both", True, True)):  # fmt: skip
        hand = FrameTask(robot, scene.end_effector, rows="pose")
        tasks = [hand, PostureTask(robot, scene.q0, weight=1e-3, gain=1.0)]
        tasks += [ConstantTask(robot.nv)] if extra_task else []
        damper = VelocityDamper(robot, list(scene.obstacles), d_s=0.02, d_infl=0.3, xi=0.25, bodies=bodies)
        constraints = [damper, JointPositionLimits(robot), VelocityLimits(robot)]
        constraints += [ConstantConstraint(robot.nv)] if extra_row else []
        out[label] = (Problem(robot, [Level(tasks=tasks, constraints=constraints)]), hand)
    return out


def one_pass(scene, problem: Problem, hand: FrameTask, steps: int) -> np.ndarray:
    state = KinematicState(scene.robot, scene.q0)
    problem.reset()
    R0 = np.array(state.frame_placement(hand.frame_id).rotation)
    times = np.empty(steps)
    for k in range(steps):
        ref = scene.path.reference(k % scene.samples + 1)
        hand.set_target(position=ref.position, rotation=ref.rotation @ R0)
        t0 = time.perf_counter()
        dq = problem.solve(state, scene.dt).dq
        state.update(pin.integrate(scene.robot.model, state.q, dq))
        times[k] = time.perf_counter() - t0
    return times


def own_cost(n: int = 200000) -> tuple[float, float]:
    """Time of the user task's two methods and of the constraint's evaluate, called alone [µs]."""
    task, row = ConstantTask(7), ConstantConstraint(7)
    t0 = time.perf_counter()
    for _ in range(n):
        task.jacobian(None)
        task.error(None)
    t1 = time.perf_counter()
    for _ in range(n):
        row.evaluate(None, 0.01)
    t2 = time.perf_counter()
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--core", type=int, default=1)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.core})
    scene = load_scenario("peer-panda-sphere")
    built = problems(scene)
    for p, h in built.values():
        one_pass(scene, p, h, 200)
    times: dict[str, list[np.ndarray]] = {k: [] for k in built}
    for _ in range(args.rounds):
        for label, (p, h) in built.items():
            times[label].append(one_pass(scene, p, h, args.steps))
    med = {k: float(np.median(np.concatenate(v))) * 1e6 for k, v in times.items()}
    task_cost, row_cost = own_cost()
    print(f"peer-panda-sphere, one level, {args.rounds} x {args.steps} steps per problem; median step [us]")
    for label, value in med.items():
        print(f"  {label:14s} {value:6.2f}")
    print(f"own evaluation: task {task_cost:.2f} us, constraint {row_cost:.2f} us")
    print(f"overhead of a user task:       {med['+ task'] - med['built-in'] - task_cost:5.2f} us (target <= 2)")
    print(f"overhead of a user constraint: {med['+ constraint'] - med['built-in'] - row_cost:5.2f} us (target <= 2)")


if __name__ == "__main__":
    main()
