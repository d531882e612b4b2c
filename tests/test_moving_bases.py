"""Robots on a floating or planar root (Talos, TIAGo): loading, limits on the joints that have them, postures
that leave the base alone, the compiled box equal to the generic one."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from models import panda, random_configuration, talos, tiago

from qpik import KinematicState, Level, Problem, Robot
from qpik.constraints import JointPositionLimits, VelocityLimits
from qpik.exceptions import InputError, UnknownNameError
from qpik.problem.terms import LevelTerms
from qpik.scenarios.arms import example_robot_data_dir
from qpik.tasks import FrameTask, PostureTask

ROBOTS = {"talos": (talos, "arm_left_7_link"), "tiago": (tiago, "arm_tool_link")}


def test_a_root_joint_is_loaded_as_asked():
    assert (talos().nq, talos().nv) == (39, 38)
    assert talos().base_velocity_indices.tolist() == [0, 1, 2, 3, 4, 5]
    assert (tiago().nq, tiago().nv) == (54, 51)  # the planar root (x, y, cos, sin) and two continuous wheels
    assert tiago().base_velocity_indices.tolist() == [0, 1, 2]
    assert panda().base_velocity_indices.size == 0
    with pytest.raises(UnknownNameError, match=r"unknown root joint 'flying'.*floating"):
        Robot.from_urdf(example_robot_data_dir() / "tiago_description/robots/tiago.urdf", root_joint="flying")


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("levels", [1, 2])
def test_limits_hold_on_the_joints_that_have_them_over_random_steps(name, levels):
    """2000 steps of a hand chasing random targets (one level, or a cascade), from random configurations: every
    limited joint stays inside its position limits and its velocity limit; the base and the continuous wheels,
    which have none, move freely (and a planar base's given limits hold)."""
    make, frame = ROBOTS[name]
    robot = make()
    rng = np.random.default_rng(7)
    hand = FrameTask(robot, frame, rows="position")
    base_limit = {"root_joint": [0.5, 0.5, 1.0]} if name == "tiago" else None
    vl = VelocityLimits(robot, limits=base_limit)
    jl = JointPositionLimits(robot)
    posture = PostureTask(robot, weight=1e-3)
    if levels == 1:
        problem = Problem(robot, [Level(tasks=[hand, posture], constraints=[jl, vl])])
    else:
        problem = Problem(robot, [Level(constraints=[jl, vl]), Level(tasks=[hand]), Level(tasks=[posture])])
    dt = 0.01
    v_max = vl.v_max
    assert np.isinf(v_max[robot.base_velocity_indices]).all() == (name == "talos")
    lo, hi = robot.q_min, robot.q_max
    limited = np.array([i for _, i, _, _ in robot._limited_entries])
    moved_base = 0.0
    state = KinematicState(robot, random_configuration(robot, rng))
    for k in range(2000):
        if k % 50 == 0:
            state.update(random_configuration(robot, rng))
            hand.set_target(position=state.frame_position(robot.frame_id(frame)) + rng.uniform(-0.3, 0.3, 3))
        result = problem.solve(state, dt)
        assert result.status in ("ok", "relaxed"), result.message
        dq = result.dq
        finite = np.isfinite(v_max)
        excess = np.abs(dq[finite]) - v_max[finite] * dt
        assert excess.max() <= 1e-9, (k, excess.max(), result.status, result.message)
        moved_base = max(moved_base, float(np.abs(dq[robot.base_velocity_indices]).max()))
        q = pin.integrate(robot.model, state.q, dq)
        assert np.all(q[limited] >= lo[limited] - 1e-9) and np.all(q[limited] <= hi[limited] + 1e-9)
        state.update(q)
    assert moved_base > 1e-3  # the base did move: nothing froze it


def test_velocity_limits_by_joint_name_are_checked():
    robot = tiago()
    vl = VelocityLimits(robot, scale=0.5, limits={"root_joint": 0.4, "arm_1_joint": [1.0]})
    arm_1 = robot.model.joints[robot.joint_id("arm_1_joint")].idx_v
    assert vl.v_max[:3].tolist() == [0.2, 0.2, 0.2] and vl.v_max[arm_1] == 0.5
    with pytest.raises(UnknownNameError, match="unknown joint 'root'"):
        VelocityLimits(robot, limits={"root": 1.0})
    with pytest.raises(InputError, match="needs 1 or 3 values"):
        VelocityLimits(robot, limits={"root_joint": [1.0, 2.0]})
    with pytest.raises(InputError, match="must be positive"):
        VelocityLimits(robot, limits={"root_joint": [1.0, 0.0, 1.0]})
    with pytest.raises(InputError, match="positive number"):
        VelocityLimits(robot, limits={"root_joint": True})


@pytest.mark.parametrize("name", ROBOTS)
def test_the_compiled_box_equals_the_generic_intersection_with_a_root(name, monkeypatch):
    """The one-call box (compiled) and the generic intersection of the Bounds agree on a robot with nq ≠ nv."""
    robot = ROBOTS[name][0]()
    rng = np.random.default_rng(3)
    vl = VelocityLimits(robot, limits={"root_joint": 0.3})
    for constraints in ([vl], [JointPositionLimits(robot), vl]):
        state = KinematicState(robot, random_configuration(robot, rng))
        fast = LevelTerms(Level(constraints=constraints), 0, robot.nv, state, 0.01)
        lo, hi, out = (np.array(a) if not isinstance(a, bool) else a for a in fast.box(state, 0.01))
        monkeypatch.setattr(fast, "_box_source", None)
        glo, ghi, gout = fast.box(state, 0.01)
        np.testing.assert_array_equal(lo, glo)
        np.testing.assert_array_equal(hi, ghi)
        assert out == gout


@pytest.mark.parametrize("name", ROBOTS)
def test_the_posture_leaves_a_floating_or_planar_base_alone_by_default(name):
    robot = ROBOTS[name][0]()
    rng = np.random.default_rng(11)
    base = robot.base_velocity_indices
    q_ref, q = random_configuration(robot, rng), random_configuration(robot, rng)
    state = KinematicState(robot, q)
    posture = PostureTask(robot, q_ref)
    assert posture.dim == robot.nv - base.size
    full = pin.difference(robot.model, q, q_ref)
    np.testing.assert_allclose(posture.error(state), np.delete(full, base), atol=1e-12)
    J = posture.jacobian(state)
    assert J.shape == (posture.dim, robot.nv) and not J[:, base].any()
    dq = Problem(robot, [Level(tasks=[posture])]).solve(state, 0.01).dq
    assert not dq[base].any() and np.abs(dq).max() > 0.1  # the joints move, the base does not
    with_base = PostureTask(robot, q_ref, base=True)
    assert with_base.dim == robot.nv
    problem = Problem(robot, [Level(tasks=[with_base])])
    dq = problem.solve(state, 0.01).dq
    np.testing.assert_allclose(dq, full / (1 + problem.damping), atol=1e-9)  # H = (1 + λ) I: the base included
