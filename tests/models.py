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
    """A random q inside the joint limits (shrunk by ``margin`` of their range), the base anywhere near the origin."""
    model = robot.model
    lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    finite = np.isfinite(lo) & np.isfinite(hi) & (np.abs(lo) < 1e10) & (np.abs(hi) < 1e10)
    lo, hi = np.where(finite, lo, -1.0), np.where(finite, hi, 1.0)
    lo, hi = lo + margin * (hi - lo), hi - margin * (hi - lo)
    return pin.randomConfiguration(model, lo, hi)
