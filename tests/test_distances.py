"""Distances robot↔obstacle: THEORY §5 values, witness conventions and finite-difference gradients."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.distances import DistanceModel
from qpik.exceptions import InputError
from qpik.geometry import Circle, Sphere
from qpik.state import KinematicState


def test_control_point_distances_match_theory(paper, paper_state):
    ds = paper.control_point_distances().evaluate(paper_state)
    np.testing.assert_allclose(ds.d, [1.828427, 1.0], atol=1e-6)
    np.testing.assert_allclose(ds.rows[0], [-3.346065, -1.931852, 0, 0], atol=1e-6)
    np.testing.assert_allclose(ds.rows[1], [-3, -3, -2, 0], atol=1e-6)


def test_link_distances_at_theta0(paper, paper_state):
    ds = paper.link_distances().evaluate(paper_state)
    assert ds.names == ("link1/circle0", "link2/circle0", "link3/circle0", "link4/circle0")
    # link4 runs from J4 (clearance 1) to M_E (clearance 1): its closest point is inside the segment
    assert ds.d[3] == pytest.approx(np.sqrt(3) - 1)
    assert ds.min() == pytest.approx(np.sqrt(3) - 1)
    np.testing.assert_allclose(np.linalg.norm(ds.normal, axis=1), 1.0)


def test_witness_points_and_normal_convention(paper, paper_state):
    ds = paper.link_distances().evaluate(paper_state)
    c = np.array([2 * np.sqrt(3), 2, 0])
    for k in range(len(ds)):
        # obstacle witness on the circle, normal from obstacle to robot, d = n·(p_robot − p_obstacle)
        assert np.linalg.norm(ds.p_obstacle[k] - c) == pytest.approx(1.0)
        assert ds.normal[k] @ (ds.p_robot[k] - ds.p_obstacle[k]) == pytest.approx(ds.d[k])


def _fd_rows(model, state, q, eps=1e-6):
    cols = []
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = eps
        state.update(q + dq)
        plus = model.evaluate(state, with_rows=False).d
        state.update(q - dq)
        minus = model.evaluate(state, with_rows=False).d
        cols.append((plus - minus) / (2 * eps))
    state.update(q)
    return np.array(cols).T


@pytest.mark.parametrize("which", ["links", "control_points"])
def test_distance_rows_match_finite_differences(paper, rng, which):
    model = paper.link_distances() if which == "links" else paper.control_point_distances()
    state = KinematicState(paper.robot)
    checked = 0
    for _ in range(20):
        q = paper.q0 + rng.normal(0, 0.6, 4)
        state.update(q)
        ds = model.evaluate(state)
        fd = _fd_rows(model, state, q)
        # skip configurations where a closest point sits at a segment end switching (non-smooth)
        ok = np.all(np.abs(ds.d) > 1e-3)
        if ok:
            np.testing.assert_allclose(ds.rows, fd, atol=1e-5)
            checked += 1
    assert checked >= 10


def test_sphere_segment_distance_and_gradient(paper, rng):
    sphere = Sphere("s", center=(3.0, 3.0, 0.5), radius=0.4)
    model = DistanceModel(paper.links, [sphere])
    state = KinematicState(paper.robot)
    q = paper.q0 + rng.normal(0, 0.3, 4)
    state.update(q)
    ds = model.evaluate(state)
    # a brute-force distance over points sampled on each segment
    a, b = model.world_segments(state)
    s = np.linspace(0, 1, 20001)[:, None]
    for k in range(len(a)):
        pts = a[k] + s * (b[k] - a[k])
        brute = np.linalg.norm(pts - sphere.center, axis=1).min() - sphere.radius
        assert ds.d[k] == pytest.approx(brute, abs=1e-6)
    np.testing.assert_allclose(ds.rows, _fd_rows(model, state, q), atol=1e-5)


def test_distance_is_negative_inside():
    circle = Circle("c", center=(0, 0), radius=1.0)
    p = np.array([[0.5, 0.0, 0.0]])
    res = circle.segment_distance(p, p)
    assert res.d[0] == pytest.approx(-0.5)
    np.testing.assert_allclose(res.normal[0], [1, 0, 0])
    np.testing.assert_allclose(res.p_obstacle[0], [1, 0, 0])


def test_circle_ignores_z():
    circle = Circle("c", center=(0, 0), radius=1.0)
    a = np.array([[2.0, 0.0, 5.0]])
    assert circle.segment_distance(a, a).d[0] == pytest.approx(1.0)


def test_moved_obstacle():
    c = Circle("c", center=(1, 2), radius=0.5, velocity=(0.1, 0))
    m = c.moved(np.array([0.01, 0.0, 0.0]))
    np.testing.assert_allclose(m.center, [1.01, 2])
    assert m.radius == 0.5 and m.name == "c"


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"center": (0, 0), "radius": -1.0}, "radius must be a positive"),
        ({"center": (0, 0), "radius": 0.0}, "radius must be a positive"),
        ({"center": (np.nan, 0), "radius": 1.0}, "center must be finite"),
        ({"center": (0, 0, 0), "radius": 1.0}, "center must have 2 entries"),
        ({"center": (0, 0), "radius": "big"}, "radius must be a number"),
    ],
)
def test_circle_validation(kwargs, message):
    with pytest.raises(InputError, match=message):
        Circle("c", **kwargs)
