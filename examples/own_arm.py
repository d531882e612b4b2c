"""Your own arm: load a URDF, add an obstacle, track a path with the ``qp`` controller, print the metrics.

Run:  python examples/own_arm.py [--urdf ARM.urdf --package-dir DIR ... --srdf ARM.srdf --frame TOOL]

Without arguments "your" arm is example-robot-data's Panda (pip install example-robot-data), its
fingers locked. The hand holds its orientation (pose task) along a horizontal circle of radius
0.10 m through its start position; a 0.06 m box stands across the path. Collision meshes become
convex hulls at load; the ``qp`` controller keeps every collision body (and, with an SRDF, every
non-adjacent pair of links) at least d_s = 0.02 m apart, with velocity dampers that act within
d_infl = 0.10 m, and tracks the path wherever the obstacle allows.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pinocchio as pin

from qpik import compute_metrics, make_controller, simulate
from qpik.collision import coal_distance_factory, load_arm
from qpik.geometry import Box
from qpik.paths import CirclePath
from qpik.scenarios.base import Scenario
from qpik.state import KinematicState


def run(urdf, package_dirs, srdf=None, frame="panda_hand", locked_joints=(), q0=None, steps=None) -> dict:
    """Build the scene around the arm's start pose, run ``qp`` and return the metrics (DESIGN §2 keys)."""
    # 1. the arm: collision meshes become convex hulls once, here
    robot = load_arm(urdf, package_dirs, locked_joints=locked_joints)
    q0 = pin.neutral(robot.model) if q0 is None else np.asarray(q0, dtype=float)
    start = KinematicState(robot, q0).frame_position(robot.frame_id(frame))

    # 2. the path: a horizontal circle (r = 0.10 m, 4 s at dt = 0.01 s) through the start
    center = start + np.array([0.10, 0.0, 0.0])
    path = CirclePath(center=center, radius=0.10, start_angle=np.pi, arc=2 * np.pi, samples=400, dt=0.01)

    # 3. an obstacle across the path (also: Sphere, Capsule, Cylinder, HalfSpace; give it a velocity to move it)
    box = Box("box", center=center + np.array([0.10, 0.0, -0.04]), size=(0.06, 0.06, 0.06))

    scenario = Scenario(
        name="my-arm",
        description="my arm around a box",
        robot=robot,
        q0=q0,
        end_effector=frame,
        task_type="pose",  # or "position"
        path=path,
        obstacles=(box,),
        links=tuple(robot.chain_segments(frame)),
        control_points=(),
        tolerance=0.12,  # the path enters the box: the hand must leave it
        distance_model=coal_distance_factory(self_collision=srdf is not None, srdf=srdf),
    )

    # 4. track the path with qp: d_s safety distance [m], d_infl influence distance [m], xi [m per sample]
    controller = make_controller("qp", scenario, {"d_s": 0.02, "d_infl": 0.10, "xi": 0.04})
    return compute_metrics(simulate(controller, steps=steps)).to_dict()


def panda_files():
    """example-robot-data's Panda: URDF, package folders, SRDF, the fingers to lock, a start posture."""
    from qpik.scenarios.arms import PANDA_FINGERS, PANDA_Q0, example_robot_data_dir, example_robot_package_dirs

    robots = example_robot_data_dir()
    return {
        "urdf": robots / "panda_description" / "urdf" / "panda.urdf",
        "package_dirs": example_robot_package_dirs(),
        "srdf": robots / "panda_description" / "srdf" / "panda.srdf",
        "locked_joints": PANDA_FINGERS,
        "q0": PANDA_Q0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--urdf", help="your URDF (default: example-robot-data's Panda)")
    parser.add_argument("--package-dir", action="append", default=[], help="folder of package:// URIs (repeat)")
    parser.add_argument("--srdf", help="SRDF whose disabled pairs are left out of self-collision")
    parser.add_argument("--frame", default="panda_hand", help="the tracked frame")
    parser.add_argument("--steps", type=int, help="run only the first N samples")
    args = parser.parse_args()
    own = {"urdf": args.urdf, "package_dirs": args.package_dir, "srdf": args.srdf}
    files = own if args.urdf else panda_files()
    m = run(frame=args.frame, steps=args.steps, **files)
    keys = ("success", "completed_steps", "tracking_error_max", "min_clearance_links", "step_time_median_us")
    print(json.dumps({k: m[k] for k in keys}, indent=2))


if __name__ == "__main__":
    main()
