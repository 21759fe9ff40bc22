"""The goal-conditioned soft policy on grid maps, the likelihood of paths and its gradient, and the
forecast's expected visits (SPEC §14; [DIRL] Algorithm 3). The values they are built on, and the
model, are :mod:`deepirl.navigation.value_solves`' (its doc: the Bellman equation, the stopping and
divergence rules, the wandering start); a policy is ``log pi(a|s) = r(s) + gamma V(next(s, a)) - V(s)``.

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
    goal absorbing (``w(g) := 0``, mass that arrives in the goal is dropped) — :func:`propagate`
    with source ``c``. For ``gamma = 1`` and one path, ``c = -onehot(s_0)`` off the goal, so the
    gradient is ``mu_path - E[mu]``, Algorithm 3's expected visitation from the start.

Stopping on the paths' cells (``value_stop="paths"``, opt-in)
    A likelihood reads the values of its paths' cells, and its gradient the policy there and where
    the adjoint's mass goes, mostly next to the paths. Cells far from the goal can take hundreds of
    sweeps more to converge (at ``gamma < 1`` they prefer wandering and converge at the rate
    ``gamma``) while barely contributing. This rule stops once no cell changed finiteness and, on two
    consecutive sweeps, every watched cell (:func:`~deepirl.navigation.value_solves.watch_region`: the paths' cells and their
    neighbours) met the values' tolerance (two: 4-connected grids are bipartite). The values are then
    exact to the tolerance on the watched cells only; the far cells' policy need not sum to one, so
    the gradient's adjoint uses the policy normalised per cell (without it, sums of 1e16 made the
    adjoint blow up).

Visitation stopping rule
    :func:`propagate` sums pushes ``E_i`` until ``sum |E_i| <= tol max(sum |source|, tiny)``, at
    most ``max_iter`` pushes.

The loops are written as the values' are (elementwise over the ``K`` shifted arrays), the float
dtype follows the reward's, and the inputs are checked by :mod:`deepirl.navigation.map_checks`, so
every function can be traced, jitted and vmapped.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..errors import InputError
from .moves import check_connectivity, moves
from .sweeps import mass_push, take
from .map_checks import check_cell, check_map, check_solve_settings, check_start
from .value_solves import VALUE_STOPS, goal_mask, resolve_solver, solve_values, watch_region

__all__ = [
    "LikelihoodStatus",
    "log_policy",
    "propagate",
    "expected_visitation",
    "goal_log_likelihood",
    "goal_log_likelihood_and_status",
    "goal_policy",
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
def _policy(reward, values, valid, goal, *, connectivity, discount, normalise=False):
    lp = jnp.stack(_log_policy_list(reward, values, valid, goal, moves(connectivity), discount))
    if not normalise:
        return lp
    # Where the values have not converged (value_stop="paths" leaves far cells short of their fixed
    # point) the moves' probabilities need not sum to one; the adjoint then grows without bound
    # (sums up to 1e16 were seen). Normalised per cell, the policy is a proper one everywhere.
    total = jax.scipy.special.logsumexp(lp, axis=0)
    return jnp.where(jnp.isfinite(total), lp - jnp.where(jnp.isfinite(total), total, 0.0), lp)


@functools.partial(jax.jit, static_argnames=("connectivity", "discount", "tol", "max_iter", "normalise"))
def _adjoint(reward, values, valid, goal, left, entered, *, connectivity, discount, tol, max_iter, normalise=False):
    """``left + w``: the gradient of the likelihood in ``reward`` (module doc)."""
    lp = _policy(reward, values, valid, goal, connectivity=connectivity, discount=discount, normalise=normalise)
    c = discount * entered - left
    w, _ = _propagate(lp, valid, c, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter)
    return jnp.where(valid & jnp.isfinite(values), left + w, 0.0).astype(reward.dtype)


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
def _propagate(log_pi, valid, source, goal, *, connectivity, discount, tol, max_iter):
    """``(sum_i E_i, converged)`` (:func:`propagate`): the pushes summed, stopping on the last push
    (the partial sum's residual)."""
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
    return _propagate(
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
        solver: ``fast-sweeping``, ``jacobi`` or ``auto`` (:func:`~deepirl.navigation.value_solves.resolve_solver`).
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
    lp = _policy(reward, sol.values, valid, goal, connectivity=connectivity, discount=discount)
    source = goal_mask(reward.shape, start).astype(reward.dtype)
    visits, done = _propagate(
        lp, valid, source, goal, connectivity=connectivity, discount=1.0, tol=visitation_tol, max_iter=max_iter
    )
    return visits, LikelihoodStatus(sol.converged & done, sol.diverged, sol.sweeps)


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
    :class:`LikelihoodStatus`. ``ll`` is differentiable in ``reward`` (custom VJP: ``left + w``, the
    adjoint of the module doc, propagated to ``visitation_tol``); the counts are constants (zero
    cotangent). Use ``jax.grad(..., has_aux=True)`` to get the gradient and the status together.
    Works under ``jit`` and ``vmap`` over ``(reward, valid, goal, left, entered)``. ``value_stop``:
    ``"all"`` stops the value solve when every cell has converged; ``"paths"`` when the cells the
    paths visit and their neighbours have (module doc, "Stopping on the paths' cells"). ``solver``:
    the sweeps of the value solve (:func:`resolve_solver`). ``start``: the map's
    :func:`wander_values` (``discount < 1``), which the solve is raised to once every cell that
    reaches the goal is finite: the same likelihood, in fewer sweeps where cells lie beyond the
    discount's horizon (module doc, "Starting from the wandering values")."""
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
    return _policy(reward, sol.values, valid, goal, connectivity=connectivity, discount=discount), sol
