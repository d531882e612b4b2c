"""How a preset follows its scenario's path: the clock ("trajectory") or a progress variable ("path").

``--set follow=path`` (qp and hqp) replaces the end-effector task by a :class:`qpik.tasks.PathTask` on the
scenario's path, stepped by its two-solve cycle; the run may then last up to ``budget`` × the path's
samples, and ends when the progress reaches the end. The other parameters are the path task's. gpm and ejm
keep tracking the clock: their step has no variable the progress could join (docs/theory.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from qpik.exceptions import InputError, UnknownNameError

FOLLOW_MODES = ("trajectory", "path")


@dataclass(frozen=True)
class FollowParams:
    """Parameters of path following (names as in the JSON's params when follow = "path").

    Attributes:
        follow: "trajectory" (the reference of sample k is the path's point k) or "path".
        lag_tolerance: predicted lag kept on the clock's step [m].
        contour_weight, lag_weight: w_c, w_l of the residual across and along the path [1].
        progress_weight: w_p, cost of progress given up relative to the lag it removes [1].
        catch_up: κ, most samples of progress per cycle when behind the schedule [samples].
        max_lag: most time the reference may fall behind the clock [s].
        budget: most cycles of a run, as a multiple of the path's samples [1].
    """

    follow: str = "trajectory"
    lag_tolerance: float = 1e-3
    contour_weight: float = 1.0
    lag_weight: float = 1.0
    progress_weight: float = 0.1
    catch_up: float = 2.0
    max_lag: float = 1.0
    budget: float = 2.0

    def validate(self) -> None:
        if self.follow not in FOLLOW_MODES:
            raise UnknownNameError("follow mode", self.follow, FOLLOW_MODES)
        for name in ("contour_weight", "lag_weight", "progress_weight"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.max_lag >= 0:
            raise InputError(f"max_lag must be ≥ 0 [s], got {self.max_lag}")
        if not self.lag_tolerance >= 0:
            raise InputError(f"lag_tolerance must be ≥ 0 [m], got {self.lag_tolerance}")
        if not self.catch_up >= 1:
            raise InputError(f"catch_up must be ≥ 1 [samples per cycle], got {self.catch_up}")
        if not 1 <= self.budget <= 100:
            raise InputError(f"budget must be in [1, 100] (a multiple of the path's samples), got {self.budget}")

    def path_params(self) -> dict[str, float]:
        """The keyword arguments of :class:`qpik.tasks.PathTask`."""
        return dict(
            contour_weight=self.contour_weight, lag_weight=self.lag_weight, progress_weight=self.progress_weight,
            catch_up=self.catch_up, lag_tolerance=self.lag_tolerance, max_lag=self.max_lag,
        )  # fmt: skip


#: the parameters of path following
FOLLOW_NAMES = frozenset(FollowParams.__dataclass_fields__)


def split_follow(values: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the controller's own parameters, the FollowParams ones) of ``values``."""
    own = {k: v for k, v in values.items() if k not in FOLLOW_NAMES}
    return own, {k: v for k, v in values.items() if k in FOLLOW_NAMES}


def clock_only(controller: str, key: str = "follow=path") -> InputError:
    """The error for path following asked of a controller that tracks the clock."""
    return InputError(
        f"controller {controller!r} tracks the clock; {key} (path following) needs a QP preset (qp, hqp), "
        "whose step has room for the progress variable"
    )


def check_path_following(controller: str, follows_paths: bool, params: Any) -> None:
    """Refuse follow=path where it cannot run: a controller that tracks the clock, or row ``weights`` (the path
    task weighs contour and lag).

    Raises:
        InputError: naming which.
    """
    if not follows_paths:
        raise clock_only(controller)
    if getattr(params, "weights", ()):
        raise InputError("weights do not apply with follow=path; the path task has contour_weight and lag_weight")
