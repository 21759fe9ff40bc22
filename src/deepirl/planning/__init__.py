"""Planning on an MDP: soft and hard value iteration, policy evaluation and iteration, state visitation.

Every solver is a pure function of ``(mdp, reward, ...)``, jitted, and loops with ``lax.while_loop``
until the update meets its stopping rule (:data:`RULES`; docs/conventions.md, "Stopping rules": soft
values absolute in nats, visitations relative to their mass, reward-scaled values relative to their
largest entry). Solvers return how many sweeps they used and whether they converged; called eagerly,
they also warn (:class:`~deepirl.NotConvergedWarning`) when they did not.

The modules, one idea each:

* :mod:`~deepirl.planning.fixed_point` — the stopping rules and default tolerances, plain iteration
  and Anderson acceleration (used on problems of up to ``ANDERSON_MAX_STATES`` states);
* :mod:`~deepirl.planning.values` — soft and hard value iteration, policy evaluation and exact
  policy iteration;
* :mod:`~deepirl.planning.visitation` — the discounted state visitation;
* :mod:`~deepirl.planning.goal` — the goal-conditioned planner, the paper's Algorithms 2 and 3, on
  any tabular MDP and on grid maps (the own-data model's);
* :mod:`~deepirl.planning.common` — the result types, input checks and the per-action pieces of a
  sweep they share.

The ``solve_*`` functions of the solver modules are the solves on checked inputs, for code that
traces them inside its own jitted function (the MaxEnt gradient, NPB-FIRL's likelihood).
"""

from __future__ import annotations

from ..errors import NotConvergedWarning
from .common import HardSolution, SoftSolution, Visitation
from .fixed_point import DEFAULT_MAX_ITER, HARD_VALUE_TOL, VALUE_TOL, VISITATION_TOL
from .goal import expected_visitation, goal_policy_propagation, goal_soft_value_iteration, goal_values
from .values import (
    policy_evaluation,
    policy_iteration,
    soft_value_iteration,
    value_iteration,
)
from .visitation import state_visitation

__all__ = [
    "SoftSolution",
    "HardSolution",
    "Visitation",
    "NotConvergedWarning",
    "soft_value_iteration",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "state_visitation",
    "goal_soft_value_iteration",
    "goal_policy_propagation",
    "goal_values",
    "expected_visitation",
    "DEFAULT_MAX_ITER",
    "VALUE_TOL",
    "VISITATION_TOL",
    "HARD_VALUE_TOL",
]
