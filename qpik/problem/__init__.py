"""Problems: tasks and constraints in priority levels, solved once per control cycle.

- :class:`Level`: the tasks and constraints of one priority level.
- :class:`Problem`: the levels, laid out once; ``solve(state, dt)`` → :class:`qpik.result.StepResult`.
- :class:`LevelQP`: what a level hands the QP solver (``Problem.inspect``).
- :class:`HorizonProblem`: one level planned over the next N samples (receding horizon), its first step sent.
"""

from qpik.problem.cascade import LevelQP
from qpik.problem.horizon import HorizonProblem
from qpik.problem.level import Level
from qpik.problem.problem import Problem

__all__ = ["HorizonProblem", "Level", "LevelQP", "Problem"]
