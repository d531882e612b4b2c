"""The weighted QP controller: inequalities hold, the damper invariant, backends agree, infeasible starts recover."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpik.cli import main
from qpik.exceptions import InputError, SolverNotAvailable, UnknownNameError
from qpik.geometry import Circle
from qpik.presets.qp import QPController
from qpik.scenarios import load_scenario
from qpik.simulation import simulate
from qpik.solvers import INSTALL_HINTS, installed_solvers
from qpik.state import KinematicState

PAPER = load_scenario("paper")
EXACT = [s for s in ("daqp", "proxqp", "quadprog", "clarabel") if s in installed_solvers()]


def _scene(center, radius=0.6, q0=None):
    return dataclasses.replace(
        PAPER, obstacles=(Circle("circle0", center=center, radius=radius),), q0=PAPER.q0 if q0 is None else q0
    )


def _clearances(scene, q):
    state = KinematicState(scene.robot, q)
    return scene.link_distances().evaluate(state, with_rows=False).d


def _run_cli(tmp_path, controller, *extra):
    out = tmp_path / f"{controller}.json"
    assert main(["run", "paper", "--controller", controller, "--json", str(out), *extra]) == 0
    return json.loads(out.read_text())


def test_paper_end_to_end_through_the_cli(tmp_path):
    r = _run_cli(tmp_path, "qp")
    d_s = r["params"]["d_s"]
    assert r["success"] and r["completed_steps"] == 360
    assert r["min_clearance_links"] >= d_s - 1e-4
    assert r["tracking_error_max"] < 1e-3
    assert r["solver"] == "daqp"


configs = st.lists(st.floats(-np.pi, np.pi), min_size=4, max_size=4)
centers = st.tuples(st.floats(-1.0, 6.0), st.floats(0.0, 8.0))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(q=configs, center=centers, radius=st.floats(0.2, 1.0))
def test_every_inequality_holds_and_the_damper_invariant(q, center, radius):
    scene = _scene(center, radius, q0=np.array(q))
    if _clearances(scene, scene.q0).min() < 0.06:
        return  # starts inside d_s: covered by the infeasibility tests
    ctrl = QPController(scene)
    state = KinematicState(scene.robot, scene.q0)
    ref = scene.path.reference(1)
    res = ctrl.step(state, ref)
    assert res.status == "ok", res.message
    dq = res.dq
    ineq = ctrl.damper.evaluate(state, scene.dt)
    assert np.all(ineq.violation(dq) <= 1e-8)
    for c in ctrl.method.levels[0].constraints[1:]:  # the joint and velocity limits
        assert np.all(c.evaluate(state, scene.dt).violation(dq) <= 1e-9)
    # one-step invariant: d(q ⊕ Δq) ≥ d_s − O(‖Δq‖²); the second-order term of a distance along the 8 m arm
    # is at most ½ L²/r ‖Δq‖² ≈ 32 ‖Δq‖² for r ≥ 1 m (L: the lever arm, r: the circle's radius)
    d_next = _clearances(scene, pin.integrate(scene.robot.model, scene.q0, dq))
    assert d_next.min() >= ctrl.params.d_s - 0.5 * 64.0 / radius * float(dq @ dq)


def test_backends_agree_per_sample():
    scene = dataclasses.replace(PAPER, path=dataclasses.replace(PAPER.path, samples=360))
    reference = simulate(QPController(scene, solver="daqp"), scene, steps=300)
    states = reference.q[250:300:5]  # samples where dampers are active
    ks = range(251, 300, 5)
    ctrls = {s: QPController(scene, solver=s) for s in [*EXACT, "osqp"]}
    active = 0
    for q, k in zip(states, ks, strict=True):
        state = KinematicState(scene.robot, q)
        ref = scene.path.reference(k)
        base = ctrls["daqp"].step(state, ref).dq
        active += int(np.isfinite(ctrls["daqp"].damper.evaluate(state, scene.dt).h).any())
        for name, ctrl in ctrls.items():
            dq = ctrl.step(state, ref).dq
            tol = 1e-4 if name == "osqp" else 1e-6
            assert np.max(np.abs(dq - base)) < tol, (name, k)
    assert active > 0


def test_start_inside_d_s_is_diagnosed_and_recovers():
    # circle moved so that link 4 starts 0.02 m from it (inside d_s = 0.05)
    state = KinematicState(PAPER.robot, PAPER.q0)
    c0 = np.array(PAPER.obstacles[0].center)
    d0 = PAPER.link_distances().evaluate(state, with_rows=False)
    k = int(np.argmin(d0.d))
    shift = (d0.d[k] - 0.02) * d0.normal[k, :2]
    scene = _scene(tuple(c0 + shift), radius=1.0)
    assert _clearances(scene, scene.q0).min() == pytest.approx(0.02, abs=1e-9)
    traj = simulate(QPController(scene), scene, steps=40)
    assert traj.status[0] == "relaxed"
    ctrl = QPController(scene)
    res = ctrl.step(KinematicState(scene.robot, scene.q0), scene.path.reference(1))
    assert res.conflicts and all(c.startswith("damper:") for c in res.conflicts)
    assert "damper:link4/circle0" in res.conflicts or "damper:link3/circle0" in res.conflicts
    assert np.all(np.isfinite(traj.q))
    assert traj.clearance_links[-1] > traj.clearance_links[0] + 0.02  # moving out
    assert traj.clearance_links[-1] >= 0.05 - 1e-3


def test_conflicting_velocity_limits_relax_the_dampers_by_name():
    state = KinematicState(PAPER.robot, PAPER.q0)
    d0 = PAPER.link_distances().evaluate(state, with_rows=False)
    k = int(np.argmin(d0.d))
    shift = (d0.d[k] + 0.05) * d0.normal[k, :2]  # link 4 now 0.05 m inside the circle
    scene = _scene(tuple(np.array(PAPER.obstacles[0].center) + shift), radius=1.0)
    ctrl = QPController(scene, {"velocity_scale": 0.001})  # |Δq| ≤ 1e-4 rad: cannot escape at the damper's rate
    res = ctrl.step(KinematicState(scene.robot, scene.q0), scene.path.reference(1))
    assert res.status == "relaxed"
    assert any(c.startswith("damper:link") for c in res.conflicts)
    assert "infeasible" in res.message
    assert np.all(np.isfinite(res.dq)) and np.max(np.abs(res.dq)) <= 1e-4 + 1e-9
    assert np.linalg.norm(res.dq) > 0  # not a silent zero


def test_moving_obstacle_is_followed_through_set_obstacles():
    scene = dataclasses.replace(
        PAPER, obstacles=(Circle("circle0", center=PAPER.obstacles[0].center, radius=1.0, velocity=(0.0, 0.5)),)
    )
    traj = simulate(QPController(scene), scene, steps=60)
    assert traj.clearance_links.min() >= QPController(scene).params.d_s - 1e-3


def test_parameters_and_solvers_are_validated():
    with pytest.raises(InputError):
        QPController(PAPER, {"xi": 1.0})
    with pytest.raises(UnknownNameError):
        QPController(PAPER, {"d_safe": 0.1})
    with pytest.raises(UnknownNameError):
        QPController(PAPER, solver="nosuchsolver")
    missing = [n for n in INSTALL_HINTS if n not in installed_solvers()]
    if missing:
        with pytest.raises(SolverNotAvailable):
            QPController(PAPER, solver=missing[0])
    with pytest.raises(InputError, match="weights"):
        QPController(PAPER, {"weights": (1.0, 2.0, 3.0)})


def test_posture_term_keeps_tracking():
    traj = simulate(QPController(PAPER, {"posture": 1e-3}), PAPER, steps=60)
    assert traj.tracking_error.max() < 1e-3


def test_potential_term_pushes_control_points_away():
    plain = simulate(QPController(PAPER), PAPER, steps=60)
    pushed = simulate(QPController(PAPER, {"potential": 1e-3}), PAPER, steps=60)
    assert pushed.clearance_control_points[1:].min() > plain.clearance_control_points[1:].min()
    assert pushed.tracking_error.max() < 1e-3
