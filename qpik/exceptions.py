"""Errors raised by qpik.

Every error a user can cause derives from :class:`QpikError`; the command line turns these into one
line on stderr and exit status 2. Subclasses carry the data a caller needs to act on the error.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def closest(name: str, candidates: Iterable[str]) -> str | None:
    """The candidate closest to ``name`` (difflib ratio ≥ 0.5), or None; among equally close ones, one made of
    the same letters (two letters swapped: 'gmp' → 'gpm', not 'mpc'), then the last in order (difflib's)."""
    scored = []
    matcher = difflib.SequenceMatcher()
    matcher.set_seq2(name)
    for candidate in candidates:
        matcher.set_seq1(candidate)
        ratio = matcher.ratio()
        if ratio >= 0.5:
            scored.append((ratio, sorted(candidate) == sorted(name), candidate))
    return max(scored)[2] if scored else None


def suggestion(name: str, candidates: Iterable[str]) -> str:
    """A ' (did you mean X?)' suffix, or '' when nothing is close."""
    best = closest(name, candidates)
    return f" (did you mean {best!r}?)" if best else ""


class QpikError(Exception):
    """Root of every error qpik raises on purpose."""


class InputError(QpikError, ValueError):
    """A value given by the user is wrong: the message says what was received and what was expected."""


class RobotLoadError(InputError):
    """A robot description could not be loaded (missing file, malformed URDF, no movable joint)."""


class UnknownNameError(InputError):
    """A name (scenario, controller, solver, parameter, key) is not among the known ones."""

    def __init__(self, kind: str, name: str, known: Iterable[str]):
        self.kind = kind
        self.name = name
        self.known = sorted(known)
        super().__init__(f"unknown {kind} {name!r}{suggestion(name, self.known)}; known: {', '.join(self.known)}")


class FrameNotFound(UnknownNameError):
    """A frame name is not in the robot model; lists the frames that are."""

    def __init__(self, name: str, frames: Iterable[str]):
        super().__init__("frame", name, frames)


class ScenarioError(InputError):
    """A scenario (built-in or TOML file) is inconsistent or malformed."""


class SolverNotAvailable(QpikError):
    """A QP backend is not installed; names the package to install."""

    def __init__(self, solver: str, install: str):
        self.solver = solver
        self.install = install
        super().__init__(f"QP solver {solver!r} is not installed; install it with: pip install {install}")
