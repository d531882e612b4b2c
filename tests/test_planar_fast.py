"""The planar fast path (qpik.planar) of gpm and qp gives the general path's Δq (to 1e-10)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import Circle, Sphere
from qpik.planar import NATIVE_KERNEL, PlanarGPM, PlanarQP
from qpik.presets import make_controller
from qpik.simulation import simulate
from qpik.state import KinematicState

TOL = 1e-10


def _planar(ctrl):
    """The planar evaluator a preset runs (qp, hqp: the problem's fused evaluator, laid out at q0; gpm: its own)."""
    if ctrl.name == "gpm":
        return ctrl.method._planar
    sc = ctrl.scenario
    ctrl.target.set(sc.path.reference(0))
    ctrl.method.prepare(KinematicState(sc.robot, sc.q0), sc.dt)
    return ctrl.method.fused


def _pair(name, scenario, params=None):
    params = dict(params or {})
    fast = make_controller(name, scenario, {**params, "kinematics": "auto"})
    general = make_controller(name, scenario, {**params, "kinematics": "pinocchio"})
    assert _planar(fast) is not None
    assert _planar(general) is None
    return fast, general


def _near_circle(scenario, q, rng, gap):
    """A circle whose surface is ``gap`` [m] from a random point of a random link at q."""
    state = KinematicState(scenario.robot, q)
    seg = scenario.links[rng.integers(len(scenario.links))]
    M = state.joint_placement(seg.joint)
    a, b = M.act(np.asarray(seg.a)), M.act(np.asarray(seg.b))
    p = a + rng.uniform(0.2, 0.8) * (b - a)
    u = (b - a)[:2] / np.linalg.norm((b - a)[:2])
    side = np.array([-u[1], u[0]]) * rng.choice([-1.0, 1.0])
    r = rng.uniform(0.3, 1.0)
    return Circle("near", center=p[:2] + side * (gap + r), radius=r)


def test_auto_selects_the_fast_path_and_pinocchio_forces_the_general_one(paper):
    for name in ("gpm", "qp", "hqp"):
        assert _planar(make_controller(name, paper)) is not None
        assert _planar(make_controller(name, paper, {"kinematics": "pinocchio"})) is None


def test_planar_is_refused_where_it_does_not_apply(paper):
    sphere = dataclasses.replace(paper, obstacles=(Sphere("s", center=(2.0, 3.0, 0.0), radius=0.5),))
    for name in ("gpm", "qp"):
        assert _planar(make_controller(name, sphere)) is None  # auto: general path
        with pytest.raises(InputError, match="kinematics='planar' does not apply"):
            make_controller(name, sphere, {"kinematics": "planar"})
    with pytest.raises(InputError, match="potential"):
        make_controller("qp", paper, {"kinematics": "planar", "potential": 1.0})
    with pytest.raises(UnknownNameError):
        make_controller("qp", paper, {"kinematics": "fast"})


@pytest.mark.parametrize("name", ["gpm", "qp"])
def test_random_configurations_active_and_inactive(paper, name):
    rng = np.random.default_rng(8)
    active = inactive = 0
    for i in range(40):
        q = paper.q0 + rng.uniform(-0.6, 0.6, paper.robot.nv)
        gap = rng.choice([0.08, 0.15, 0.6, 2.0])  # inside and outside d_infl = 0.3 (and ρ0 = 1.5 for gpm)
        circle = _near_circle(paper, q, rng, gap)
        scene = dataclasses.replace(paper, obstacles=(paper.obstacles[0], circle))
        params = {"posture": 1e-2} if name == "qp" and i % 2 else {}
        fast, general = _pair(name, scene, params)
        state = KinematicState(paper.robot, q)
        ref = paper.path.reference(int(rng.integers(1, paper.samples)))
        a, b = fast.step(state, ref), general.step(state, ref)
        assert a.status == b.status
        assert a.conflicts == b.conflicts
        # 1e-10 rad, relative to |Δq| where a close circle makes Khatib's force huge
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=TOL * max(1.0, np.abs(b.dq).max()))
        for key, value in b.info.items():
            assert abs(a.info[key] - value) <= 1e-9 * max(1.0, abs(value))
        if name == "qp":
            np.testing.assert_allclose(fast.damper.last_d, general.damper.last_d, rtol=0, atol=1e-12)
            n_active = int(np.sum(general.damper.last_d < general.params.d_infl))
        else:
            n_active = int(general.method.null_space_vector(state)[1] > 0)
        active += n_active > 0
        inactive += n_active == 0
    assert active >= 5 and inactive >= 5


def test_qp_terms_equal_the_general_terms(paper):
    rng = np.random.default_rng(3)
    fast, general = _pair("qp", paper, {"posture": 1e-2})
    for _ in range(20):
        q = paper.q0 + rng.uniform(-1.0, 1.0, paper.robot.nv)
        state = KinematicState(paper.robot, q)
        ref = paper.path.reference(int(rng.integers(1, paper.samples)))
        fast.target.set(ref)
        general.target.set(ref)
        t = fast.method.fused.evaluate(state, paper.dt)
        H, g, G, h, lo, hi, outside, d, d_min = t.H, t.g, t.G, t.h, t.lower, t.upper, t.outside, t.d, t.d_min
        J0, e0 = general.task.jacobian(state), general.task.error(state)
        np.testing.assert_allclose(t.J, J0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.e, e0, rtol=0, atol=1e-12)
        layout = general.method._layout
        H0, g0 = layout.objective(state)
        lo0, hi0, outside0 = layout.terms.box(state, paper.dt)
        ineq = general.damper.evaluate(state, paper.dt)
        np.testing.assert_allclose(H, H0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(g, g0, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(lo, lo0)
        np.testing.assert_array_equal(hi, hi0)
        assert outside == outside0
        np.testing.assert_array_equal(np.isinf(h), np.isinf(ineq.h))
        np.testing.assert_allclose(h[np.isfinite(h)], ineq.h[np.isfinite(ineq.h)], rtol=0, atol=1e-12)
        active = np.isfinite(ineq.h)  # inactive rows (h = +inf) are never read by a solver
        np.testing.assert_allclose(G[active], ineq.G[active], rtol=0, atol=1e-12)
        np.testing.assert_allclose(d, general.damper.last_d, rtol=0, atol=1e-12)
        assert d_min == pytest.approx(d.min(), abs=0)


@pytest.mark.parametrize(
    "name,params",
    [
        ("gpm", {}),
        ("gpm", {"damping": 0.05}),
        ("gpm", {"rate_form": True, "eta": 5.0}),
        ("qp", {}),
        ("qp", {"d_infl": 0.5, "xi": 0.2, "posture": 1e-3}),
        ("qp", {"solver": "proxqp"}),
    ],
)
def test_short_run_equals_the_general_path(paper, name, params):
    params = dict(params)
    solver = params.pop("solver", None)
    fast = make_controller(name, paper, {**params, "kinematics": "planar"}, solver=solver)
    general = make_controller(name, paper, {**params, "kinematics": "pinocchio"}, solver=solver)
    a, b = simulate(fast, paper, steps=80), simulate(general, paper, steps=80)
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=TOL)
    assert list(a.status) == list(b.status)
    for key in b.info:
        np.testing.assert_allclose(a.info[key], b.info[key], rtol=1e-9, atol=1e-12)


def test_qp_moving_circle_with_active_dampers(paper):
    """A circle that sweeps towards the arm: dampers (and the feed-forward) active part of the run."""
    state = KinematicState(paper.robot, paper.q0)
    M = state.joint_placement(paper.links[1].joint)
    mid = M.act(0.5 * (np.asarray(paper.links[1].a) + np.asarray(paper.links[1].b)))
    circle = Circle("mover", center=mid[:2] + np.array([1.0, 0.0]), radius=0.3, velocity=(-2.0, 0.0))
    scene = dataclasses.replace(paper, obstacles=(paper.obstacles[0], circle))
    fast, general = _pair("qp", scene)
    a, b = simulate(fast, scene, steps=60), simulate(general, scene, steps=60)
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=TOL)
    assert list(a.status) == list(b.status)
    assert a.clearance_links.min() < general.params.d_infl  # the dampers acted


def _gpm_pair(scenario, params=None):
    """GPM on the planar path and on the general one (``kinematics`` auto and pinocchio)."""
    params = dict(params or {})
    fast = make_controller("gpm", scenario, {**params, "kinematics": "auto"})
    general = make_controller("gpm", scenario, {**params, "kinematics": "pinocchio"})
    assert fast.method._planar is not None
    assert general.method._planar is None
    return fast, general


def test_gpm_moving_circle(paper):
    """The paper's circle drifting: the planar path follows the obstacle like the general one."""
    circle = dataclasses.replace(paper.obstacles[0], velocity=np.array([0.5, -0.3]))
    scene = dataclasses.replace(paper, obstacles=(circle,))
    fast, general = _gpm_pair(scene)
    a, b = simulate(fast, scene, steps=60), simulate(general, scene, steps=60)
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=TOL)
    np.testing.assert_allclose(a.info["U"], b.info["U"], rtol=1e-9, atol=0)


def test_qp_start_inside_the_safety_distance_reports_the_same_conflicts(paper):
    state = KinematicState(paper.robot, paper.q0)
    circle = _near_circle(paper, paper.q0, np.random.default_rng(1), 0.01)
    scene = dataclasses.replace(paper, obstacles=(circle,))
    fast, general = _pair("qp", scene)
    ref = paper.path.reference(1)
    a, b = fast.step(state, ref), general.step(state, ref)
    assert a.status == b.status == "relaxed"
    assert a.conflicts == b.conflicts and a.conflicts
    np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=TOL)


def test_lazy_state_gives_every_consumer_the_kinematics_of_the_last_update(paper):
    rng = np.random.default_rng(5)
    eager = KinematicState(paper.robot, paper.q0)
    lazy = KinematicState(paper.robot, paper.q0)
    lazy.lazy = True
    joints = tuple(int(s.joint) for s in paper.links)
    lazy.joint_transforms(joints)  # live references cached before the updates
    fid = paper.robot.frame_id(paper.end_effector)
    for _ in range(5):
        q = paper.q0 + rng.uniform(-1, 1, paper.robot.nv)
        eager.update(q)
        lazy.update(q)
        assert lazy._stale  # nothing computed yet
        np.testing.assert_array_equal(lazy.joint_transforms(joints), eager.joint_transforms(joints))
        np.testing.assert_array_equal(lazy.frame_position(fid), eager.frame_position(fid))
        np.testing.assert_array_equal(lazy.data.J, eager.data.J)
        np.testing.assert_array_equal(lazy.frame_jacobian(fid), eager.frame_jacobian(fid))
        np.testing.assert_array_equal(paper.link_distances().evaluate(lazy).d, paper.link_distances().evaluate(eager).d)


def test_planar_controllers_make_the_simulation_state_lazy(paper):
    seen = []
    simulate(make_controller("qp", paper), paper, steps=2, callback=lambda state, k, obs: seen.append(state.lazy))
    simulate(
        make_controller("qp", paper, {"kinematics": "pinocchio"}),
        paper,
        steps=2,
        callback=lambda state, k, obs: seen.append(state.lazy),
    )
    assert seen == [True, True, False, False]


def test_the_compiled_kernel_is_built():
    assert NATIVE_KERNEL, "qpik._planar_kernel is not built (no C compiler at install?): the slower Python path runs"


def _terms_pair(scene, params):
    """The compiled and the Python PlanarQP of the qp preset's terms on ``scene``."""
    ctrl = make_controller("qp", scene, params)
    tasks = ctrl.method.levels[0].tasks
    damper, jl, vl = ctrl.method.levels[0].constraints
    posture = tasks[1] if len(tasks) > 1 else None
    args = (scene.robot, ctrl.task, damper, jl, vl, ctrl.params.damping, posture, scene.dt)
    return PlanarQP(*args, native=True), PlanarQP(*args, native=False)


@pytest.mark.parametrize("params", [{}, {"posture": 1e-2, "damping": 1e-4}])
def test_compiled_qp_terms_equal_the_python_terms(paper, params):
    rng = np.random.default_rng(21)
    fields = ("H", "g", "G", "h", "lower", "upper", "d", "J", "e")
    for i in range(30):
        q = paper.q0 + rng.uniform(-1.2, 1.2, paper.robot.nv)
        near = _near_circle(paper, q, rng, rng.choice([0.05, 0.2, 1.0]))
        moving = dataclasses.replace(near, velocity=tuple(rng.uniform(-0.5, 0.5, 2)))
        scene = dataclasses.replace(paper, obstacles=(paper.obstacles[0], moving if i % 2 else near))
        native, python = _terms_pair(scene, params)
        ref = paper.path.reference(int(rng.integers(1, paper.samples)))
        a = native.evaluate(np.asarray(q), ref.position)
        b = python.evaluate(np.asarray(q), ref.position)
        for name in fields:
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12, err_msg=name)
        assert a.outside == b.outside
        assert a.d_min == pytest.approx(b.d_min, abs=1e-12)


def test_compiled_qp_terms_outside_the_joint_limits(paper):
    native, python = _terms_pair(paper, {})
    q = np.array(paper.robot.model.upperPositionLimit) + 0.1
    a, b = native.evaluate(q, paper.path.reference(1).position), python.evaluate(q, paper.path.reference(1).position)
    assert a.outside and b.outside
    np.testing.assert_array_equal(a.upper, b.upper)


def test_compiled_gpm_step_equals_the_python_step(paper):
    rng = np.random.default_rng(5)
    ctrl = make_controller("gpm", paper)
    for i in range(30):
        q = paper.q0 + rng.uniform(-1.2, 1.2, paper.robot.nv)
        circle = _near_circle(paper, q, rng, rng.choice([-0.01, 0.05, 0.5, 3.0]))  # inside, near, far, beyond ρ0
        p = ctrl.params
        args = (paper.robot, ctrl.task, ctrl.method.points, (paper.obstacles[0], circle), p.eta, p.rho0, p.rho_floor)
        native, python = PlanarGPM(*args, native=True), PlanarGPM(*args, native=False)
        ref = paper.path.reference(int(rng.integers(1, paper.samples)))
        scale = 0.01 if i % 2 else 1.0
        a, b = native.gpm_step(np.asarray(q), ref.position, scale), python.gpm_step(np.asarray(q), ref.position, scale)
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-11 * max(1.0, np.abs(b[0]).max()))
        for x, y in zip(a[1:5], b[1:5], strict=True):
            assert x == pytest.approx(y, rel=1e-11, abs=1e-12)
        assert a[5] == b[5]


def test_compiled_gpm_step_at_a_singular_task_jacobian(paper):
    ctrl = make_controller("gpm", paper)
    p = ctrl.params
    points = ctrl.method.points
    native = PlanarGPM(paper.robot, ctrl.task, points, paper.obstacles, p.eta, p.rho0, p.rho_floor, native=True)
    q = np.zeros(paper.robot.nv)  # stretched straight: J Jᵀ is singular
    dq, det, *_rest, finite = native.gpm_step(q, paper.path.reference(1).position)
    assert dq is None and det == pytest.approx(0.0, abs=1e-9) and not finite


def test_the_kernel_refuses_bad_buffers(paper):
    from qpik import _planar_kernel

    native, _ = _terms_pair(paper, {})
    q = np.asarray(paper.q0, dtype=float)
    with pytest.raises(TypeError, match="float64"):
        _planar_kernel.qp_terms(native._consts, q.astype(np.float32), q, native._buffer)
    with pytest.raises(ValueError, match="values"):
        _planar_kernel.qp_terms(native._consts, q, q, native._buffer[:-1])  # the buffer is exactly the layout
    with pytest.raises(ValueError, match="packed"):
        _planar_kernel.qp_terms(native._consts[:20], q, q, native._buffer)
    with pytest.raises(TypeError, match="4 arguments"):
        _planar_kernel.qp_terms(native._consts, q)
