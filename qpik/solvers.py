"""QP solver layer (placeholder listing until the native paths land)."""

from __future__ import annotations


def solver_table() -> list[str]:
    """One line per QP backend qpsolvers finds."""
    import qpsolvers

    return [f"{name:12s} installed (qpsolvers)" for name in sorted(qpsolvers.available_solvers)]
