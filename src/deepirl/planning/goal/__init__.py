"""The goal-conditioned planner (SPEC §4.3 and §14; [DIRL] Algorithms 2 and 3): the soft values of
reaching a goal, the policy they give, and the expected visits before the goal is reached.

One planner, on the two ways a problem is written:

* **any tabular MDP** (:mod:`~deepirl.planning.goal.tabular`: :func:`goal_soft_value_iteration`,
  :func:`goal_policy_propagation`) — stochastic transitions and a horizon, the printed algorithms
  as SPEC §4.3 states them (no discount by default, ``V = -inf`` held as a huge finite stand-in);
* **grid maps** (the ``grid_*`` modules: :func:`goal_values`, :func:`goal_policy`,
  :func:`expected_visitation`) — deterministic moves to 8 or 4 neighbours (:mod:`.grid_moves`) on
  ``[H, W]`` arrays written elementwise over the shifted arrays, with fast sweeping
  (:mod:`.grid_sweeps`), the divergence certificate and the wandering start
  (:mod:`.grid_values`); the own-data model's planner, traced inside its fit.

Both iterate the same Bellman equation from ``V = -inf`` with the goal absorbing (``V(g) = 0``), and
on a map written as a tabular MDP they give the same values (tests/core/test_goal_planners_agree.py).
The grid form is the one a fit on maps traces: no ``[S, A, K]`` successor table, loops over the
shifted ``[H, W]`` arrays, sweeps in alternating directions. The likelihood of demonstrated paths and its
gradient, the own-data objective, are :mod:`deepirl.navigation.path_likelihood`'s.
"""

from __future__ import annotations

from .grid_moves import MOVES_8, moves
from .grid_policy import LikelihoodStatus, expected_visitation, goal_policy, log_policy, propagate
from .grid_sweeps import SOLVERS
from .grid_values import GoalSolution, check_solution, goal_values, resolve_solver, wander_values
from .tabular import goal_policy_propagation, goal_soft_value_iteration

__all__ = [
    "goal_soft_value_iteration",
    "goal_policy_propagation",
    "goal_values",
    "wander_values",
    "goal_policy",
    "log_policy",
    "expected_visitation",
    "propagate",
    "GoalSolution",
    "LikelihoodStatus",
    "check_solution",
    "resolve_solver",
    "SOLVERS",
    "MOVES_8",
    "moves",
]
