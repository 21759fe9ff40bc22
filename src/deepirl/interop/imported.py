"""An MDP imported from another library (:class:`ImportedMDP`), and what every import does: the
checks of its start distribution, rows and horizon, the state reward when there is one, the
:class:`~deepirl.mdp.TabularMDP`. The readers are :mod:`deepirl.interop.gymnasium` (toy-text
tables) and :mod:`deepirl.interop.seals` (tabular models).

Both sources describe a finite MDP exactly — Gymnasium's toy-text environments (FrozenLake,
CliffWalking, Taxi) as a transition table ``env.unwrapped.P``, seals' ``TabularModelPOMDP`` /
``TabularModelMDP`` as dense matrices — so an import is a change of conventions, not an
approximation. The conventions that differ (docs/interop.md):

* **terminal states.** Gymnasium flags *transitions* ``terminated``; deepirl marks *states* terminal
  (absorbing, value 0, their reward never collected). A state is terminal when entering it ends the
  episode; its row in the table is replaced by self-loops, since no action is ever taken there.
  seals models have no terminal states: their episodes end after ``horizon`` steps.
* **rewards.** The sources reward a transition ``R(s, a, s')``; deepirl collects a state reward
  ``r(s)`` in ``s`` before acting. The two agree only when ``R(s, a, s')`` depends on ``s`` alone, so
  :attr:`ImportedMDP.reward` is set then and ``None`` otherwise; :attr:`ImportedMDP.transition_reward`
  always keeps the source's reward.

Gymnasium is imported inside the functions that need it, never by ``import deepirl``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..errors import InputError
from ..mdp import ROW_SUM_TOL, TabularMDP

__all__ = ["ImportedMDP", "import_gymnasium", "discrete_size", "env_name", "checked_horizon", "state_reward", "build_mdp",
           "checked_start", "check_rows_sum_to_one"]

#: Two rewards of one state closer than this (relative to their size) count as equal.
REWARD_TOL = 1e-9


@dataclasses.dataclass(frozen=True, eq=False)
class ImportedMDP:
    """An MDP imported from another library, with what deepirl's :class:`TabularMDP` cannot hold.

    Attributes:
        mdp: the dynamics, start distribution, terminal states and discount.
        features: ``[S, D]`` float64 state features: one-hot, or a seals POMDP's observation matrix.
        reward: ``[S]`` state reward ``r(s)`` in deepirl's convention (collected in ``s`` before
            acting; 0 at terminal states), for evaluating a learned reward; ``None`` when the
            source's reward is not a function of the state it is collected in.
        transition_reward: ``[S, A, S]`` expected reward of each transition ``s -a-> s'`` as the
            source defines it (0 where the transition is impossible and out of terminal states).
        horizon: the episode length limit, or ``None`` for none known.
        name: the source's id (``env.spec.id``) or class name, for messages and reports.
    """

    mdp: TabularMDP
    features: np.ndarray
    reward: np.ndarray | None
    transition_reward: np.ndarray
    horizon: int | None
    name: str


# --- what every import does ----------------------------------------------------------------------


def import_gymnasium(caller: str) -> Any:
    """The ``gymnasium`` module, or an :class:`InputError` saying how to install it."""
    try:
        import gymnasium
    except ImportError:
        raise InputError(f"{caller} needs Gymnasium: pip install 'deepirl[gym]'") from None
    return gymnasium


def discrete_size(gymnasium: Any, space: Any, what: str, name: str) -> int:
    """The number of elements of a ``Discrete`` space starting at 0; anything else is an error.

    Observations and actions become state and action indices as they are, so a space must be
    ``Discrete(n)`` with ``start=0``.
    """
    if not isinstance(space, gymnasium.spaces.Discrete):
        raise InputError(
            f"{name}: the {what} space is {space!r} of type {type(space).__name__}, not Discrete: deepirl "
            f"needs a tabular environment, whose {what}s are indices 0..n-1"
        )
    if int(space.start) != 0:
        raise InputError(
            f"{name}: the {what} space {space!r} starts at {int(space.start)}; deepirl needs {what}s "
            "numbered from 0"
        )
    return int(space.n)


def env_name(env: Any) -> str:
    """``env.spec.id`` when the environment was made from the registry, else its class name."""
    spec = getattr(env, "spec", None)
    if getattr(spec, "id", None):
        return str(spec.id)
    return type(getattr(env, "unwrapped", env)).__name__


def checked_horizon(horizon: Any, name: str) -> int | None:
    if horizon is None:
        return None
    if isinstance(horizon, (bool, np.bool_)) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise InputError(f"{name}: horizon must be a positive number of steps or None, got {horizon!r}")
    return int(horizon)


def state_reward(transitions: np.ndarray, transition_reward: np.ndarray, terminal: np.ndarray) -> np.ndarray | None:
    """``r(s)`` when every possible transition out of each non-terminal ``s`` pays the same reward.

    deepirl collects ``r(s)`` in ``s`` before acting, so ``R(s, a, s') = r(s)`` for all possible
    ``(a, s')`` is the one case where the returns agree step by step. A reward for *entering*
    ``s'`` (FrozenLake's goal) has no such form: ``E[R | s, a]`` depends on the action, and shifting
    it onto ``s'`` would put it on terminal states, whose reward deepirl never collects.
    """
    possible = transitions > 0
    reward = np.zeros(transitions.shape[0])
    for s in np.flatnonzero(~terminal):
        values = transition_reward[s][possible[s]]
        if np.any(np.abs(values - values[0]) > REWARD_TOL * max(1.0, abs(values[0]))):
            return None
        reward[s] = values[0]
    return reward


def build_mdp(
    transitions: np.ndarray, *, discount: float, start: np.ndarray, terminal: np.ndarray, name: str, why_none: str
) -> TabularMDP:
    """The :class:`TabularMDP`, with the discount-1 refusal phrased for an imported environment."""
    if float(discount) == 1.0 and not terminal.any():
        raise InputError(
            f"{name}: a discount of 1 needs terminal states, and this MDP has none ({why_none}); deepirl's "
            "infinite-horizon solvers need a discount below 1 (e.g. discount=0.99); a finite horizon takes its own "
            "discount, which may be 1 (TrainConfig(horizon=..., horizon_discount=1.0))"
        )
    return TabularMDP.from_dense(transitions, discount=discount, start=start, terminal=terminal)


def checked_start(start: Any, num_states: int, name: str, attribute: str) -> np.ndarray:
    try:
        start = np.asarray(start, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: {attribute} is not an array of probabilities, got {type(start).__name__}") from None
    if start.shape != (num_states,):
        raise InputError(f"{name}: {attribute} has shape {start.shape}, expected ({num_states},), one probability per state")
    if not np.all(np.isfinite(start)) or np.any(start < 0) or abs(start.sum() - 1.0) > ROW_SUM_TOL:
        raise InputError(f"{name}: {attribute} is not a probability distribution (non-negative, summing to 1): {start}")
    return start


def check_rows_sum_to_one(row_sums: np.ndarray, name: str, table: str) -> None:
    bad = np.abs(row_sums - 1.0) > ROW_SUM_TOL
    if bad.any():
        s, a = (int(j) for j in np.argwhere(bad)[0])
        more = f" ({int(bad.sum())} state-action pairs in all)" if bad.sum() > 1 else ""
        raise InputError(
            f"{name}: the transition probabilities of (s={s}, a={a}) in {table} sum to {row_sums[s, a]:.9g}, "
            f"not 1{more}"
        )
