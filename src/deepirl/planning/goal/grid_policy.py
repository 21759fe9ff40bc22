"""The goal-conditioned soft policy on grid maps and the forecast's expected visits (SPEC §14;
[DIRL] Algorithm 3). The values they are built on, and the model, are
:mod:`~deepirl.planning.goal.grid_values`' (its doc: the Bellman equation, the stopping and
divergence rules, the wandering start); a policy is ``log pi(a|s) = r(s) + gamma V(next(s, a)) - V(s)``.
The likelihood of paths and its gradient, which the own-data fit maximises, are
:mod:`deepirl.navigation.path_likelihood`'s.

Visitation stopping rule
    :func:`propagate` sums pushes ``E_i`` until ``sum |E_i| <= tol max(sum |source|, tiny)``, at
    most ``max_iter`` pushes.

The loops are written as the values' are (elementwise over the ``K`` shifted arrays), the float
dtype follows the reward's, and the inputs are checked by :mod:`~deepirl.planning.goal.grid_checks`, so
every function can be traced, jitted and vmapped.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ...errors import InputError
from .grid_moves import check_connectivity, moves
from .grid_sweeps import mass_push, take
from .grid_checks import check_cell, check_map, check_solve_settings
from .grid_values import goal_mask, resolve_solver, solve_values

__all__ = [
    "LikelihoodStatus",
    "log_policy",
    "propagate",
    "expected_visitation",
    "goal_policy",
    "policy_of_values",
    "solve_propagation",
]


class LikelihoodStatus(NamedTuple):
    """The value solve behind a likelihood: ``converged``, ``diverged``, ``sweeps``."""

    converged: jax.Array
    diverged: jax.Array
    sweeps: jax.Array


def _log_policy_list(reward, values, valid, goal, deltas, discount):
    ninf = jnp.array(-jnp.inf, values.dtype)
    finite = valid & jnp.isfinite(values)
    v_here = jnp.where(finite, values, 0.0)
    out = []
    for dr, dc in deltas:
        nxt = take(values, dr, dc, ninf)
        ok = finite & jnp.isfinite(nxt) & take(valid, dr, dc, False)
        lp = jnp.where(ok, reward + discount * jnp.where(ok, nxt, 0.0) - v_here, ninf)
        if goal is not None:
            lp = jnp.where(goal_mask(values.shape, goal), ninf, lp)
        out.append(lp)
    return out


@functools.partial(jax.jit, static_argnames=("connectivity", "discount", "normalise"))
def policy_of_values(reward, values, valid, goal, *, connectivity, discount, normalise=False):
    """:func:`log_policy` on checked inputs, for code that traces it in its own jitted function;
    ``normalise`` makes each cell's moves sum to one (for values stopped short of the fixed point)."""
    lp = jnp.stack(_log_policy_list(reward, values, valid, goal, moves(connectivity), discount))
    if not normalise:
        return lp
    # Where the values have not converged (value_stop="paths" leaves far cells short of their fixed
    # point) the moves' probabilities need not sum to one; the adjoint then grows without bound
    # (sums up to 1e16 were seen). Normalised per cell, the policy is a proper one everywhere.
    total = jax.scipy.special.logsumexp(lp, axis=0)
    return jnp.where(jnp.isfinite(total), lp - jnp.where(jnp.isfinite(total), total, 0.0), lp)



def log_policy(reward, values, valid, *, connectivity: int = 8, discount: float = 0.99, goal=None) -> jax.Array:
    """``log pi(a|s)`` as ``[K, H, W]`` (K moves in :func:`moves` order). ``-inf`` for moves that do not
    exist and in cells of value ``-inf``; with ``goal`` given, also in the goal (absorbing). Without
    it the goal's row is ``r(g) + gamma V(next)`` and means nothing."""
    connectivity = check_connectivity(connectivity)
    reward, valid = check_map(reward, valid)
    values = jnp.asarray(values, reward.dtype)
    if values.shape != reward.shape:
        raise InputError(f"values must have the reward's shape {tuple(reward.shape)}, got {tuple(values.shape)}")
    if goal is not None:
        goal = check_cell(goal, valid, "goal")
    return jnp.stack(_log_policy_list(reward, values, valid, goal, moves(connectivity), float(discount)))


@functools.partial(jax.jit, static_argnames=("connectivity", "discount", "tol", "max_iter"))
def solve_propagation(log_pi, valid, source, goal, *, connectivity, discount, tol, max_iter):
    """``(sum_i E_i, converged)`` (:func:`propagate` on checked inputs): the pushes summed, stopping
    on the last push (the partial sum's residual)."""
    deltas = moves(connectivity)
    dtype = log_pi.dtype
    probs = [jnp.exp(log_pi[k]) for k in range(len(deltas))]
    drop = goal_mask(valid.shape, goal) | ~valid
    zero = jnp.zeros((), dtype)
    e0 = jnp.where(drop, zero, source.astype(dtype))
    thr = tol * jnp.maximum(jnp.sum(jnp.abs(source.astype(dtype))), jnp.finfo(dtype).tiny)

    def cond(carry):
        _, _, i, done = carry
        return (~done) & (i < max_iter)

    def body(carry):
        last, total, i, _ = carry
        new = mass_push(probs, last, drop, deltas, discount)
        return new, total + new, i + 1, jnp.sum(jnp.abs(new)) <= thr

    init = (e0, e0, jnp.array(0, jnp.int32), jnp.sum(jnp.abs(e0)) <= thr)
    _, total, _, done = jax.lax.while_loop(cond, body, init)
    return total, done


def propagate(
    log_pi,
    valid,
    source,
    goal,
    *,
    connectivity: int = 8,
    discount: float = 1.0,
    tol: float = 1e-6,
    max_iter: int = 10_000,
):
    """``sum_i E_i`` with ``E_0 = source`` (goal and invalid entries zeroed) and
    ``E_{i+1}(s') = discount sum_{s,a: next(s,a)=s'} pi(a|s) E_i(s)``, goal zeroed after each push.
    Stops when ``sum |E_i| <= tol max(sum |source|, tiny)``. Returns ``(total [H, W], converged)``."""
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = check_solve_settings(discount, tol, max_iter)
    log_pi = jnp.asarray(log_pi)
    valid = jnp.asarray(valid).astype(bool)
    k = len(moves(connectivity))
    if log_pi.ndim != 3 or log_pi.shape[0] != k or log_pi.shape[1:] != valid.shape:
        raise InputError(f"log_pi must be [K={k}, H, W] with [H, W] = {tuple(valid.shape)}, got {tuple(log_pi.shape)}")
    if not jnp.issubdtype(log_pi.dtype, jnp.floating):
        log_pi = log_pi.astype(jnp.result_type(float))
    source = jnp.asarray(source)
    if source.shape != valid.shape:
        raise InputError(f"source must have the map's shape {tuple(valid.shape)}, got {tuple(source.shape)}")
    goal = check_cell(goal, valid, "goal")
    return solve_propagation(
        log_pi, valid, source, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter
    )


def expected_visitation(
    reward,
    valid,
    start,
    goal,
    *,
    connectivity: int = 8,
    discount: float = 0.99,
    tol: float = 1e-6,
    max_iter: int = 10_000,
    visitation_tol: float = 1e-6,
    solver: str = "auto",
):
    """The forecast distribution: expected visits ``E[mu](s)`` of the cells before reaching the goal
    (Algorithm 3), for the policy of ``discount``'s values, from one-hot(``start``). The visits are
    propagated with discount 1 (they count visits, whatever the planning discount), the goal
    absorbing. Returns ``(visits [H, W], status)`` with ``status`` a :class:`LikelihoodStatus` of the
    value solve whose ``converged`` also requires the propagation to have converged. Normalise
    (divide by the sum) for display.

    Args:
        reward: float ``[H, W]``, ``-cost``, collected in the cell left.
        valid: bool ``[H, W]``, the cells inside the map.
        start, goal: cells ``(row, col)``, valid.
        connectivity: 8 or 4 neighbours per move.
        discount: gamma of the values, in (0, 1].
        tol, max_iter: the value solve's tolerance (nats) and sweep cap (also the propagation's push cap).
        visitation_tol: the propagation's stopping rule (relative mass; module doc).
        solver: ``fast-sweeping``, ``jacobi`` or ``auto`` (:func:`~deepirl.planning.goal.grid_values.resolve_solver`).
    """
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = check_solve_settings(discount, tol, max_iter)
    check_solve_settings(1.0, visitation_tol, max_iter, "visitation_tol")
    reward, valid = check_map(reward, valid)
    goal = check_cell(goal, valid, "goal")
    start = check_cell(start, valid, "start")
    solver = resolve_solver(solver)
    sol = solve_values(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                 solver=solver)
    lp = policy_of_values(reward, sol.values, valid, goal, connectivity=connectivity, discount=discount)
    source = goal_mask(reward.shape, start).astype(reward.dtype)
    visits, done = solve_propagation(
        lp, valid, source, goal, connectivity=connectivity, discount=1.0, tol=visitation_tol, max_iter=max_iter
    )
    return visits, LikelihoodStatus(sol.converged & done, sol.diverged, sol.sweeps)



def goal_policy(reward, valid, goal, *, connectivity: int = 8, discount: float = 0.99, tol: float = 1e-6,
                max_iter: int = 10_000, solver: str = "auto"):
    """``(log_pi [K, H, W], GoalSolution)``: the goal-conditioned soft policy (the goal absorbing: no
    move is taken there) from one value solve; what :mod:`deepirl.navigation.paths` walks."""
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = check_solve_settings(discount, tol, max_iter)
    reward, valid = check_map(reward, valid)
    goal = check_cell(goal, valid, "goal")
    sol = solve_values(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                 solver=resolve_solver(solver))
    return policy_of_values(reward, sol.values, valid, goal, connectivity=connectivity, discount=discount), sol
