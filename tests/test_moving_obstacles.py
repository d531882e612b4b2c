"""Moving obstacles: ``VelocityDamper.set_obstacles`` every cycle.

The same obstacles, moved (same types, names and shapes, in order: equal ``Obstacle.shape_key``), keep the
damper's rows and names and update only what moves; the rows (G, h) must be those of a damper built afresh
on the moved obstacles, to 1e-12, for every obstacle type on each distance model: coal on the Panda's
collision meshes (the sphere path and the broadphase path, with and without self pairs), the Panda's link
segments, and the planar arm's segments (circles and spheres through the vectorised pairs, other shapes
through the distance model). Other obstacles (another radius, name, count or type) rebuild the rows.

coal warm-starts GJK from a pair's previous query (pinocchio keeps the guess in each distance request), so
two models that measured different things before agree only to about the GJK tolerance on curved shapes;
:func:`rows` starts both from coal's default guess so that they can be compared to 1e-12.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from qpik import KinematicState, Robot
from qpik.constraints import VelocityDamper
from qpik.geometry import Box, Capsule, Circle, Cylinder, HalfSpace, Sphere
from qpik.robot import builtin_urdf
from qpik.scenarios.arms import PANDA_Q0, panda, panda_srdf

DT = 0.01
TOL = 1e-12
HAND = np.array([0.30702, 0.0, 0.59027])  # panda_hand at PANDA_Q0 [m]
PANDA_Q = np.array(PANDA_Q0)
PANDA = dict(d_s=0.02, d_infl=0.3, xi=0.25)  # d_infl large enough for most pairs to have a finite h
PLANAR = Robot.from_urdf(builtin_urdf("planar4.urdf"))
PLANAR_Q = np.radians([30.0, 30.0, 60.0, 30.0])
PLANAR_SETTINGS = dict(d_s=0.05, d_infl=2.0, xi=1.0)
SHIFT = np.array([0.012, -0.008, 0.005])  # displacement per move [m]
TURN = 0.1  # rotation per move [rad]
VELOCITY = np.array([0.05, -0.1, 0.02])  # [m/s]


def panda_obstacles() -> list:
    """One obstacle of each type within a few centimetres to a few decimetres of the Panda's hand at PANDA_Q0."""
    return [
        Sphere("sphere", center=HAND + np.array([0.0, 0.18, -0.05]), radius=0.05),
        Box("box", center=HAND + np.array([0.17, 0.0, -0.05]), size=[0.08, 0.2, 0.1], rpy=[0.1, 0.2, 0.3]),
        Capsule("capsule", center=HAND + np.array([0.0, -0.2, -0.05]), axis=[1, 0, 0.3], length=0.2, radius=0.03),
        Cylinder("cylinder", center=HAND + np.array([-0.1, 0.0, -0.3]), axis=[0, 1, 0], length=0.3, radius=0.05),
        HalfSpace("wall", normal=[-1.0, 0.0, 0.2], offset=-0.35),
        Circle("column", center=[0.45, 0.25], radius=0.05),
    ]


def planar_obstacles() -> list:
    """Obstacles around the planar arm at PLANAR_Q (its links run (0, 2) → (2.73, 4.73) → (5.46, 2) m); circles
    are its native kind, the others are measured by coal per segment."""
    return [
        Circle("circle", center=[2 * np.sqrt(3), 2.0], radius=1.0),
        Sphere("sphere", center=[0.8, 4.6, 0.0], radius=0.3),
        Box("box", center=[5.5, 4.5, 0.0], size=[0.5, 0.8, 0.6], rpy=[0.0, 0.0, 0.4]),
        Capsule("capsule", center=[0.5, 1.0, 0.0], axis=[1, 1, 0], length=0.8, radius=0.2),
        HalfSpace("wall", normal=[0.0, -1.0, 0.0], offset=-5.0),
    ]


def moved(obstacle, k: int, velocity: np.ndarray):
    """``obstacle`` moved k times by SHIFT (a half-space along its normal), turned k times by TURN where it has an
    orientation (a box's rpy, a capsule's or cylinder's axis), with ``velocity`` [m/s]."""
    dim = 2 if isinstance(obstacle, Circle) else 3
    change: dict = {"velocity": velocity[:dim]}
    if isinstance(obstacle, HalfSpace):
        change["offset"] = obstacle.offset + k * float(obstacle.normal @ SHIFT)
    else:
        change["center"] = obstacle.center + k * SHIFT[:dim]
    if isinstance(obstacle, Box):
        change["rpy"] = obstacle.rpy + k * TURN * np.array([1.0, -0.5, 2.0])
    if isinstance(obstacle, Capsule):
        change["axis"] = pin.rpy.rpyToMatrix(k * TURN, 0.0, k * TURN) @ obstacle.axis
    return dataclasses.replace(obstacle, **change)


#: the obstacles' velocity at the k-th move [m/s]
VELOCITIES = {
    "at rest": lambda k: np.zeros(3),
    "constant velocity": lambda k: VELOCITY,
    "changing velocity": lambda k: (k - 1) * VELOCITY,  # at rest first, then faster at every move
}


def cold_start(damper: VelocityDamper) -> None:
    """coal's next queries start from its default GJK guess, whatever the damper measured before (module doc)."""
    for name in ("_gdata", "_sparse_gdata"):  # the DistanceSet's pairs and the damper rows' (broad phase)
        gdata = getattr(damper.distances, name, None)
        for request in gdata.distanceRequests if gdata is not None else ():
            request.cached_gjk_guess = np.array([1.0, 0.0, 0.0])
            request.cached_support_func_guess = np.zeros(2, dtype=np.int32)


def rows(damper: VelocityDamper, state: KinematicState):
    """The damper's rows at ``state`` from coal's default GJK guess."""
    cold_start(damper)
    return damper.evaluate(state, DT)


def assert_same_rows(damper: VelocityDamper, reference: VelocityDamper, state: KinematicState) -> None:
    """Same row names, the same inactive rows and the same G and h to TOL."""
    a, b = rows(damper, state), rows(reference, state)
    assert a.names == b.names
    np.testing.assert_array_equal(np.isinf(a.h), np.isinf(b.h))
    np.testing.assert_allclose(a.h, b.h, rtol=0, atol=TOL)
    np.testing.assert_allclose(a.G, b.G, rtol=0, atol=TOL)


def follow_moves(robot: Robot, q0: np.ndarray, obstacles: list, velocity, moves: int = 3, **kwargs) -> VelocityDamper:
    """A damper that follows ``moves`` moves of ``obstacles`` (the arm moving too, as in a loop) checked after each
    move against a damper built afresh on the moved obstacles; its row names are kept at every move."""
    settings = {**(PLANAR_SETTINGS if robot is PLANAR else PANDA), **kwargs}
    damper = VelocityDamper(robot, [moved(o, 0, velocity(0)) for o in obstacles], **settings)
    names, count = damper.names, len(damper.names)
    state = KinematicState(robot, q0)
    for k in range(1, moves + 1):
        rows(damper, state)  # a loop measures before the obstacles move again
        now = [moved(o, k, velocity(k)) for o in obstacles]
        damper.set_obstacles(now)
        assert damper.names is names and len(damper.names) == count  # the fast path kept the rows
        state.update(q0 + 0.02 * k)
        assert_same_rows(damper, VelocityDamper(robot, now, **settings), state)
    return damper


# --------------------------------------------------------------------------- the same obstacles, moved
@pytest.mark.parametrize("velocity", VELOCITIES.values(), ids=VELOCITIES.keys())
@pytest.mark.parametrize("index", range(6), ids=[o.name for o in panda_obstacles()])
def test_panda_collision_meshes_each_type(index, velocity):
    """coal on the Panda's convex hulls: one obstacle of each type (a sphere takes the direct sphere path)."""
    follow_moves(panda(), PANDA_Q, [panda_obstacles()[index]], velocity)


@pytest.mark.parametrize("velocity", VELOCITIES.values(), ids=VELOCITIES.keys())
def test_panda_collision_meshes_every_type_at_once(velocity):
    """Every type together: the broadphase's centres, radii and half-space offsets per obstacle."""
    follow_moves(panda(), PANDA_Q, panda_obstacles(), velocity)


def test_panda_two_spheres_on_the_sphere_path():
    """Two spheres: the direct path's per-sphere blocks and repeated centres."""
    spheres = [panda_obstacles()[0], Sphere("ball", center=HAND + np.array([0.12, 0.1, 0.05]), radius=0.04)]
    damper = follow_moves(panda(), PANDA_Q, spheres, VELOCITIES["changing velocity"])
    assert damper.distances._sphere_path and damper.distances._sp_single is None


def test_panda_with_self_pairs():
    """Self pairs (SRDF) after the obstacle pairs: their rows and safety distance stay in place."""
    damper = follow_moves(
        panda(), PANDA_Q, panda_obstacles()[:2], VELOCITIES["constant velocity"], self_collision=True, srdf=panda_srdf()
    )
    assert damper.distances.self_pairs


@pytest.mark.parametrize("velocity", [VELOCITIES["at rest"], VELOCITIES["changing velocity"]], ids=["rest", "moving"])
def test_panda_link_segments_every_type(velocity):
    """The Panda without collision geometry: its link segments, measured per obstacle type."""
    robot = dataclasses.replace(panda(), collision_model=None)
    for obstacle in panda_obstacles():
        follow_moves(robot, PANDA_Q, [obstacle], velocity, moves=2)
    follow_moves(robot, PANDA_Q, panda_obstacles(), velocity, moves=2)


@pytest.mark.parametrize("velocity", VELOCITIES.values(), ids=VELOCITIES.keys())
def test_planar_arm_round_obstacles(velocity):
    """Circles and spheres on the planar arm: the vectorised pairs (compiled when the kernel is built)."""
    damper = follow_moves(PLANAR, PLANAR_Q, planar_obstacles()[:2], velocity)
    assert damper._fast is not None


@pytest.mark.parametrize("velocity", [VELOCITIES["at rest"], VELOCITIES["changing velocity"]], ids=["rest", "moving"])
def test_planar_arm_every_type(velocity):
    """Boxes, capsules and half-spaces beside circles on the planar arm: the distance model's own evaluation."""
    for obstacle in planar_obstacles()[2:]:
        follow_moves(PLANAR, PLANAR_Q, [obstacle], velocity, moves=2)
    damper = follow_moves(PLANAR, PLANAR_Q, planar_obstacles(), velocity)
    assert damper._fast is None


def test_a_move_keeps_the_speeds_current(caplog):
    """The speeds follow the moves: an obstacle that becomes fast (beyond d_infl − d_s per sample) warns."""
    sphere = panda_obstacles()[0]
    damper = VelocityDamper(panda(), [sphere], **PANDA)
    state = KinematicState(panda(), PANDA_Q)
    damper.evaluate(state, DT)
    fast = dataclasses.replace(sphere, velocity=[0.0, -40.0, 0.0])  # 0.4 m per sample
    damper.set_obstacles([fast])
    with caplog.at_level("WARNING", logger="qpik.constraints.damper"):
        damper.evaluate(state, DT)
    assert "'sphere' moves 0.4 m per sample" in caplog.text


# --------------------------------------------------------------------------- other obstacles: the full rebuild
def other_obstacles(obstacles: list) -> dict[str, list]:
    """Obstacle sets that are not the same obstacles moved: rebuilt, not re-placed."""
    first = obstacles[0]
    bigger = dataclasses.replace(first, radius=1.5 * first.radius)
    renamed = dataclasses.replace(first, name="renamed")
    center = np.zeros(3)
    center[: len(first.center)] = first.center
    boxed = Box(first.name, center=center, size=[0.1, 0.1, 0.1])
    return {
        "radius": [bigger, *obstacles[1:]],
        "name": [renamed, *obstacles[1:]],
        "type": [boxed, *obstacles[1:]],
        "added": [*obstacles, Sphere("extra", center=center + np.array([0.05, 0.05, 0.0]), radius=0.05)],
        "removed": obstacles[1:],
        "reordered": obstacles[::-1],
        "none": [],
    }


@pytest.mark.parametrize("change", other_obstacles(panda_obstacles()).keys())
@pytest.mark.parametrize(
    "robot, q0, obstacles",
    [(panda(), PANDA_Q, [panda_obstacles()[0], panda_obstacles()[2]]), (PLANAR, PLANAR_Q, planar_obstacles()[:2])],
    ids=["panda", "planar"],
)
def test_other_obstacles_rebuild_the_rows(robot, q0, obstacles, change):
    settings = PLANAR_SETTINGS if robot is PLANAR else PANDA
    state = KinematicState(robot, q0)
    damper = VelocityDamper(robot, obstacles, **settings)
    rows(damper, state)
    other = other_obstacles(obstacles)[change]
    damper.set_obstacles(other)
    reference = VelocityDamper(robot, other, **settings)
    assert_same_rows(damper, reference, state)
    assert len(damper.last_d) == len(damper.names)
    assert {n.split("/")[-1] for n in damper.names} == {o.name for o in other}
    # and back to moving: the rebuilt damper takes the fast path again
    names = damper.names
    again = [moved(o, 1, VELOCITY) for o in other]
    damper.set_obstacles(again)
    assert damper.names is names
    assert_same_rows(damper, VelocityDamper(robot, again, **settings), state)


# --------------------------------------------------------------------------- the key
def test_shape_key_ignores_the_pose_and_velocity_only():
    for o in panda_obstacles():
        assert moved(o, 2, VELOCITY).shape_key == o.shape_key
        assert dataclasses.replace(o, name="other").shape_key != o.shape_key
    sphere, box, capsule, _, wall, column = panda_obstacles()
    assert dataclasses.replace(sphere, radius=0.06).shape_key != sphere.shape_key
    assert dataclasses.replace(box, size=[0.08, 0.2, 0.11]).shape_key != box.shape_key
    assert dataclasses.replace(capsule, length=0.3).shape_key != capsule.shape_key
    assert Cylinder(**{f.name: getattr(capsule, f.name) for f in dataclasses.fields(capsule)}).shape_key != (
        capsule.shape_key
    )
    assert dataclasses.replace(wall, normal=[0.0, 0.0, 1.0]).shape_key != wall.shape_key
    assert Sphere("column", center=[0.45, 0.25, 0.0], radius=0.05).shape_key != column.shape_key
