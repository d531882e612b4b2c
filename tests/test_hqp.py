"""HQP: strict levels, residuals per level, level 1 never worse than the weighted QP, the paper end to end."""

from __future__ import annotations

import dataclasses
import json

import cascade_oracle as oracle
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpik.cli import main
from qpik.exceptions import InputError, UnknownNameError
from qpik.geometry import Circle
from qpik.presets.hqp import HQPController
from qpik.presets.qp import QPController
from qpik.scenarios import load_scenario
from qpik.simulation import simulate
from qpik.state import KinematicState

PAPER = load_scenario("paper")


def test_paper_end_to_end_through_the_cli(tmp_path):
    out = tmp_path / "hqp.json"
    assert main(["run", "paper", "--controller", "hqp", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["success"] and r["completed_steps"] == 360
    assert r["min_clearance_links"] >= r["params"]["d_s"] - 1e-4
    assert r["tracking_error_max"] < 1e-3
    assert set(r["indicators"]) >= {"residual_level1", "residual_level2", "residual_level3"}
    assert r["indicators"]["residual_level1"]["max"] < 1e-8


def _inside_scene(depth: float, direction: float):
    """The paper scene with the circle pushed ``depth`` [m] into the closest link, sideways by ``direction``."""
    state = KinematicState(PAPER.robot, PAPER.q0)
    d0 = PAPER.link_distances().evaluate(state, with_rows=False)
    k = int(np.argmin(d0.d))
    n = d0.normal[k, :2]
    t = np.array([-n[1], n[0]])
    center = np.array(PAPER.obstacles[0].center) + (d0.d[k] + depth) * n + direction * t
    return dataclasses.replace(PAPER, obstacles=(Circle("circle0", center=center, radius=1.0),))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(depth=st.floats(-0.2, 0.3), side=st.floats(-0.5, 0.5), vscale=st.sampled_from([0.001, 0.01, 1.0]))
def test_level1_residual_never_worse_than_weighted_qp(depth, side, vscale):
    scene = _inside_scene(depth, side)
    params = {"velocity_scale": vscale}
    hqp, qp = HQPController(scene, params), QPController(scene, params)
    state = KinematicState(scene.robot, scene.q0)
    ref = scene.path.reference(1)
    r_h = hqp.step(state, ref)
    r_q = qp.step(state, ref)
    level1 = oracle.level_rows(hqp.method, state, scene.dt)[0]
    res_h = oracle.residual(level1, r_h.dq)
    res_q = oracle.residual(level1, r_q.dq)
    assert res_h <= res_q + 1e-7
    assert r_h.residuals[0] == pytest.approx(res_h, abs=1e-12)
    assert np.all(np.isfinite(r_h.dq))
    if res_h > 1e-6:
        assert r_h.status == "relaxed" and r_h.conflicts


def test_lower_level_does_not_disturb_tracking():
    """Adding the posture level changes Δq only in the task's null space (to solver tolerance)."""
    state = KinematicState(PAPER.robot, np.radians([35.0, 25.0, 65.0, 30.0]))
    ref = PAPER.path.reference(3)
    two = HQPController(PAPER, {"levels": ("dampers+limits", "tracking")}).step(state, ref)
    three = HQPController(PAPER).step(state, ref)
    J = PAPER.task().jacobian(state)
    np.testing.assert_allclose(J @ three.dq, J @ two.dq, atol=1e-8)
    assert np.linalg.norm(three.dq - two.dq) > 1e-6  # posture did move the null space
    assert len(three.residuals) == 3 and three.info["residual_level3"] == three.residuals[2]


def test_any_number_of_levels_with_inequalities_anywhere():
    params = {"levels": ("velocity_limits", "dampers+joint_limits", "tracking", "posture")}
    traj = simulate(HQPController(PAPER, params), PAPER, steps=60)
    assert traj.tracking_error.max() < 1e-3
    assert set(traj.info) == {f"residual_level{i}" for i in range(1, 5)}
    assert traj.clearance_links.min() >= 0.05 - 1e-4


def test_level_validation():
    with pytest.raises(InputError, match="at least 2"):
        HQPController(PAPER, {"levels": ("dampers+limits+tracking",)})
    with pytest.raises(UnknownNameError):
        HQPController(PAPER, {"levels": ("dampers", "trackin")})
    with pytest.raises(InputError, match="more than one level"):
        HQPController(PAPER, {"levels": ("dampers+limits", "tracking+joint_limits")})
    ctrl = HQPController(PAPER, {"levels": "dampers+limits,tracking"})  # as from --set
    assert len(ctrl.method.levels) == 2


def test_start_inside_d_s_recovers_with_named_rows():
    scene = _inside_scene(0.03, 0.0)
    ctrl = HQPController(scene)
    res = ctrl.step(KinematicState(scene.robot, scene.q0), scene.path.reference(1))
    assert res.status == "relaxed"
    assert any(c.startswith("damper:link") for c in res.conflicts)
    traj = simulate(HQPController(scene), scene, steps=40)
    assert traj.clearance_links[-1] > traj.clearance_links[0] + 0.05


def _reference(ctrl, state, reference):
    """The plain cascade's (Δq, residuals) for the preset's problem at ``reference`` (tests/cascade_oracle.py)."""
    ctrl.target.set(reference)
    return oracle.cascade(ctrl.method, state, ctrl.scenario.dt)


def _lean_and_reference(scene, params, steps):
    """Run the problem's cascade and the plain one side by side along the same states (the lean run's)."""
    lean, ref = HQPController(scene, params), HQPController(scene, params)
    state = KinematicState(scene.robot, scene.q0)
    out = []
    for k in range(1, steps + 1):
        reference = scene.path.reference(k)
        a = lean.step(state, reference)
        out.append((a, _reference(ref, state, reference)))
        state.update(pin.integrate(scene.robot.model, state.q, a.dq))
    return out


@pytest.mark.parametrize(
    "levels",
    [
        ("dampers+limits", "tracking", "posture"),
        ("velocity_limits", "dampers+joint_limits", "tracking", "posture"),
        ("dampers", "tracking+posture", "limits"),
        ("limits", "tracking", "dampers+posture"),
    ],
)
def test_lean_cascade_matches_the_reference_cascade(levels):
    """The buffered cascade with closed-form levels gives the plain cascade's Δq, status and residuals."""
    pairs = _lean_and_reference(PAPER, {"levels": levels}, 120)
    for a, (dq, residuals) in pairs:
        np.testing.assert_allclose(a.dq, dq, atol=1e-8)
        np.testing.assert_allclose(a.residuals, residuals, atol=1e-8)
        assert a.info.keys() == {f"residual_level{i + 1}" for i in range(len(levels))}
        assert (a.status == "relaxed") == bool(a.conflicts)


@pytest.mark.parametrize("depth", [-0.02, 0.03])
def test_lean_cascade_matches_near_and_inside_the_obstacle(depth):
    scene = _inside_scene(depth, 0.1)
    for params in ({}, {"velocity_scale": 0.01}):
        for a, (dq, residuals) in _lean_and_reference(scene, params, 30):
            np.testing.assert_allclose(a.dq, dq, atol=1e-7)
            np.testing.assert_allclose(a.residuals, residuals, atol=1e-7)
            if residuals[0] > 1e-6:
                assert a.status == "relaxed" and a.conflicts


def _count_qps(ctrl, state):
    """The levels the QP backend solves from now on (the problem laid out at ``state``)."""
    calls = []
    layout = ctrl.method._ready(state, ctrl.scenario.dt)
    solve = layout._solve_level
    layout._solve_level = lambda *a: calls.append(a[0].k) or solve(*a)
    return calls


def test_closed_form_is_used_only_when_it_meets_the_box():
    """Without (active) pair rows an equality level inside its box needs no QP; a binding box needs one."""
    scene = load_scenario("peer-panda")
    state = KinematicState(scene.robot, scene.q0)
    free = HQPController(scene)
    calls = _count_qps(free, state)
    traj = simulate(free, scene, steps=200)
    assert traj.completed_steps == 200 and set(traj.status) == {"ok"}
    assert 0 < len(calls) < 100  # the transient's velocity box binds; then the closed form holds
    tight = HQPController(scene, {"velocity_scale": 0.01})
    calls = _count_qps(tight, state)
    res = tight.step(state, scene.path.reference(1))
    ref, _ = _reference(HQPController(scene, {"velocity_scale": 0.01}), state, scene.path.reference(1))
    np.testing.assert_allclose(res.dq, ref, atol=1e-9)
    assert calls and np.abs(res.dq).max() <= 0.01 * scene.robot.v_max.max() * scene.dt + 1e-9
    # every pair row inactive (d ≥ d_infl: h = +inf): the closed form applies; active rows that do not bind
    # at the solution: the empty warm active set is accepted (no QP either); either gives the plain
    # cascade's Δq
    start = KinematicState(PAPER.robot, PAPER.q0)
    for d_infl in (5.0, 0.3):
        paper = HQPController(PAPER, {"d_infl": d_infl})
        calls = _count_qps(paper, start)
        res = paper.step(start, PAPER.path.reference(1))
        assert calls == []
        ref, _ = _reference(HQPController(PAPER, {"d_infl": d_infl}), start, PAPER.path.reference(1))
        np.testing.assert_allclose(res.dq, ref, atol=1e-9)


def test_warm_active_set_solves_the_levels_where_a_damper_binds():
    """On the paper run the dampers bind (a row at its bound at the solution) on a run of samples near the
    obstacle: the levels start from the rows found at their bound and are solved in closed
    form there (the KKT conditions checked), the QP only where the active set changes; every Δq is the
    plain cascade's."""
    lean, ref = HQPController(PAPER), HQPController(PAPER)
    state = KinematicState(PAPER.robot, PAPER.q0)
    calls = _count_qps(lean, state)
    binding_closed = binding_qp = 0
    for k in range(1, 241):
        before = len(calls)
        a = lean.step(state, PAPER.path.reference(k))
        b, _ = _reference(ref, state, PAPER.path.reference(k))
        np.testing.assert_allclose(a.dq, b, atol=1e-8)
        if lean.method._layout._active.any():
            binding_closed += len(calls) == before
            binding_qp += len(calls) > before
        state.update(pin.integrate(PAPER.robot.model, state.q, a.dq))
    assert binding_closed > 30 and 0 < binding_qp < binding_closed / 5, (binding_closed, binding_qp)


def test_lean_cascade_on_the_panda_pose_task():
    scene = load_scenario("peer-panda")
    for a, (dq, residuals) in _lean_and_reference(scene, {}, 60):
        np.testing.assert_allclose(a.dq, dq, atol=1e-8)
        np.testing.assert_allclose(a.residuals, residuals, atol=1e-8)
