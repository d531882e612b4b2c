"""The paper's scene (Secară), as reconstructed in docs/theory.md, and its two negative controls.

Given by the paper: a planar arm with n = 4 revolute joints, θ0 = [30°, 30°, 60°, 30°],
l0 = l1 = l2 = l3 = l4 = 2, l5 = 1, a restriction circle of radius r = 1 and an end-effector
reference on the concentric circle of radius R = 2 (eq. 4.2), α0 = 0.

Reconstructed (G1, "arch"; not in the paper, whose Fig. 4.1 is lost): a fixed pedestal l0 along +y
puts J1 at (0, 2); angles are relative and clockwise-positive from +y (URDF axes −z); the circle's
centre is C = (2√3, 2), so that M_E(θ0) = C + (R, 0) exactly; only M_E is tracked (m = 2); the
motion is counter-clockwise with Δα = 1° over 360 samples; the sample time dt = 0.01 s is ours.

Negative controls: ``paper-g2`` (the textbook convention, J1 at the origin, angles CCW from +x, with
C = M_E(θ0) − (R, 0) = (−2, 2 + 2√3): 360° is out of reach) and ``paper-g3`` (G1 with a planar pose
task, M_E and the tool's orientation, m = 3; the orientation reference turns with α).
"""

from __future__ import annotations

import numpy as np

from qpik.geometry import Circle
from qpik.paths import CirclePath
from qpik.robot import Robot, builtin_urdf
from qpik.scenarios.base import Scenario

THETA0_DEG = (30.0, 30.0, 60.0, 30.0)
R_PATH = 2.0
R_CIRCLE = 1.0
CENTER_G1 = (2.0 * np.sqrt(3.0), 2.0)
CENTER_G2 = (-2.0, 2.0 + 2.0 * np.sqrt(3.0))
DT = 0.01
SAMPLES = 360


def _planar_scene(
    name: str, urdf: str, center: tuple[float, float], task_type: str, description: str, rotates: bool = False
) -> Scenario:
    robot = Robot.from_urdf(builtin_urdf(urdf))
    path = CirclePath(
        center=np.array([center[0], center[1], 0.0]),
        radius=R_PATH,
        normal=np.array([0.0, 0.0, 1.0]),
        start_angle=0.0,
        arc=2 * np.pi,
        samples=SAMPLES,
        dt=DT,
        rotates=rotates,
    )
    return Scenario(
        name=name,
        description=description,
        robot=robot,
        q0=np.radians(THETA0_DEG),
        end_effector="M_E",
        task_type=task_type,
        path=path,
        obstacles=(Circle("circle0", center=np.array(center), radius=R_CIRCLE),),
        links=tuple(robot.chain_segments("M_E")),
        control_points=(robot.body_point("J3"), robot.body_point("J4")),
        tolerance=5e-3,
        # the paper's methods as the paper has them: no velocity bound on their steps (flagged when exceeded)
        controller={"limit_step": False},
    )


def paper() -> Scenario:
    """G1: the paper's arm tracking the circle of radius R = 2 around the restriction circle r = 1."""
    return _planar_scene(
        "paper",
        "planar4.urdf",
        CENTER_G1,
        "position2d",
        "Secara's planar 4-joint arm, G1 reconstruction: pedestal to J1 = (0, 2), clockwise-positive "
        "angles from +y, C = (2*sqrt(3), 2), r = 1, R = 2, theta0 = [30, 30, 60, 30] deg, CCW, 1 deg x 360.",
    )


def paper_g2() -> Scenario:
    """G2 (negative control): textbook angle convention; a full turn is out of reach (≈101° CCW)."""
    return _planar_scene(
        "paper-g2",
        "planar4_textbook.urdf",
        CENTER_G2,
        "position2d",
        "Negative control G2: J1 at the origin, CCW angles from +x, C = (-2, 2 + 2*sqrt(3)); "
        "a rope-length bound allows at most about 101 deg CCW.",
    )


def paper_g3() -> Scenario:
    """G3 (negative control): G1 with a planar pose task (M_E and the tool's angle, m = 3)."""
    return _planar_scene(
        "paper-g3",
        "planar4.urdf",
        CENTER_G1,
        "pose2d",
        "Negative control G3: G1 with a pose task (M_E position and tool angle, which turns with alpha); "
        "at most about 308 deg is reachable.",
        rotates=True,
    )
