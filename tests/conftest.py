"""Shared fixtures: the paper scene and its kinematic state at θ0."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.scenarios import load_scenario
from qpik.state import KinematicState


@pytest.fixture(scope="session")
def paper():
    """The built-in paper scene (G1)."""
    return load_scenario("paper")


@pytest.fixture
def paper_state(paper):
    """Kinematic state of the paper's arm at θ0."""
    return KinematicState(paper.robot, paper.q0)


@pytest.fixture
def rng():
    """A seeded random generator."""
    return np.random.default_rng(20261214)
