"""Constraints: typed rows in Δq units, names, the vectorised distance path, dt scaling, FD gradients."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpik.constraints import Bounds, Inequality, JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.distances import DistanceModel
from qpik.exceptions import InputError
from qpik.geometry import Circle, Sphere
from qpik.scenarios import load_scenario
from qpik.state import KinematicState


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def _damper(sc, obstacles=None, d_s=0.05, d_infl=0.3, xi=0.25, fast=True):
    model = DistanceModel(sc.links, obstacles if obstacles is not None else sc.obstacles)
    damper = VelocityDamper(sc.robot, d_s=d_s, d_infl=d_infl, xi=xi, distances=model)
    if not fast:
        damper._fast = None  # the distance model's own evaluation (the reference of the vectorised path)
    return damper


def test_row_names(paper):
    state = KinematicState(paper.robot, paper.q0)
    ineq = _damper(paper).evaluate(state, paper.dt)
    assert isinstance(ineq, Inequality)
    assert ineq.names == tuple(f"damper:link{i}/circle0" for i in range(1, 5))
    jl = JointPositionLimits(paper.robot).evaluate(state, paper.dt)
    vl = VelocityLimits(paper.robot).evaluate(state, paper.dt)
    assert isinstance(jl, Bounds) and jl.names[1] == "joint_limit:J2"
    assert vl.names[1] == "velocity_limit:J2"


def test_vectorised_distances_match_the_distance_model(paper):
    obstacles = [Circle("c0", (3.4, 2.0), 1.0, velocity=(0.1, -0.2)), Sphere("s1", (1.0, 3.0, 0.5), 0.3)]
    fast, slow = _damper(paper, obstacles), _damper(paper, obstacles, fast=False)
    assert fast._fast is not None and slow._fast is None
    rng = np.random.default_rng(3)
    state = KinematicState(paper.robot, paper.q0)
    for _ in range(25):
        state.update(rng.uniform(-np.pi, np.pi, 4))
        for a, b in zip(fast.measure(state), slow.measure(state), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)
        ia, ib = fast.evaluate(state, 0.01), slow.evaluate(state, 0.01)
        np.testing.assert_allclose(ia.h, ib.h, rtol=0, atol=1e-12)
        assert ia.names == ib.names


def test_distance_rows_are_the_gradient(paper):
    damper = _damper(paper, [Circle("c", (2.5, 3.5), 0.4), Sphere("s", (1.0, 4.0, 0.2), 0.3)])
    rng = np.random.default_rng(5)
    state = KinematicState(paper.robot, paper.q0)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 4)
        state.update(q)
        _, rows, _, _ = damper.measure(state)
        eps = 1e-6
        for i in range(4):
            dq = np.zeros(4)
            dq[i] = eps
            state.update(pin.integrate(paper.robot.model, q, dq))
            dp = damper.measure(state)[0]
            state.update(pin.integrate(paper.robot.model, q, -dq))
            dm = damper.measure(state)[0]
            np.testing.assert_allclose((dp - dm) / (2 * eps), rows[:, i], atol=1e-5)
        state.update(q)


def test_inactive_pairs_have_infinite_h(paper):
    state = KinematicState(paper.robot, paper.q0)
    damper = _damper(paper)
    ineq = damper.evaluate(state, paper.dt)
    far = damper.last_d >= damper.d_infl
    assert far.any()
    assert np.all(np.isinf(ineq.h[far])) and np.all(np.isfinite(ineq.h[~far]))
    assert len(ineq.restricted()) == int((~far).sum())


def test_damper_is_in_displacement_units_and_does_not_scale_with_dt(paper):
    state = KinematicState(paper.robot, np.radians([40.0, 30.0, 60.0, 30.0]))
    damper = _damper(paper, d_infl=2.0, xi=1.0)
    h1 = damper.evaluate(state, 0.01).h
    h2 = damper.evaluate(state, 0.001).h
    np.testing.assert_array_equal(h1, h2)
    d = damper.last_d
    np.testing.assert_allclose(h1, 1.0 * (d - 0.05) / (2.0 - 0.05))


def test_moving_obstacle_feed_forward_scales_with_dt(paper):
    v = np.array([-0.5, 0.2])
    state = KinematicState(paper.robot, paper.q0)
    moving = _damper(paper, [Circle("circle0", paper.obstacles[0].center, 1.0, velocity=v)], d_infl=9.0, xi=8.0)
    still = _damper(paper, d_infl=9.0, xi=8.0)
    _, _, n, _ = moving.measure(state)
    approach = n[:, :2] @ v
    for dt in (0.01, 0.02, 0.005):
        dh = moving.evaluate(state, dt).h - still.evaluate(state, dt).h
        np.testing.assert_allclose(dh, -dt * approach, atol=1e-15)
    off = VelocityDamper(
        paper.robot,
        d_s=0.05,
        d_infl=9.0,
        xi=8.0,
        feed_forward=False,
        distances=DistanceModel(paper.links, moving.obstacles),
    )
    np.testing.assert_allclose(off.evaluate(state, 0.01).h, still.evaluate(state, 0.01).h)


def test_set_obstacles_moves_the_rows(paper):
    state = KinematicState(paper.robot, paper.q0)
    damper = _damper(paper, d_infl=2.0, xi=1.0)
    before = damper.evaluate(state, 0.01).h.copy()
    moved = [paper.obstacles[0].moved(np.array([0.3, 0.0, 0.0]))]
    damper.set_obstacles(moved)
    after = damper.evaluate(state, 0.01).h
    assert not np.allclose(before, after)
    reference = _damper(paper, moved, d_infl=2.0, xi=1.0).evaluate(state, 0.01).h
    np.testing.assert_allclose(after, reference)


def test_joint_limits_use_difference_and_ignore_dt(paper):
    q = np.radians([30.0, 30.0, 60.0, 30.0])
    state = KinematicState(paper.robot, q)
    jl = JointPositionLimits(paper.robot)
    a, b = jl.evaluate(state, 0.01), jl.evaluate(state, 1.0)
    np.testing.assert_array_equal(a.lower, b.lower)
    np.testing.assert_allclose(a.lower, paper.robot.q_min - q)
    np.testing.assert_allclose(a.upper, paper.robot.q_max - q)
    assert np.all(a.violation(np.zeros(4)) == 0)
    assert a.violation(a.upper + 0.1)[0] == pytest.approx(0.1)


def test_velocity_limits_scale_linearly_with_dt(paper):
    state = KinematicState(paper.robot, paper.q0)
    vl = VelocityLimits(paper.robot)
    b1, b2 = vl.evaluate(state, 0.01), vl.evaluate(state, 0.03)
    np.testing.assert_allclose(b2.upper, 3 * b1.upper)
    np.testing.assert_allclose(b1.upper, paper.robot.v_max * 0.01)
    np.testing.assert_allclose(b1.lower, -b1.upper)
    with pytest.raises(InputError):
        VelocityLimits(paper.robot, scale=0.0)


def test_bad_damper_parameters_are_rejected(paper):
    with pytest.raises(InputError, match="xi"):
        _damper(paper, d_s=0.1, d_infl=0.3, xi=0.5)
    with pytest.raises(InputError, match="d_infl"):
        _damper(paper, d_s=0.3, d_infl=0.1, xi=0.1)


def test_compiled_segment_distances_equal_numpy(paper):
    """The distance kernel (qpik/_distance_kernel.c) gives the numpy path's distances, normals and rows."""
    obstacles = [Circle("c0", (3.4, 2.0), 1.0, velocity=(0.1, -0.2)), Sphere("s1", (1.0, 3.0, 0.5), 0.3)]
    compiled, python = _damper(paper, obstacles), _damper(paper, obstacles)
    assert compiled._fast.native
    python._fast.native = False
    rng = np.random.default_rng(8)
    state = KinematicState(paper.robot, paper.q0)
    assert state.joint_frames is not None
    for _ in range(30):
        state.update(rng.uniform(-np.pi, np.pi, 4))
        for a, b in zip(compiled.measure(state)[:3], python.measure(state)[:3], strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_the_joint_frames_view_follows_every_update(paper):
    state = KinematicState(paper.robot, paper.q0)
    frames = state.joint_frames
    for q in (paper.q0 + 0.3, paper.q0 - 1.0):
        state.update(q)
        for j in range(paper.robot.model.njoints):
            M = state.data.oMi[j]
            np.testing.assert_array_equal(frames[j, 9:], M.translation)
            np.testing.assert_array_equal(frames[j, :9].reshape(3, 3, order="F"), M.rotation)
    np.testing.assert_array_equal(state.jacobian_columns.T, state.data.J)
