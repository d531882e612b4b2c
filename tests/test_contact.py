"""Flat contact: a body pushed against a wall, a table or a box face settles (qpik.support).

A pose target beyond a HalfSpace or a Box pushes three arms (Panda, UR5, and the PR2 right arm with every other
joint locked) into it for 300 steps; over the last 100 the tool moves by at most 0.5 mm peak to peak, at most 10
steps are not 'ok', and every moving collision body keeps d_s − 1 mm from the obstacle, measured with coal on the
arm's own hulls, apart from qpik's distance model. With one witness row per pair (``contact_points=1``, the
former formulation) the PR2 and the Panda fall into a two-step cycle: the test of the formulation can fail.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from qpik import KinematicState, Level, Problem
from qpik.collision import CoalDistanceModel, load_arm
from qpik.constraints import JointPositionLimits, VelocityDamper, VelocityLimits
from qpik.distances import DistanceModel, link_segments
from qpik.geometry import Box, HalfSpace, Sphere
from qpik.kernels import distance as compiled
from qpik.scenarios.arms import PANDA_Q0, UR5_Q0, example_robot_data_dir, example_robot_package_dirs, panda, ur5
from qpik.support import SupportPoints, geometry_support_points
from qpik.tasks import FrameTask, PostureTask

D_S, D_INFL, XI, DT = 0.02, 0.10, 0.04, 0.01
PR2_ARM = ["r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint", "r_elbow_flex_joint",
           "r_forearm_roll_joint", "r_wrist_flex_joint", "r_wrist_roll_joint"]  # fmt: skip


def pr2_right_arm():
    """example-robot-data's PR2, every joint but the right arm's 7 locked, the left arm tucked; (robot, q0)."""
    urdf = example_robot_data_dir() / "pr2_description/urdf/pr2.urdf"
    full = pin.buildModelFromUrdf(str(urdf))
    qf = pin.neutral(full)

    def joint_q(name):
        j = full.joints[full.getJointId(name)]
        return slice(j.idx_q, j.idx_q + j.nq), j.nq

    left = [n.replace("r_", "l_", 1) for n in PR2_ARM]
    values = [0.06, 1.25, 1.79, -1.68, -1.73, -0.1, -0.09, -0.4, 0.2, -1.2, -1.4, 0.5, -0.9, 2.9]  # left, right
    for name, v in zip(left + PR2_ARM, values, strict=True):
        s, nq = joint_q(name)
        qf[s] = [np.cos(v), np.sin(v)] if nq == 2 else [v]
    locked = [n for n in list(full.names)[1:] if n not in PR2_ARM]
    robot = load_arm(urdf, example_robot_package_dirs(), locked_joints=locked, q_reference=qf)
    return robot, np.concatenate([qf[joint_q(n)[0]] for n in PR2_ARM])


ARMS = {
    # the PR2 case: the wall 12 cm ahead of the tool in x; Panda and UR5 at starts where a body rolls on it
    "pr2": (pr2_right_arm, "r_gripper_tool_frame", [1.0, 0.0, 0.0]),
    "panda": (lambda: (panda(), np.array([0.077, -1.155, 0.32, -2.381, 0.059, 1.323, 0.733])), "panda_hand",
              [0.949, 0.28, 0.147]),
    "ur5": (lambda: (ur5(), np.array(UR5_Q0)), "tool0", [1.0, 0.0, 0.0]),
}  # fmt: skip
_LOADED: dict = {}


def arm(name):
    """(robot, q0, tool frame, push direction) of an arm, loaded once."""
    if name not in _LOADED:
        load, frame, direction = ARMS[name]
        robot, q0 = load()
        _LOADED[name] = (robot, q0, frame, np.asarray(direction) / np.linalg.norm(direction))
    return _LOADED[name]


def wall(kind, point, u):
    """A wall whose face is normal to u through ``point``, solid beyond: (qpik obstacle, coal shape, placement)."""
    if kind == "halfspace":
        face = float(point @ u)
        return HalfSpace("wall", tuple(-u), -face), coal.Halfspace(-u, -face), coal.Transform3s()
    y = np.cross([0.0, 0.0, 1.0], u)
    y /= np.linalg.norm(y)
    R = np.column_stack([u, y, np.cross(u, y)])
    rpy = pin.rpy.matrixToRpy(R)
    centre = point + 0.05 * u  # 10 cm thick, 1.2 m wide and tall
    R = np.array(pin.rpy.rpyToMatrix(*rpy))
    return Box("wall", tuple(centre), (0.1, 1.2, 1.2), tuple(rpy)), coal.Box(0.1, 1.2, 1.2), coal.Transform3s(R, centre)


def coal_clearance(robot, q, shape, placement):
    """The least coal distance of the arm's moving collision bodies to the shape [m], outside qpik's models."""
    gm = robot.collision_model
    data, gdata = robot.model.createData(), pin.GeometryData(gm)
    pin.forwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, gm, gdata)
    best = np.inf
    for i, go in enumerate(gm.geometryObjects):
        if go.parentJoint:
            M = coal.Transform3s(gdata.oMg[i].rotation, gdata.oMg[i].translation)
            best = min(
                best, coal.distance(go.geometry, M, shape, placement, coal.DistanceRequest(), coal.DistanceResult())
            )
    return best


def push(name, kind, contact_points=4, levels="one"):
    """300 steps of a pose target 25 cm beyond a wall 12 cm ahead of the tool: (clearance [m], tool peak to peak
    [m], steps not ok) over the last 100."""
    robot, q0, frame, u = arm(name)
    state = KinematicState(robot, q0)
    fid = robot.frame_id(frame)
    M = state.frame_placement(fid).copy()
    obstacle, shape, placement = wall(kind, M.translation + 0.12 * u, u)
    hand = FrameTask(robot, frame, rows="pose")
    hand.set_target(position=M.translation + 0.25 * u, rotation=M.rotation)
    posture = PostureTask(robot, q0, weight=1e-3, gain=0.1)
    distances = CoalDistanceModel(robot, [obstacle], contact_points=contact_points)
    avoid = VelocityDamper(robot, d_s=D_S, d_infl=D_INFL, xi=XI, distances=distances)
    hard = [avoid, JointPositionLimits(robot), VelocityLimits(robot)]
    if levels == "one":
        problem = Problem(robot, [Level(tasks=[hand, posture], constraints=hard)])
    else:
        problem = Problem(robot, [Level(constraints=hard), Level(tasks=[hand]), Level(tasks=[posture])])
    qs, tool, statuses = [], [], []
    for _ in range(300):
        result = problem.solve(state, DT)
        state.update(pin.integrate(robot.model, state.q, result.dq))
        qs.append(state.q.copy())
        tool.append(state.frame_position(fid))
        statuses.append(result.status)
    clear = min(coal_clearance(robot, q, shape, placement) for q in qs[200:])
    return clear, float(np.ptp(np.array(tool[200:]), axis=0).max()), sum(s != "ok" for s in statuses[200:])


@pytest.mark.parametrize("kind", ["halfspace", "box"])
@pytest.mark.parametrize("name", ["pr2", "panda", "ur5"])
def test_an_arm_pushed_into_a_wall_settles(name, kind):
    clear, chatter, not_ok = push(name, kind)
    assert clear >= D_S - 1e-3, f"{name}/{kind}: a body {clear * 1e3:.2f} mm from the wall"
    assert clear <= D_S + 1e-3, f"{name}/{kind}: no body pressed against the wall ({clear * 1e3:.2f} mm)"
    assert chatter <= 0.5e-3, f"{name}/{kind}: the tool moves {chatter * 1e3:.2f} mm peak to peak"
    assert not_ok <= 10, f"{name}/{kind}: {not_ok} of the last 100 steps not ok"


def test_at_a_level_of_a_cascade_too():
    clear, chatter, not_ok = push("pr2", "halfspace", levels="three")
    assert clear >= D_S - 1e-3 and chatter <= 0.5e-3 and not_ok <= 10, (clear, chatter, not_ok)


@pytest.mark.parametrize("name", ["pr2", "panda"])
def test_one_witness_row_per_pair_chatters(name):
    """The former formulation on the same pushes: the tool shakes (mm), the PR2's wrist sits inside d_s − 1 mm."""
    clear, chatter, not_ok = push(name, "halfspace", contact_points=1)
    assert chatter > 1e-3, f"{name}: {chatter * 1e3:.3f} mm"
    if name == "pr2":
        assert clear < D_S - 1e-3 and not_ok == 100, (clear, not_ok)


# ----------------------------------------------------------------------------- the support points
def test_support_points_bound_every_geometry_from_below():
    """min_k (uᵀp_k − r_k) is the body's least extent along u: exactly for hulls, boxes, spheres and capsules, and
    at most 3.5 % of the radius below it for a cylinder's circumscribed rims."""
    rng = np.random.default_rng(3)
    objects = list(panda().collision_model.geometryObjects)
    for shape in (coal.Box(0.1, 0.2, 0.3), coal.Sphere(0.05), coal.Capsule(0.04, 0.2), coal.Cylinder(0.05, 0.3)):
        placement = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.1, -0.05, 0.2]))
        objects.append(pin.GeometryObject(type(shape).__name__, 1, placement, shape))
    for obj in objects:
        points, radii = geometry_support_points(obj)
        cylinder = isinstance(obj.geometry, coal.Cylinder)
        for _ in range(20):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            plane = coal.Halfspace(u, -10.0)  # {x : uᵀx ≤ −10}: the body's distance to it is its extent along u + 10
            M = coal.Transform3s(obj.placement.rotation, obj.placement.translation)
            extent = coal.distance(obj.geometry, M, plane, coal.Transform3s(), coal.DistanceRequest(),
                                   coal.DistanceResult()) - 10.0  # fmt: skip
            lowest = float((points @ u - radii).min())
            if cylinder:
                assert extent - 0.035 * obj.geometry.radius - 1e-9 <= lowest <= extent + 1e-9, obj.name
            else:
                assert lowest == pytest.approx(extent, abs=1e-7), obj.name


@pytest.mark.skipif(compiled is None, reason="the compiled distance kernel is not built")
def test_the_compiled_selection_is_the_numpy_one():
    robot = panda()
    rng = np.random.default_rng(5)
    objs = [o for o in robot.collision_model.geometryObjects if o.parentJoint]
    bodies = [(o.parentJoint, *geometry_support_points(o)) for o in objs]
    support = SupportPoints(bodies, count=4, spacing=0.01)
    for _ in range(20):
        state = KinematicState(robot, np.array(PANDA_Q0) + rng.uniform(-0.5, 0.5, 7))
        which = rng.integers(0, len(objs), 6).astype(float)
        n = rng.normal(size=(6, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        p_o = rng.uniform(-0.5, 0.5, (6, 3))
        cutoff = float(rng.uniform(0.2, 2.0))
        support.native = True
        h1, x1 = support.select(state.joint_frames, which, n, p_o, cutoff)
        support.native = False
        h2, x2 = support.select(state.joint_frames, which, n, p_o, cutoff)
        np.testing.assert_allclose(h1, h2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-12)
        assert np.isfinite(h1).any()
        for row in h1:  # the lowest first (equal to SUPPORT_TIE)
            assert np.all(np.diff(row[np.isfinite(row)]) >= -1e-7)


def test_the_rows_of_the_support_points_are_their_height_gradients():
    """Each support row is the gradient of its point's height above the contact plane (the point held on its
    body, the plane fixed), by central differences."""
    robot = panda()
    q = np.array([0.077, -1.155, 0.32, -2.381, 0.059, 1.323, 0.733])
    state = KinematicState(robot, q)
    hand = state.frame_position(robot.frame_id("panda_hand"))
    floor = HalfSpace("floor", (0.0, 0.0, 1.0), float(hand[2]) - 0.15)
    model = CoalDistanceModel(robot, [floor])
    d, rows, _, _ = model.damper_terms(state, D_INFL)
    ds = model.evaluate(state)
    near = model._layout.multi[ds.d[model._layout.multi] < D_INFL]
    heights, points = model._contact.select(state.joint_frames, model._pair_a[near], ds.normal[near],
                                            ds.p_obstacle[near], D_INFL)  # fmt: skip
    at = model._layout.rows_of(near)
    held = np.isfinite(heights.reshape(-1))
    assert held.sum() >= 4 and any("#" in model.row_names[i] for i in at[held])
    np.testing.assert_array_equal(d[at], heights.reshape(-1))
    for i, p, pair in zip(at[held], points.reshape(-1, 3)[held], np.repeat(near, 4)[held], strict=True):
        n, p_o = ds.normal[pair], ds.p_obstacle[pair]
        joint = robot.collision_model.geometryObjects[int(model._geoms[model._pair_a[pair]])].parentJoint
        local = state.data.oMi[joint].actInv(p)  # the point, held on its joint (a hull's vertex: radius 0)
        fd = np.zeros(7)
        for j in range(7):
            e = np.zeros(7)
            e[j] = 1e-6
            hp = (KinematicState(robot, q + e).data.oMi[joint].act(local) - p_o) @ n
            hm = (KinematicState(robot, q - e).data.oMi[joint].act(local) - p_o) @ n
            fd[j] = (hp - hm) / 2e-6
        np.testing.assert_allclose(rows[i], fd, rtol=0, atol=1e-7)


def test_row_layout_and_names():
    robot = panda()
    state = KinematicState(robot, np.array(PANDA_Q0))
    ball, floor = Sphere("ball", (0.5, 0.0, 0.5), 0.05), HalfSpace("floor", (0.0, 0.0, 1.0), 0.1)
    model = CoalDistanceModel(robot, [ball, floor], contact_points=3)
    bodies = len(model.body_names)
    assert model.row_names[:bodies] == model.names[:bodies]  # a sphere: one row per pair
    assert model.row_names[bodies : bodies + 3] == tuple(
        n.replace("/", s + "/", 1) for n, s in zip([model.names[bodies]] * 3, ["", "#2", "#3"], strict=True)
    )
    assert len(model.row_names) == bodies + 3 * bodies
    avoid = VelocityDamper(robot, d_s=D_S, d_infl=D_INFL, xi=XI, distances=model)
    assert avoid.names == tuple(f"damper:{n}" for n in model.row_names)
    G = avoid.evaluate(state, DT).G
    assert G.shape == (len(model.row_names), 7)
    one = CoalDistanceModel(robot, [ball, floor], contact_points=1)
    assert one.row_names == one.names


def test_link_segments_hold_both_ends_against_a_flat_obstacle():
    """Without collision geometry a link is a segment: against a flat face both its ends hold a row."""
    robot = panda()
    segments = link_segments(robot)
    floor = HalfSpace("floor", (0.0, 0.0, 1.0), 0.2)
    model = DistanceModel(segments, [floor])
    state = KinematicState(robot, np.array(PANDA_Q0))
    d = model.damper_terms(state, 1.0)[0]
    a, b = model.world_segments(state)
    pair = model._layout.pair
    for i, name in enumerate(model.row_names):
        seg = int(pair[i])
        ends = sorted([float(a[seg, 2] - 0.2), float(b[seg, 2] - 0.2)])
        assert d[i] == pytest.approx(ends[1 if "#2" in name else 0], abs=1e-9), name
