"""Built-in 3D scenes on example-robot-data's Panda and UR5, with coal distances on convex hulls.

example-robot-data ships its robots under the cmeel prefix (``cmeel.prefix/share/example-robot-data/
robots/<name>_description``) and has no Python module: :func:`example_robot_data_dir` finds the folder
from the installed ``cmeel`` package. Mesh URIs read ``package://example-robot-data/robots/...``, so
the package folder is ``share/``.

Scenes:

- ``panda-sphere``: the Panda (fingers locked, 7 DoF) holds the hand's orientation and tracks a
  horizontal circle of radius 0.10 m through its start position; a sphere of radius 0.05 m sits across
  the path (the path enters it by 0.018 m), so the hand must go round it and leaves the path by up to
  0.105 m: the tolerance is 0.12 m. The damper's influence distance is d_infl = 0.10 m (ξ = 0.04 m per
  sample), so that the path has a part farther than d_infl from the sphere, where tracking is exact.
  Self-collision pairs from the SRDF are on.
- ``ur5-box``: the UR5 (6 DoF) moves tool0 (position task, 3 redundant DoF) along a horizontal arc
  about its base; a 0.10 m box hangs 0.10 m above the path at 65 deg, where the wrist would sweep
  through it (the baseline goes 0.09 m deep), so the wrist must reach around it.
- ``peer-panda`` / ``peer-panda-sphere``: the peers' benchmark scenario (DESIGN §4): q0 =
  [0, −0.785, 0, −2.356, 0, 1.571, 0.785], dt = 0.01 s, pose task on ``panda_hand`` tracking a
  horizontal circle (centre (0.45, 0, 0.40) m, radius 0.10 m, period 4 s, start at angle 0, orientation
  held); the sphere variant adds a sphere of radius 0.05 m at (0.45, 0.10, 0.40) and the 15 link pairs
  (the collision bodies of panda_link2..panda_link7, panda_hand and the 8 finger boxes; panda_link0 is
  fixed and panda_link1 only turns about its own vertical axis), with safety distance d_s = 0.02 m in
  the controller defaults; both hold the posture q0 (weight 1e-3, gain 1) and the joint position and
  velocity limits. The hand starts 0.31 m from the first reference, so the first samples are
  a transient.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np

from qpik.collision import coal_distance_factory, load_arm
from qpik.exceptions import RobotLoadError
from qpik.geometry import Box, Sphere
from qpik.paths import CirclePath
from qpik.robot import BodyPoint, Robot
from qpik.scenarios.base import Scenario

PANDA_Q0 = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
#: the 15 collision bodies of the peer benchmark's link pairs
PEER_BODIES = (
    "panda_link2",
    "panda_link3",
    "panda_link4",
    "panda_link5",
    "panda_link6",
    "panda_link7",
    "panda_hand",
    "panda_leftfinger",
    "panda_rightfinger",
)
UR5_Q0 = (0.0, -1.2, 1.6, -1.97, -1.57, 0.0)
#: the peer benchmark's posture task: weight w_p [m²/rad²] and gain (the whole q0 ⊖ q per sample)
PEER_POSTURE = {"posture": 1e-3, "posture_gain": 1.0}
#: GPM's potential at the scale of these arms: η [m²·rad] per sample, ρ0 [m] (the paper's η = 0.2, ρ0 = 1.5 m
#: are for its 2 m links): the best of experiments/panda_gpm_study.py on 20 Panda problems apart from the
#: campaign's (every η from 1e-7 to 1e-2 with ρ0 from 0.05 to 0.3 m tied within 0.1 mm but η = 1e-2, ρ0 ≥ 0.1 m);
#: the scenes' d_s then switches on the methods' safety filter
PAPER_METHODS_3D = {"eta": 1e-5, "rho0": 0.05}


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of example-robot-data (``.../cmeel.prefix/share/example-robot-data/robots``).

    Raises:
        RobotLoadError: example-robot-data is not installed (``pip install example-robot-data``).
    """
    candidates = []
    try:
        import cmeel

        candidates.append(Path(cmeel.__file__).resolve().parent.parent)
    except ImportError:
        pass
    candidates.extend(Path(p) for p in sys.path if p)
    for base in candidates:
        robots = base / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if robots.is_dir():
            return robots
    raise RobotLoadError("example-robot-data is not installed: pip install example-robot-data")


def example_robot_package_dirs() -> list[str]:
    """Package folders for example-robot-data's ``package://`` URIs: ``share/``, the robots folder and its parent."""
    robots = example_robot_data_dir()
    return [str(robots.parent.parent), str(robots), str(robots.parent)]


def resolve_example_robot(path: str) -> Path:
    """A file of example-robot-data from ``package://example-robot-data/robots/...`` or a path inside ``robots/``."""
    prefix = "package://example-robot-data/robots/"
    rel = path[len(prefix) :] if path.startswith(prefix) else path
    return example_robot_data_dir() / rel


@functools.cache
def panda() -> Robot:
    """example-robot-data's Panda with its fingers locked (7 DoF), collision meshes as convex hulls."""
    robots = example_robot_data_dir()
    return load_arm(
        robots / "panda_description" / "urdf" / "panda.urdf", example_robot_package_dirs(), locked_joints=PANDA_FINGERS
    )


@functools.cache
def ur5() -> Robot:
    """example-robot-data's UR5 (6 DoF), collision meshes as convex hulls."""
    robots = example_robot_data_dir()
    return load_arm(robots / "ur_description" / "urdf" / "ur5_robot.urdf", example_robot_package_dirs())


def panda_srdf() -> Path:
    """The Panda's SRDF (disabled collision pairs)."""
    return example_robot_data_dir() / "panda_description" / "srdf" / "panda.srdf"


def ur5_srdf() -> Path:
    """The UR5's SRDF (disabled collision pairs)."""
    return example_robot_data_dir() / "ur_description" / "srdf" / "ur5.srdf"


def _panda_control_points(robot: Robot) -> tuple[BodyPoint, ...]:
    return (robot.body_point("panda_link4"), robot.body_point("panda_link6"), robot.body_point("panda_hand"))


def panda_sphere() -> Scenario:
    """The Panda tracks a horizontal circle (r = 0.10 m, 4 s) through its start; a sphere lies across the path."""
    robot = panda()
    start = np.array([0.30702, 0.0, 0.59027])  # panda_hand at PANDA_Q0
    center = start + np.array([0.10, 0.0, 0.0])
    path = CirclePath(center=center, radius=0.10, start_angle=np.pi, arc=2 * np.pi, samples=400, dt=0.01)
    sphere = Sphere("sphere", center=center + np.array([0.09, 0.0, -0.03]), radius=0.05)
    return Scenario(
        name="panda-sphere",
        description="Panda (fingers locked, 7 DoF), pose task on panda_hand along a horizontal circle "
        "(r = 0.10 m, 4 s) through its start; a 0.05 m sphere lies across the path; self-collision on (SRDF).",
        robot=robot,
        q0=np.array(PANDA_Q0),
        end_effector="panda_hand",
        task_type="pose",
        path=path,
        obstacles=(sphere,),
        links=tuple(robot.chain_segments("panda_hand")),
        control_points=_panda_control_points(robot),
        tolerance=0.12,
        controller={"type": "qp", "d_s": 0.02, "d_infl": 0.10, "xi": 0.04, **PAPER_METHODS_3D},
        distance_model=coal_distance_factory(self_collision=True, srdf=panda_srdf()),
    )


def ur5_box() -> Scenario:
    """The UR5 moves tool0 along a horizontal arc about its base; a box hangs where the wrist sweeps."""
    robot = ur5()
    path = CirclePath(
        center=np.array([0.0, 0.0, 0.25]),
        radius=float(np.hypot(0.61, 0.109)),
        start_angle=float(np.arctan2(0.109, 0.61)),
        arc=np.radians(80.0),
        samples=300,
        dt=0.01,
    )
    box = Box("box", center=np.array([0.262, 0.562, 0.35]), size=np.array([0.10, 0.10, 0.10]))
    return Scenario(
        name="ur5-box",
        description="UR5 (6 DoF), position task on tool0 along an 80 deg horizontal arc about the base; "
        "a 0.10 m box hangs above the path where the wrist sweeps; self-collision on (SRDF).",
        robot=robot,
        q0=np.array(UR5_Q0),
        end_effector="tool0",
        task_type="position",
        path=path,
        obstacles=(box,),
        links=tuple(robot.chain_segments("tool0")),
        control_points=(robot.body_point("forearm_link"), robot.body_point("wrist_1_link"), robot.body_point("tool0")),
        tolerance=0.05,
        controller={"type": "qp", "d_s": 0.02, **PAPER_METHODS_3D},
        distance_model=coal_distance_factory(self_collision=True, srdf=ur5_srdf()),
    )


def _peer_scene(name: str, with_sphere: bool) -> Scenario:
    robot = panda()
    path = CirclePath(
        center=np.array([0.45, 0.0, 0.40]), radius=0.10, start_angle=0.0, arc=2 * np.pi, samples=400, dt=0.01
    )
    obstacles = (Sphere("sphere", center=np.array([0.45, 0.10, 0.40]), radius=0.05),) if with_sphere else ()
    return Scenario(
        name=name,
        description="The peers' benchmark: Panda (fingers locked), q0 = [0, -0.785, 0, -2.356, 0, 1.571, 0.785], "
        "dt = 0.01 s, pose task on panda_hand along a horizontal circle (centre (0.45, 0, 0.40) m, r = 0.10 m, "
        "period 4 s, orientation held)"
        + ("; a 0.05 m sphere at (0.45, 0.10, 0.40), 15 link pairs, d_s = 0.02 m." if with_sphere else "."),
        robot=robot,
        q0=np.array(PANDA_Q0),
        end_effector="panda_hand",
        task_type="pose",
        path=path,
        obstacles=obstacles,
        links=tuple(robot.chain_segments("panda_hand")),
        control_points=_panda_control_points(robot),
        tolerance=0.35,
        controller={"type": "qp", **PEER_POSTURE, **({"d_s": 0.02} if with_sphere else {}), **PAPER_METHODS_3D},
        distance_model=coal_distance_factory(bodies=PEER_BODIES),
    )


def peer_panda() -> Scenario:
    """The peers' Panda benchmark without obstacle."""
    return _peer_scene("peer-panda", False)


def peer_panda_sphere() -> Scenario:
    """The peers' Panda benchmark with the sphere and 15 link pairs (d_s = 0.02 m)."""
    return _peer_scene("peer-panda-sphere", True)
