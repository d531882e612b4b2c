"""What a user's own task or constraint costs per step beyond its own evaluation (pinned, interleaved).

On the peers' Panda scene with its sphere (pose task, posture, the dampers of 15 pairs, limits; one level),
four problems are solved at the same states, one after the other in a rotating order at every step: the
built-in terms alone; with a user Task whose error and Jacobian return precomputed arrays (its own
evaluation ≈ two Python calls); with a user Constraint returning a precomputed Inequality of one inactive
row (stacked under the dampers' rows, one more row for the solver); and with both. The four share the
built-in terms' objects (one damper, one set of limits), so that they do the same built-in work; the states
are those of the built-in problem's own run along the path. The overhead of a term is the median over the
steps of (solve with it − solve without it), minus the time of its own methods measured alone.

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
    """The four problems (module doc), sharing the built-in terms' objects."""
    robot = scene.robot
    bodies = scene.link_distances().body_names
    hand = FrameTask(robot, scene.end_effector, rows="pose")
    tasks = [hand, PostureTask(robot, scene.q0, weight=1e-3, gain=1.0)]
    damper = VelocityDamper(robot, list(scene.obstacles), d_s=0.02, d_infl=0.3, xi=0.25, bodies=bodies)
    constraints = [damper, JointPositionLimits(robot), VelocityLimits(robot)]
    out = {}
    for label, extra_task, extra_row in (("built-in", False, False), ("+ task", True, False),
                                         ("+ constraint", False, True), ("+ both", True, True)):  # fmt: skip
        level = Level(tasks=tasks + ([ConstantTask(robot.nv)] if extra_task else []),
                      constraints=constraints + ([ConstantConstraint(robot.nv)] if extra_row else []))  # fmt: skip
        out[label] = (Problem(robot, [level]), hand)
    return out


def one_pass(scene, built: dict[str, tuple[Problem, FrameTask]], steps: int) -> dict[str, np.ndarray]:
    """Per problem, the time of each step's solve [s], all four at the built-in run's states."""
    state = KinematicState(scene.robot, scene.q0)
    labels = list(built)
    for problem, _ in built.values():
        problem.reset()
    hand = built["built-in"][1]
    R0 = np.array(state.frame_placement(hand.frame_id).rotation)
    times = {label: np.empty(steps) for label in labels}
    for k in range(steps):
        ref = scene.path.reference(k % scene.samples + 1)
        hand.set_target(position=ref.position, rotation=ref.rotation @ R0)
        dq = None
        for label in labels[k % 4 :] + labels[: k % 4]:
            t0 = time.perf_counter()
            result = built[label][0].solve(state, scene.dt)
            times[label][k] = time.perf_counter() - t0
            if label == "built-in":
                dq = result.dq
        state.update(pin.integrate(scene.robot.model, state.q, dq))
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
    one_pass(scene, built, 200)
    passes = [one_pass(scene, built, args.steps) for _ in range(args.rounds)]
    times = {label: np.concatenate([p[label] for p in passes]) * 1e6 for label in built}
    task_cost, row_cost = own_cost()
    print(f"peer-panda-sphere, one level, {args.rounds} x {args.steps} steps at the same states; median solve [us]")
    for label, value in times.items():
        print(f"  {label:14s} {float(np.median(value)):6.2f}")
    print(f"own evaluation: task {task_cost:.2f} us, constraint {row_cost:.2f} us")
    for label, own, what in (("+ task", task_cost, "task"), ("+ constraint", row_cost, "constraint")):
        extra = times[label] - times["built-in"]
        rounds = [float(np.median((p[label] - p["built-in"]) * 1e6)) - own for p in passes]
        print(
            f"overhead of a user {what + ':':12s} {float(np.median(extra)) - own:5.2f} us (target <= 2; per round: "
            + ", ".join(f"{r:.2f}" for r in rounds)
            + ")"
        )


if __name__ == "__main__":
    main()
