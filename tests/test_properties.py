"""Properties over random scenes and configurations: no controller ever returns a NaN or infinite Δq.

Every controller is stepped from random configurations of the paper's arm, among random circles (some
touching or containing links), towards random references; the step must be finite whatever its status,
and a status other than "ok" must come with a message. The swept check of the metrics finds every circle of a
random set that passes through a link between two clear samples.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpik.geometry import Circle
from qpik.paths import Reference
from qpik.presets import STATUSES, make_controller
from qpik.scenarios import load_scenario
from qpik.state import KinematicState

PAPER = load_scenario("paper")
CONTROLLERS = {
    "pinv": {},
    "gpm": {},
    "ejm": {"max_iter": 50},  # the cap keeps the property test fast; capped steps must be finite too
    "ejm-newton": {},
    "qp": {},
    "hqp": {},
}

angles = st.floats(-np.pi, np.pi, allow_nan=False)
coords = st.floats(-4.0, 8.0, allow_nan=False)


@st.composite
def scenes(draw):
    q = np.array([draw(angles) for _ in range(4)])
    circles = tuple(
        Circle(f"c{i}", center=(draw(coords), draw(coords)), radius=draw(st.floats(0.05, 1.5)))
        for i in range(draw(st.integers(1, 3)))
    )
    target = np.array([draw(coords), draw(coords), 0.0])
    return q, circles, target


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(), st.sampled_from(sorted(CONTROLLERS)))
def test_no_controller_returns_a_non_finite_step(scene, name):
    q, circles, target = scene
    scenario = dataclasses.replace(PAPER, obstacles=circles)
    controller = make_controller(name, scenario, CONTROLLERS[name])
    state = KinematicState(scenario.robot, q)
    controller.reset(state)
    result = controller.step(state, Reference(k=1, t=0.01, position=target, angle=0.0))
    assert result.dq.shape == (4,)
    assert np.all(np.isfinite(result.dq)), (name, result.status, result.message)
    assert result.status in STATUSES
    if result.status != "ok":
        assert result.message or result.conflicts, (name, result.status)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(angles, min_size=4, max_size=4), st.sampled_from(["pinv", "gpm", "qp", "hqp"]))
def test_fixed_point_when_the_task_is_met(q, name):
    """At a reference equal to the current end-effector position, far from obstacles, the step does not move
    the end-effector (J Δq = 0): pinv does not move at all; gpm and hqp may move in the null space (GPM's
    potential is zero here, HQP's lowest level pulls towards its posture), and qp likewise with its
    posture term."""
    far = dataclasses.replace(PAPER, obstacles=(Circle("far", center=(50.0, 50.0), radius=1.0),))
    controller = make_controller(name, far)
    state = KinematicState(far.robot, np.array(q))
    position = state.frame_position(far.robot.frame_id("M_E"))
    result = controller.step(state, Reference(k=1, t=0.01, position=position, angle=0.0))
    J = far.task().jacobian(state)
    if np.linalg.svd(J, compute_uv=False)[-1] < 1e-3:
        return  # near a kinematic singularity the fixed point is not isolated
    np.testing.assert_allclose(J @ result.dq, 0.0, atol=1e-6)
    if name == "pinv":
        np.testing.assert_allclose(result.dq, 0.0, atol=1e-12)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(), st.sampled_from(["pinv", "gpm", "ejm", "ejm-newton"]))
def test_the_paper_methods_keep_their_step_within_the_velocity_limits(scene, name):
    """With limit_step (the default of the methods), a step of pinv, gpm or ejm never leaves |Δq| ≤ q̇_max dt:
    a larger one is "limited" (scaled onto the box), never "over_velocity"; without it the same step is kept
    and flagged, and the limited one is that step scaled down."""
    q, circles, target = scene
    scenario = dataclasses.replace(PAPER, obstacles=circles)
    params = CONTROLLERS[name]
    reference = Reference(k=1, t=0.01, position=target, angle=0.0)
    results = {}
    for limit in (True, False):
        controller = make_controller(name, scenario, {**params, "limit_step": limit})
        state = KinematicState(scenario.robot, q)
        controller.reset(state)
        results[limit] = controller.step(state, reference)
    limited, kept = results[True], results[False]
    bound = scenario.robot.v_max * scenario.dt
    ratio = float(np.max(np.abs(kept.dq) / bound))
    assert limited.status != "over_velocity"
    assert np.all(np.abs(limited.dq) <= bound * (1 + 1e-12)), (name, limited.status)
    if ratio > 1:  # whatever the status: the same step, scaled; an "ok" one is "limited" or "over_velocity"
        np.testing.assert_allclose(limited.dq, kept.dq / ratio, rtol=0, atol=1e-12 * np.abs(kept.dq).max())
        assert kept.status != "ok" and (kept.status == "over_velocity") == (limited.status == "limited")
    else:
        assert limited.status == kept.status != "over_velocity"
        np.testing.assert_array_equal(limited.dq, kept.dq)


@st.composite
def tunnelling(draw):
    """A random configuration and a circle that passes through a random point of a random link between two
    samples (its centre on the link half-way), clear of every link at both samples."""
    q = np.array([draw(angles) for _ in range(4)])
    link = draw(st.integers(0, len(PAPER.links) - 1))
    s = draw(st.floats(0.05, 0.95))
    heading = draw(st.floats(0.0, 2 * np.pi))
    travel = draw(st.floats(2.0, 40.0))  # [m] between the two samples
    radius = draw(st.floats(0.02, 0.5))
    return q, link, s, heading, travel, radius


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(tunnelling())
def test_the_swept_check_finds_every_tunnelling_obstacle(scene):
    """The sampled clearances miss the pass (both samples are clear); the swept check finds it, at least as
    deep as the circle's radius less half the resolution, and never reports less than the true clearance."""
    from hypothesis import assume

    from qpik.distances import DistanceModel
    from qpik.simulation import SWEPT_RESOLUTION, motion_factors, swept_clearances

    q, link, s, heading, travel, radius = scene
    state = KinematicState(PAPER.robot, q)
    seg = PAPER.links[link]
    placement = state.joint_placement(seg.joint)
    point = placement.act(seg.a + s * (seg.b - seg.a))[:2]
    u = np.array([np.cos(heading), np.sin(heading)])
    velocity = u * travel / PAPER.dt
    start = Circle("fast", center=tuple(point - 0.5 * travel * u), radius=radius, velocity=tuple(velocity))
    model = DistanceModel(PAPER.links, (start,))

    def measure(q_, obstacles):
        model.set_obstacles(obstacles)
        state.update(q_)
        return model.evaluate(state, with_rows=False).per_body_min(len(model.body_names))

    c0 = measure(q, (start,))
    c1 = measure(q, (start.moved(velocity * PAPER.dt),))
    assume(c0.min() > 0 and c1.min() > 0)
    extents = {g.joint: max(np.linalg.norm(g.a), np.linalg.norm(g.b)) for g in model.segments}
    factors = motion_factors(PAPER.robot.model, extents, q[None, :])
    swept = swept_clearances(measure, PAPER.robot.model, q, q, (start,), PAPER.dt, c0, c1, factors)
    assert swept.min() < -radius + SWEPT_RESOLUTION / 2 + 1e-9, (swept.min(), radius)
    assert swept.min() >= -radius - 1e-9  # a sub-sample is a real measurement: never deeper than the truth
