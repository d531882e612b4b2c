"""Real robots with a moving base, loaded once per test process (example-robot-data's Talos, TIAGo, Panda)."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin

from qpik.robot import Robot
from qpik.scenarios.arms import PANDA_FINGERS, example_robot_data_dir

TALOS_URDF = "talos_data/robots/talos_reduced.urdf"


@functools.cache
def talos() -> Robot:
    """Talos (reduced) on a free-flyer root: nq = 39, nv = 38 (6 for the base, 32 joints)."""
    return Robot.from_urdf(example_robot_data_dir() / TALOS_URDF, root_joint="floating")


@functools.cache
def tiago() -> Robot:
    """TIAGo on a planar root (its mobile base), with its two continuous wheel joints."""
    return Robot.from_urdf(example_robot_data_dir() / "tiago_description/robots/tiago.urdf", root_joint="planar")


@functools.cache
def panda() -> Robot:
    """The Panda, fingers locked, without collision geometry (7 DoF)."""
    return Robot.from_urdf(example_robot_data_dir() / "panda_description/urdf/panda.urdf", locked_joints=PANDA_FINGERS)


def random_configuration(robot: Robot, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
    """A random q drawn from ``rng``: limited joints inside their limits (shrunk by ``margin`` of their range), the
    others (a base, continuous joints) within ±1 m and ±1 rad of the neutral configuration."""
    model = robot.model
    v = np.zeros(model.nv)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        rows = slice(jm.idx_v, jm.idx_v + jm.nv)
        lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
        if jm.nq == jm.nv and np.isfinite(lo) and np.isfinite(hi) and abs(lo) < 1e10 and abs(hi) < 1e10 and lo < hi:
            v[rows] = rng.uniform(lo + margin * (hi - lo), hi - margin * (hi - lo), jm.nv)
        else:
            v[rows] = rng.uniform(-1.0, 1.0, jm.nv)
    return pin.integrate(model, pin.neutral(model), v)
