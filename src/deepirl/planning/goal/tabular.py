"""The paper's goal-conditioned planners (SPEC §4.3): soft value iteration towards a goal
(Algorithm 2) and the expected state visitation over a horizon (Algorithm 3, policy propagation).

Values start from ``-inf`` (held as a huge finite stand-in) and the goal is absorbing, so these
always iterate plainly (no Anderson acceleration).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ...errors import InputError
from ...mdp import MDP, is_concrete
from ..common import (
    SoftSolution,
    check_policy,
    check_reward,
    check_state_vector,
    soft_solution,
    soft_sweep,
    warn_if_not_converged,
    working_dtype,
)
from ..fixed_point import DEFAULT_MAX_ITER, VALUE_TOL, iterate_fixed_point

__all__ = ["goal_soft_value_iteration", "goal_policy_propagation"]


def _goal_mask(mdp: MDP, goal: Any) -> jax.Array:
    goal = jnp.asarray(goal)
    if goal.ndim == 0:
        if is_concrete(goal) and not 0 <= int(goal) < mdp.num_states:
            raise InputError(f"goal state {int(goal)} is outside 0..{mdp.num_states - 1}")
        return jnp.arange(mdp.num_states) == goal
    if goal.shape != (mdp.num_states,):
        raise InputError(f"goal must be a state index or a mask of shape ({mdp.num_states},), got {goal.shape}")
    return goal.astype(bool)


def _unreachable_value(dtype) -> tuple[float, float]:
    """A finite stand-in for V = -inf, and the level below which a value counts as -inf.

    Expected values mix successors with weights in [0, 1], and ``0 * -inf`` would be NaN; a huge
    finite value mixes safely. Any mixture with weight >= 1e-6 stays below ``-sqrt(max)``, far below
    any real value.
    """
    big = float(jnp.finfo(dtype).max)
    return -big / 16.0, -float(np.sqrt(big))


@functools.partial(jax.jit, static_argnames=("horizon", "max_iter"))
def _goal_soft_value_iteration(mdp, reward, goal, discount, init_value, tol, horizon, max_iter):
    dtype = working_dtype(mdp, reward)
    reward = reward.astype(dtype)
    discount = jnp.asarray(discount, dtype)
    absorbing = goal | mdp.terminal
    unreachable, threshold = _unreachable_value(dtype)
    init_value = jnp.asarray(init_value, dtype)
    init_value = jnp.where(jnp.isneginf(init_value), unreachable, init_value)
    v0 = jnp.where(absorbing, 0.0, init_value).astype(dtype)
    step = functools.partial(soft_sweep, mdp, reward, discount=discount, terminal=absorbing)
    if horizon is None:
        v, sweeps, converged = iterate_fixed_point(step, v0, tol, max_iter)
    else:
        # The final Q/V below is sweep number `horizon`.
        v = jax.lax.fori_loop(0, horizon - 1, lambda _, x: step(x), v0)
        sweeps, converged = jnp.asarray(horizon, jnp.int32), jnp.asarray(True)
    v = jnp.where(v < threshold, -jnp.inf, v)
    return soft_solution(mdp, reward, v, discount, absorbing, sweeps, converged)


def goal_soft_value_iteration(
    mdp: MDP,
    reward: jax.Array,
    goal: Any,
    *,
    discount: float = 1.0,
    horizon: int | None = None,
    init_value: float = -np.inf,
    tol: float = VALUE_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
) -> SoftSolution:
    """Goal-conditioned soft value iteration, the paper's Algorithm 2 (SPEC §4.3).

    Starts from ``V = init_value`` (the paper: ``-inf``) except ``V(goal) = 0``, keeps the goal
    absorbing with value 0, and iterates ``Q = r + discount · E_{s'} V(s')``, ``V = log Σ_a exp Q`` —
    ``horizon`` sweeps when given, else until ``max|ΔV| <= tol``. The printed algorithm has no
    discount: the default is 1. ``goal`` is a state index or a boolean mask ``[S]``.

    With ``init_value = -inf`` and deterministic moves, ``V(s)`` is the log-sum over action
    sequences that reach the goal (within ``horizon`` steps) of ``exp(Σ r)``. Because ``E V`` is an
    expectation, a state keeps ``V = -inf`` unless some action sequence reaches the goal with
    certainty, so with noisy moves start from ``init_value = 0`` instead. States left at
    ``V = -inf`` get a uniform policy.
    """
    reward = jnp.asarray(reward)
    check_reward(mdp, reward)
    if not 0.0 <= float(discount) <= 1.0:
        raise InputError(f"discount must lie in [0, 1], got {discount}")
    if horizon is not None and int(horizon) < 1:
        raise InputError(f"horizon must be a positive number of steps, got {horizon}")
    if np.isnan(init_value) or init_value == np.inf:
        raise InputError(f"init_value must be finite or -inf, got {init_value}")
    goal_mask = _goal_mask(mdp, goal)
    result = _goal_soft_value_iteration(mdp, reward, goal_mask, discount, init_value, tol, horizon, max_iter)
    warn_if_not_converged(result, "goal-conditioned soft value iteration")
    return result


@functools.partial(jax.jit, static_argnames=("horizon",))
def _goal_policy_propagation(mdp, policy, start, goal, horizon):
    dtype = working_dtype(mdp, policy, start)
    push = mdp.policy_push(policy.astype(dtype))  # built once, outside the scan
    absorbing = goal | mdp.terminal

    def step(carry, _):
        mu = jnp.where(absorbing, 0.0, carry)  # E_i[μ(goal)] = 0: mass at the goal stops
        return push(mu), mu

    _, per_step = jax.lax.scan(step, start.astype(dtype), None, length=horizon)
    return per_step.sum(axis=0)


def goal_policy_propagation(
    mdp: MDP, policy: jax.Array, start: Any, goal: Any, *, horizon: int
) -> jax.Array:
    """Expected state visitation over ``horizon`` steps, the paper's Algorithm 3 (SPEC §4.3).

    ``E_1 = start`` (a state index or a distribution ``[S]``); for ``i = 1..horizon``: zero the
    goal entry of ``E_i``, then ``E_{i+1}(s) = Σ_{s',a} P(s|s',a) π(a|s') E_i(s')``. Returns
    ``Σ_{i=1..horizon} E_i`` (goal entries zeroed): mass that reaches the goal is absorbed.
    """
    policy = jnp.asarray(policy)
    check_policy(mdp, policy)
    if int(horizon) < 1:
        raise InputError(f"horizon must be a positive number of steps, got {horizon}")
    start = jnp.asarray(start)
    if start.ndim == 0:
        if is_concrete(start) and not 0 <= int(start) < mdp.num_states:
            raise InputError(f"start state {int(start)} is outside 0..{mdp.num_states - 1}")
        start = (jnp.arange(mdp.num_states) == start).astype(policy.dtype)
    check_state_vector(mdp, start, "start")
    return _goal_policy_propagation(mdp, policy, start, _goal_mask(mdp, goal), int(horizon))
