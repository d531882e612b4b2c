"""The compiled steps of the QP controllers (qpik/_qp_kernel.c) equal the numpy ones: the objective and the box
of qp, the HQP level solve and residuals; the controllers give the same Δq, statuses and residuals with and
without them."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpik.presets.hqp import HQPController
from qpik.presets.qp import QPController
from qpik.problem import cascade as cascade_module
from qpik.problem import terms as terms_module
from qpik.problem import weighted as weighted_module
from qpik.scenarios import load_scenario
from qpik.state import KinematicState

kernel = cascade_module._qpk


def test_the_qp_kernel_is_built():
    assert kernel is not None, "qpik._qp_kernel is not built (no C compiler at install?): numpy runs instead"


def _rng_problem(rng, r, n):
    E = rng.normal(size=(r, n))
    b = rng.normal(scale=0.05, size=r)
    lower, upper = -rng.uniform(0.01, 0.2, n), rng.uniform(0.01, 0.2, n)
    return E, b, lower, upper


@pytest.mark.parametrize("r,n", [(2, 4), (6, 7), (3, 3), (1, 9)])
def test_level_without_constraints_is_damped_least_squares(r, n):
    rng = np.random.default_rng(r * 10 + n)
    inside = outside = 0
    for _ in range(40):
        E, b, lower, upper = _rng_problem(rng, r, n)
        eps = float(rng.choice([0.0, 1e-3, 0.5])) if r >= n else float(rng.choice([1e-3, 0.5]))
        x = np.empty(n)
        status = kernel.level_qp(E, b, eps, None, None, None, None, None, lower, upper, x)
        expected = np.linalg.solve(E.T @ E + eps * np.eye(n), E.T @ b)
        np.testing.assert_allclose(x, expected, rtol=1e-10, atol=1e-12)
        within = bool(np.all((expected >= lower) & (expected <= upper)))
        assert status == int(within)
        inside += within
        outside += not within
    assert inside and outside


def test_level_not_positive_definite():
    E = np.array([[1.0, 0.0, 0.0]])  # EᵀE is singular without damping
    x = np.empty(3)
    assert kernel.level_qp(E, np.ones(1), 0.0, None, None, None, None, None, -np.ones(3), np.ones(3), x) == -1


@pytest.mark.parametrize("p,n", [(2, 4), (6, 7), (0, 4)])
def test_identity_level_with_frozen_equalities_is_a_projection(p, n):
    rng = np.random.default_rng(p + n)
    for _ in range(40):
        F = rng.normal(size=(p, n))
        x0 = rng.normal(scale=0.05, size=n)
        f = rng.normal(scale=0.05, size=p)
        lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
        x = np.empty(n)
        eye = np.eye(n)  # the objective ½‖x − x0‖²
        assert kernel.level_qp(eye, x0, 0.0, F, f, None, None, None, lower, upper, x) == 1
        # the KKT system of min ½‖x − x0‖² s.t. F x = f
        K = np.block([[np.eye(n), F.T], [F, np.zeros((p, p))]])
        expected = np.linalg.solve(K, np.concatenate([x0, f]))[:n]
        np.testing.assert_allclose(x, expected, rtol=0, atol=1e-12)
        tight = np.minimum(np.abs(expected).max() * 0.5, 1.0)
        assert kernel.level_qp(eye, x0, 0.0, F, f, None, None, None, -np.full(n, tight), np.full(n, tight), x) == 0


def test_level_with_dependent_equalities_is_refused():
    F = np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0]])  # F Fᵀ singular
    x = np.empty(3)
    args = (np.eye(3), np.zeros(3), 0.0, F, np.array([1.0, 2.0]), None, None, None, -np.ones(3), np.ones(3), x)
    assert kernel.level_qp(*args) == -1


def test_level_on_the_right_active_set_is_the_qp_solution_and_a_wrong_guess_is_rejected():
    from qpik.solvers import make_solver

    rng = np.random.default_rng(11)
    accepted = rejected_wrong = rejected_missing = 0
    for _ in range(60):
        n, r, m = 4, 2, 6
        Et, bt, eps = rng.normal(size=(r, n)), rng.normal(scale=0.1, size=r), 1e-3
        G, up = rng.normal(size=(m, n)), rng.uniform(0.0, 0.02, m)
        lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
        H, g = Et.T @ Et + eps * np.eye(n), -Et.T @ bt
        sol = make_solver("daqp", n, m).solve(H, g, G, np.full(m, -np.inf), up, lower, upper)
        assert sol.ok
        binding = (G @ sol.x >= up - 1e-9).astype(float)
        guess = binding.copy()
        x = np.empty(n)
        assert kernel.level_qp(Et, bt, eps, None, None, G, up, guess, lower, upper, x) == 1
        np.testing.assert_allclose(x, sol.x, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(guess, binding)  # rewritten with the rows at their bound
        accepted += 1
        if binding.sum() < m:  # a row that does not bind, forced active: its multiplier or another row fails
            wrong = binding.copy()
            wrong[int(np.flatnonzero(binding == 0)[0])] = 1.0
            if kernel.level_qp(Et, bt, eps, None, None, G, up, wrong, lower, upper, x) == 0:
                rejected_wrong += 1
                np.testing.assert_array_equal(wrong[binding == 0].sum(), 1.0)  # left as it was
        if binding.any():  # a binding row left out: it is violated
            missing = np.zeros(m)
            assert kernel.level_qp(Et, bt, eps, None, None, G, up, missing, lower, upper, x) == 0
            rejected_missing += 1
    assert accepted == 60 and rejected_wrong > 10 and rejected_missing > 10


def test_residual_sq_equals_numpy():
    rng = np.random.default_rng(4)
    for _ in range(40):
        n, m, r = 7, 15, 6
        x = rng.normal(scale=0.05, size=n)
        G, h = rng.normal(size=(m, n)), rng.normal(scale=0.05, size=m)
        h[rng.random(m) < 0.3] = np.inf
        lower, upper = -rng.uniform(0, 0.06, n), rng.uniform(0, 0.06, n)
        E, b, w = rng.normal(size=(r, n)), rng.normal(size=r), rng.uniform(0.5, 2, r)
        ineq = np.maximum(G @ x - h, 0.0)
        box = np.maximum(np.maximum(lower - x, x - upper), 0.0)
        eq = E @ x - b
        assert kernel.residual_sq(x, G, h, lower, upper, E, b, w) == pytest.approx(
            ineq @ ineq + box @ box + eq @ (w * eq), rel=1e-12
        )
        assert kernel.residual_sq(x, None, None, None, None, E, b, None) == pytest.approx(eq @ eq, rel=1e-12)
        assert kernel.residual_sq(x, G, h, None, None, None, None, None) == pytest.approx(ineq @ ineq, abs=1e-15)


def test_the_kernel_refuses_bad_buffers():
    x = np.empty(3)
    box = (-np.ones(3), np.ones(3))
    none5 = (None,) * 5
    with pytest.raises(TypeError, match="float64"):
        kernel.level_qp(np.eye(3, dtype=np.float32), np.ones(3), 0.1, *none5, *box, x)
    with pytest.raises(ValueError, match="Et holds 6 values, 9 expected"):
        kernel.level_qp(np.ones((2, 3)), np.ones(3), 0.1, *none5, *box, x)
    with pytest.raises(ValueError, match="lower holds 2 values"):
        kernel.level_qp(np.eye(3), np.ones(3), 0.1, *none5, -np.ones(2), np.ones(3), x)
    with pytest.raises(ValueError, match="all or none"):
        kernel.level_qp(np.eye(3), np.ones(3), 0.1, None, None, np.ones((1, 3)), np.ones(1), None, *box, x)
    with pytest.raises(ValueError, match="G holds"):
        kernel.residual_sq(x, np.ones((2, 2)), np.ones(2), None, None, None, None, None)
    with pytest.raises(TypeError, match="11 arguments"):
        kernel.level_qp(np.eye(3), np.ones(3))


def _without_kernel(m):
    """Every use of the compiled QP kernel replaced by numpy (for problems laid out from now on)."""
    for module in (cascade_module, terms_module, weighted_module):
        m.setattr(module, "_qpk", None)


def _run(scene, params, steps, monkeypatch=None):
    if monkeypatch is not None:
        _without_kernel(monkeypatch)
    ctrl = HQPController(scene, params)
    state = KinematicState(scene.robot, scene.q0)
    out = []
    for k in range(1, steps + 1):
        res = ctrl.step(state, scene.path.reference(k))
        out.append(res)
        state.update(pin.integrate(scene.robot.model, state.q, res.dq))
    return out


@pytest.mark.parametrize(
    "scene,params,steps",
    [
        ("paper", {}, 360),
        ("paper", {"levels": ("dampers+limits", "tracking+posture")}, 60),
        ("peer-panda", {}, 80),
        ("peer-panda-sphere", {"d_s": 0.02}, 40),
    ],
)
def test_the_cascade_is_the_same_with_and_without_the_kernel(monkeypatch, scene, params, steps):
    scene = load_scenario(scene)
    native = _run(scene, params, steps)
    python = _run(scene, params, steps, monkeypatch)
    for a, b in zip(native, python, strict=True):
        assert a.status == b.status
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=1e-10)
        np.testing.assert_allclose(a.residuals, b.residuals, rtol=0, atol=1e-10)


@pytest.mark.parametrize(
    "scene,params",
    [
        ("peer-panda", {}),
        ("peer-panda", {"weights": (1.0, 2.0, 0.5, 1.0, 1.0, 3.0), "posture": 1e-2}),
        ("paper", {"kinematics": "pinocchio", "posture": 1e-2}),
        ("paper", {"kinematics": "pinocchio", "joint_limits": False}),
        ("paper", {"kinematics": "pinocchio", "velocity_limits": False}),
        ("ur5-box", {"joint_limits": False, "velocity_limits": False}),
    ],
)
def test_objective_and_box_equal_numpy(monkeypatch, scene, params):
    scene = load_scenario(scene)
    native = QPController(scene, params)
    rng = np.random.default_rng(2)
    hi_q = scene.robot.model.upperPositionLimit
    for i in range(12):
        q = np.array(scene.q0) + rng.uniform(-0.4, 0.4, scene.robot.nv)
        if i == 0:
            q = np.minimum(hi_q + 0.05, 1e3)  # outside the upper limits (where they are finite)
        state = KinematicState(scene.robot, q)
        ref = scene.path.reference(int(rng.integers(1, scene.samples)))
        native.target.set(ref)
        layout = native.method._ready(state, scene.dt)
        H, g = (a.copy() for a in layout.objective(state))
        lo, hi, outside = (a.copy() if isinstance(a, np.ndarray) else a for a in layout.terms.box(state, scene.dt))
        with monkeypatch.context() as m:
            _without_kernel(m)
            python = QPController(scene, params)
            python.target.set(ref)
            plain = python.method._ready(state, scene.dt)
            H0, g0 = plain.objective(state)
            lo0, hi0, outside0 = plain.terms.box(state, scene.dt)
        np.testing.assert_allclose(H, H0, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(g, g0, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(lo, lo0)
        np.testing.assert_array_equal(hi, hi0)
        assert outside == outside0


def test_qp_runs_the_same_with_and_without_the_kernel(monkeypatch):
    scene = load_scenario("peer-panda-sphere")
    params = {"d_s": 0.02}

    def run():
        ctrl = QPController(scene, params)
        state = KinematicState(scene.robot, scene.q0)
        out = []
        for k in range(1, 41):
            res = ctrl.step(state, scene.path.reference(k))
            out.append(res)
            state.update(pin.integrate(scene.robot.model, state.q, res.dq))
        return out

    native = run()
    _without_kernel(monkeypatch)
    python = run()
    for a, b in zip(native, python, strict=True):
        assert a.status == b.status and a.conflicts == b.conflicts
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=1e-10)


def test_objective_and_box_refuse_bad_buffers():
    H, g, x = np.empty((3, 3)), np.empty(3), np.zeros(3)
    with pytest.raises(ValueError, match="J holds 4 values, 6 expected"):
        kernel.ls_objective(np.ones((2, 2)), np.ones(2), None, 0.1, 0.0, None, H, g)
    with pytest.raises(ValueError, match="p holds 2 values"):
        kernel.ls_objective(np.ones((2, 3)), np.ones(2), None, 0.1, 1.0, np.ones(2), H, g)
    with pytest.raises(ValueError, match="both or neither"):
        kernel.box(np.ones(3), None, None, x, np.empty(3), np.empty(3), 1e-7)
    with pytest.raises(ValueError, match="vdt holds 2 values"):
        kernel.box(None, None, np.ones(2), x, np.empty(3), np.empty(3), 1e-7)
    with pytest.raises(TypeError, match="7 arguments"):
        kernel.box(None, None, None, x)


def test_the_compiled_rotation_check_agrees_with_the_python_one(monkeypatch):
    """FrameTask.set_target checks a target rotation in the kernel (rotation_defect) where it is built, in
    Python otherwise: both accept the same rotations and refuse the same matrices, with the same message."""
    from qpik.exceptions import InputError
    from qpik.tasks import frame as frame_module

    if frame_module._rotation_defect is None:
        pytest.skip("the qp kernel is not built")
    rng = np.random.default_rng(3)
    rotations = [pin.rpy.rpyToMatrix(*rng.uniform(-3, 3, 3)) for _ in range(50)]
    bad = [
        np.eye(3) * 1.001,  # not orthonormal (1e-3 > 1e-6)
        np.diag([1.0, 1.0, -1.0]),  # a reflection: det −1
        np.zeros((3, 3)),
        np.full((3, 3), np.nan),
        rotations[0] + 2e-6,  # just beyond the tolerance
    ]
    for R in rotations:
        assert frame_module._rotation_defect(np.ascontiguousarray(R)) < 1e-12
    messages = {}
    for compiled in (True, False):
        if not compiled:
            monkeypatch.setattr(frame_module, "_rotation_defect", None)
        for R in rotations:
            np.testing.assert_array_equal(frame_module.check_rotation(R, "R"), R)
        for i, R in enumerate(bad):
            with pytest.raises(InputError) as error:
                frame_module.check_rotation(R, "R")
            messages.setdefault(i, set()).add(str(error.value))
    assert all(len(texts) == 1 for texts in messages.values()), messages
