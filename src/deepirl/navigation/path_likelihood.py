"""The likelihood of the paths of one goal on a grid map and its gradient: the objective the own-data
fit maximises (SPEC §14), built on the goal-conditioned planner's values and policy
(:mod:`deepirl.planning.goal`; its grid model, the Bellman equation and the stopping rules are
:mod:`~deepirl.planning.goal.grid_values`').

Likelihood of the paths of one goal (the key identity)
    A path ``s_0 .. s_T`` (ending in ``g``) has
    ``log P = sum_{t<T} log pi(a_t|s_t) = sum_{t<T} [r(s_t) + gamma V(s_{t+1}) - V(s_t)]``.
    Collect terms by cell: ``r(s)`` and ``-V(s)`` appear once per occurrence of ``s`` as some
    ``s_t`` with ``t < T`` (count ``left(s)``); ``gamma V(s)`` once per occurrence as ``s_t`` with
    ``t >= 1`` (count ``entered(s)``). Summed over the paths of one goal::

        LL = sum_s left(s) r(s) + sum_s (gamma entered(s) - left(s)) V(s)

    (``V(g) = 0`` removes the goal's term; products with zero coefficients are dropped, so ``0 *
    -inf`` never occurs; a path through a cell of value ``-inf`` gets ``LL = -inf``).

Gradient of the likelihood
    Differentiate the Bellman equation: ``dV(s)/dr(u) = [s = u] + gamma sum_a pi(a|s)
    dV(next(s, a))/dr(u)`` for ``s != g`` and ``dV(g)/dr = 0``, i.e. ``dV/dr = (I - gamma P)^-1``
    (``P`` the policy's moves with the goal's column dropped). With ``c = gamma entered - left``,
    ``dLL/dr = left + w`` where ``w^T = c^T (I - gamma P)^-1``, i.e. ``w = sum_n ((gamma P)^T)^n c``:
    the forward propagation ``w(s') = c(s') + gamma sum_{s,a: next(s,a)=s'} pi(a|s) w(s)`` with the
    goal absorbing (``w(g) := 0``, mass that arrives in the goal is dropped) — :func:`~deepirl.planning.goal.grid_policy.propagate`
    with source ``c``. For ``gamma = 1`` and one path, ``c = -onehot(s_0)`` off the goal, so the
    gradient is ``mu_path - E[mu]``, Algorithm 3's expected visitation from the start.

Stopping on the paths' cells (``value_stop="paths"``, opt-in)
    A likelihood reads the values of its paths' cells, and its gradient the policy there and where
    the adjoint's mass goes, mostly next to the paths. Cells far from the goal can take hundreds of
    sweeps more to converge (at ``gamma < 1`` they prefer wandering and converge at the rate
    ``gamma``) while barely contributing. This rule stops once no cell changed finiteness and, on two
    consecutive sweeps, every watched cell (:func:`watch_region`: the paths' cells and their
    neighbours) met the values' tolerance (two: 4-connected grids are bipartite). The values are then
    exact to the tolerance on the watched cells only; the far cells' policy need not sum to one, so
    the gradient's adjoint uses the policy normalised per cell (without it, sums of 1e16 made the
    adjoint blow up).

The loops are the planner's (elementwise over the ``K`` shifted arrays), the float dtype follows
the reward's, and the inputs are checked as the planner's are, so every function can be traced,
jitted and vmapped.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..errors import InputError
from ..planning.goal.grid_checks import check_cell, check_map, check_solve_settings, check_start
from ..planning.goal.grid_moves import check_connectivity, moves
from ..planning.goal.grid_policy import LikelihoodStatus, policy_of_values, solve_propagation
from ..planning.goal.grid_sweeps import take
from ..planning.goal.grid_values import resolve_solver, solve_values

__all__ = ["VALUE_STOPS", "watch_region", "goal_log_likelihood_and_status", "goal_log_likelihood"]


#: Which cells the value solve's stopping rule looks at (:func:`goal_log_likelihood_and_status`).
VALUE_STOPS = ("all", "paths")


def watch_region(left, entered, valid, connectivity: int = 8):
    """The cells a likelihood reads: those its paths visit and their neighbours (one move away)."""
    used = (left != 0) | (entered != 0)
    ring = [used] + [take(used, dr, dc, False) for dr, dc in moves(connectivity)]
    return functools.reduce(jnp.logical_or, ring) & valid


@functools.partial(jax.jit, static_argnames=("connectivity", "discount", "tol", "max_iter", "normalise"))
def _adjoint(reward, values, valid, goal, left, entered, *, connectivity, discount, tol, max_iter, normalise=False):
    """``left + w``: the gradient of the likelihood in ``reward`` (module doc)."""
    lp = policy_of_values(reward, values, valid, goal, connectivity=connectivity, discount=discount, normalise=normalise)
    c = discount * entered - left
    w, _ = solve_propagation(lp, valid, c, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter)
    return jnp.where(valid & jnp.isfinite(values), left + w, 0.0).astype(reward.dtype)


# ----------------------------------------------------------------------------------------------
# likelihood with its custom gradient


def _ll_from_values(reward, values, left, entered, discount):
    coef = discount * entered - left
    ll = jnp.sum(jnp.where(left != 0, left * reward, 0.0)) + jnp.sum(
        jnp.where(coef != 0, coef * jnp.where(coef != 0, values, 0.0), 0.0)
    )
    used = (left != 0) | (entered != 0)
    return jnp.where(jnp.any(used & ~jnp.isfinite(values)), -jnp.inf, ll)


def _ll_solve(reward, valid, goal, left, entered, start, connectivity, discount, tol, max_iter, stop):
    value_stop, solver = stop
    watch = None if value_stop == "all" else watch_region(left, entered, valid, connectivity)
    return solve_values(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                  solver=solver, watch=watch, start=start)


@functools.partial(jax.custom_vjp, nondiff_argnums=(6, 7, 8, 9, 10, 11))
def _ll_core(reward, valid, goal, left, entered, start, connectivity, discount, tol, max_iter, visitation_tol, stop):
    sol = _ll_solve(reward, valid, goal, left, entered, start, connectivity, discount, tol, max_iter, stop)
    ll = _ll_from_values(reward, sol.values, left, entered, discount)
    return ll, sol.converged, sol.diverged, sol.sweeps


def _ll_fwd(reward, valid, goal, left, entered, start, connectivity, discount, tol, max_iter, visitation_tol, stop):
    sol = _ll_solve(reward, valid, goal, left, entered, start, connectivity, discount, tol, max_iter, stop)
    ll = _ll_from_values(reward, sol.values, left, entered, discount)
    return (ll, sol.converged, sol.diverged, sol.sweeps), (reward, valid, goal, left, entered, start, sol.values)


def _ll_bwd(connectivity, discount, tol, max_iter, visitation_tol, stop, res, cts):
    value_stop, _ = stop  # the adjoint is propagated by Jacobi pushes whatever the value solver
    reward, valid, goal, left, entered, start, values = res
    g = cts[0]
    grad = _adjoint(
        reward,
        values,
        valid,
        goal,
        left,
        entered,
        connectivity=connectivity,
        discount=discount,
        tol=visitation_tol,
        max_iter=max_iter,
        normalise=value_stop != "all",
    )
    # the start only speeds the solve up: the values, and so the likelihood, do not depend on it
    no_start = None if start is None else jnp.zeros_like(start)
    return g * grad, None, None, jnp.zeros_like(left), jnp.zeros_like(entered), no_start


_ll_core.defvjp(_ll_fwd, _ll_bwd)


def goal_log_likelihood_and_status(
    reward,
    valid,
    goal,
    left,
    entered,
    *,
    connectivity: int = 8,
    discount: float = 0.99,
    tol: float = 1e-6,
    max_iter: int = 10_000,
    visitation_tol: float = 1e-6,
    value_stop: str = "all",
    solver: str = "auto",
    start=None,
):
    """``(ll, status)``: the summed log-likelihood of the paths of one goal given their counts
    ``left``/``entered`` (:func:`deepirl.navigation.paths.path_counts`; the paths must end in ``goal``), and the value solve's
    :class:`~deepirl.planning.goal.grid_policy.LikelihoodStatus`. ``ll`` is differentiable in ``reward`` (custom VJP: ``left + w``, the
    adjoint of the module doc, propagated to ``visitation_tol``); the counts are constants (zero
    cotangent). Use ``jax.grad(..., has_aux=True)`` to get the gradient and the status together.
    Works under ``jit`` and ``vmap`` over ``(reward, valid, goal, left, entered)``. ``value_stop``:
    ``"all"`` stops the value solve when every cell has converged; ``"paths"`` when the cells the
    paths visit and their neighbours have (module doc, "Stopping on the paths' cells"). ``solver``:
    the sweeps of the value solve (:func:`~deepirl.planning.goal.grid_values.resolve_solver`).
    ``start``: the map's :func:`~deepirl.planning.goal.grid_values.wander_values` (``discount < 1``),
    which the solve is raised to once every cell that reaches the goal is finite: the same
    likelihood, in fewer sweeps where cells lie beyond the discount's horizon
    (:mod:`~deepirl.planning.goal.grid_values`, "Starting from the wandering values")."""
    if value_stop not in VALUE_STOPS:
        raise InputError(f"value_stop must be one of {', '.join(VALUE_STOPS)}, got {value_stop!r}")
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = check_solve_settings(discount, tol, max_iter)
    check_solve_settings(1.0, visitation_tol, max_iter, "visitation_tol")
    reward, valid = check_map(reward, valid)
    goal = check_cell(goal, valid, "goal")
    left = jnp.asarray(left, reward.dtype)
    entered = jnp.asarray(entered, reward.dtype)
    for name, x in (("left", left), ("entered", entered)):
        if x.shape != reward.shape:
            raise InputError(f"{name} must have the reward's shape {tuple(reward.shape)}, got {tuple(x.shape)}")
    start = check_start(start, reward, discount)
    ll, converged, diverged, sweeps = _ll_core(
        reward, valid, goal, left, entered, start, connectivity, discount, tol, max_iter, float(visitation_tol),
        (value_stop, resolve_solver(solver)),
    )
    return ll, LikelihoodStatus(converged, diverged, sweeps)


def goal_log_likelihood(reward, valid, goal, left, entered, **settings):
    """The log-likelihood of :func:`goal_log_likelihood_and_status` without the status."""
    return goal_log_likelihood_and_status(reward, valid, goal, left, entered, **settings)[0]
