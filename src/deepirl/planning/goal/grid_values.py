"""The goal-conditioned soft values on grid maps (SPEC §14; [DIRL] Algorithm 2): the value solve,
its stopping and divergence rules, and the goal-free (wandering) values that start it (the checks of
its inputs: :mod:`~deepirl.planning.goal.grid_checks`). The policy and the expected visits built on
these values are :mod:`~deepirl.planning.goal.grid_policy`'s; the likelihood of paths and its
gradient, :mod:`deepirl.navigation.path_likelihood`'s.

Model
-----
A map has ``H x W`` cells; ``valid`` (bool ``[H, W]``) marks the cells inside the map (False: the
padding of a smaller map inside a batch; such cells are never entered and have value ``-inf``). The
moves are :func:`~deepirl.planning.goal.grid_moves.moves` (8 or 4, deterministic, no "stay"); a move off the
array or into an invalid cell does not exist. ``reward`` (``[H, W]``, ``= -cost``) is collected in the
cell being left. For a goal ``g``::

    V(g) = 0                                                  (absorbing)
    V(s) = r(s) + log sum_{a in A(s)} exp(gamma V(next(s, a)))    for valid s != g

iterated from ``V = -inf`` (except the goal). Cells that cannot reach ``g`` stay ``-inf``. The policy
is ``log pi(a|s) = r(s) + gamma V(next(s, a)) - V(s)`` (``-inf`` for moves that do not exist, for
cells of value ``-inf`` and, when the goal is given, in the goal, where no move is taken).

Stopping rule of the values
    Sweep until ``|V_new - V| <= tol + 8 eps |V_new|`` in every cell finite in both iterates and no
    cell changed finiteness (a cell becoming finite counts as not converged); ``eps`` is the
    dtype's machine epsilon, so differences at rounding level (:data:`VALUE_ULPS` units in the last
    place) count as converged. At most
    ``max_iter`` sweeps; :class:`GoalSolution` reports ``converged`` and ``sweeps``.

Sweeps (``solver``)
    ``jacobi`` updates every cell from the previous iterate; ``fast-sweeping`` runs cycles of four
    Gauss–Seidel sweeps in alternating directions (:mod:`~deepirl.planning.goal.grid_sweeps`), judges each
    cycle by the stopping rule on its last sweep, and so rounds ``max_iter`` up to whole cycles of
    four sweeps. Both reach the same fixed point, and for ``gamma < 1`` the rule means the same for
    both: each sweep is a ``gamma``-contraction in the max norm, so a sweep that changed no value by
    more than ``delta`` leaves them within ``gamma delta / (1 - gamma)`` of the fixed point.
    ``auto`` (:func:`resolve_solver`) is fast sweeping on the CPU, Jacobi elsewhere.

Starting from the wandering values (``start``, ``discount < 1``)
    Beyond the discount's horizon (``~1 / (1 - gamma)`` moves) a goal barely moves a cell's value:
    it is close to the goal-free value ``W`` (:func:`wander_values`), which every solve from ``-inf``
    approaches only at the discount's rate. With ``start = W`` the solve runs from ``-inf`` as usual
    until a step changes no cell's finiteness (then exactly the cells that reach the goal are
    finite), raises every finite value to ``max(V, W)``, and goes on to the stopping rule (a step
    that raised the values never counts as converged). For ``gamma < 1`` the update is a
    ``gamma``-contraction on the cells that reach the goal, so it converges to the same fixed point
    from any finite start there, under the same stopping rule and bound. (``max``: both the cold
    iterate and ``W`` are below the fixed point when costs exceed the moves' entropy, and the larger
    is the closer; otherwise it is merely a start.)

Divergence rule (``diverged``)
    ``diverged`` is set when a value is NaN or ``+inf``, and — for ``discount == 1`` only, since
    for ``gamma < 1`` the update is a ``gamma``-contraction and the values are bounded — when a
    certificate of an infinite path partition function appears. With ``gamma = 1`` and
    ``Z_i = exp(V_i)``, the iterates are the partial sums ``Z_{i+1} = b + A Z_i`` (``A >= 0`` the
    move matrix weighted by ``exp(r)``, goal removed), so the increments ``D_i = Z_{i+1} - Z_i =
    A^i b >= 0`` (the weight of the paths of exactly ``i + 1`` moves). If ``D_{i+2} >= D_i`` in
    every cell then ``D_{i+2k} >= D_i`` for all ``k`` (``A^2`` is monotone) and ``sum_i D_i``
    diverges: the fixed point is ``+inf``. Two sweeps apart rather than one because 4-connected
    grids are bipartite (increments alternate between the two colours of the chessboard). The
    test is done in log space with a margin, ``log D_{i+2} >= log D_i + 0.01`` in every cell where
    ``D_i > 0``; a cell whose increment is too small to be resolved in the dtype
    (``0 < dV <= 1024 eps max(1, |V|)``, or a negative one) makes the test fail, so rounding
    cannot raise the flag. Under fast sweeping the same test is made on whole cycles (a cycle is
    also an affine map ``Z -> C Z + b_C`` with ``C >= 0``, so ``D_{j+1} = C D_j``), two cycles apart;
    ``C`` has a spectral radius above 1 exactly when ``A`` has (Stein–Rosenberg). It certifies a
    spectral radius ``>= exp(0.005)`` (of ``A``, or of ``C``); a map that diverges
    more slowly runs to ``max_iter`` and reports not converged instead. Typical cause: ``gamma = 1``
    with costs below the moves' entropy ``log K``. :func:`check_solution` turns the flag into
    :class:`~deepirl.errors.DivergedError`.

The hot loops are written elementwise over the ``K`` shifted ``[H, W]`` arrays (pad with the
neutral value and slice), not by stacking into one ``[K, H, W]`` array. Float dtype follows the
reward's. Input checks (:class:`~deepirl.errors.InputError`) run only on concrete values, so every
function can be traced, jitted and vmapped.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...errors import DivergedError, InputError
from .grid_checks import check_cell, check_map, check_solve_settings, check_start
from .grid_moves import check_connectivity, moves
from .grid_sweeps import CYCLE, SOLVERS, take, value_cycle, value_sweep

__all__ = [
    "GoalSolution",
    "goal_values",
    "wander_values",
    "solve_values",
    "check_solution",
    "goal_mask",
    "resolve_solver",
    "SOLVERS",
]


#: Changes of a few units in the last place count as converged (the stopping rule's ``ULPS eps |V|``):
#: fast sweeping groups a cell's log-sum-exp differently in each direction, so its iterates settle
#: into a cycle of about 3 ulps instead of a point (seen at |V| ~ 800 in float32); 8 leaves room.
VALUE_ULPS = 8.0
#: Margin (nats) of the divergence certificate ``log D_{i+2} >= log D_i + margin``.
DIVERGENCE_MARGIN = 0.01
#: An increment ``dV`` is resolved when ``dV > DIVERGENCE_RESOLUTION * eps * max(1, |V|)``.
DIVERGENCE_RESOLUTION = 1024.0


class GoalSolution(NamedTuple):
    """The values of one goal: ``values [H, W]`` (``-inf`` where the goal cannot be reached),
    ``converged`` and ``diverged`` (bool scalars) and ``sweeps`` (int scalar)."""

    values: jax.Array
    converged: jax.Array
    diverged: jax.Array
    sweeps: jax.Array


# ----------------------------------------------------------------------------------------------
# the value solve


def resolve_solver(solver: str) -> str:
    """``fast-sweeping`` or ``jacobi``: ``solver`` with ``auto`` resolved for the default backend (fast
    sweeping on the CPU, where a sweep over the rows costs about as much as a Jacobi sweep; Jacobi on
    accelerators, where the rows' sequential scan leaves the device idle — to be measured there by
    ``bench/gpu_check.sh``)."""
    if solver not in SOLVERS:
        raise InputError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if solver != "auto":
        return solver
    return "fast-sweeping" if jax.default_backend() == "cpu" else "jacobi"


def goal_mask(shape, goal):
    """Bool ``shape``: True in the cell ``goal`` (``[2]``, may be traced) only."""
    rows = jax.lax.broadcasted_iota(jnp.int32, shape, 0)
    cols = jax.lax.broadcasted_iota(jnp.int32, shape, 1)
    return (rows == goal[0]) & (cols == goal[1])


def _log_increment(old, new, eps):
    """``log(Z_new - Z_old)`` in log space; ``-inf`` for no increment, NaN where unresolved."""
    fin_old = jnp.isfinite(old)
    fin_new = jnp.isfinite(new)
    delta = jnp.where(fin_old & fin_new, new - old, 0.0)
    resolved = delta > DIVERGENCE_RESOLUTION * eps * jnp.maximum(1.0, jnp.abs(jnp.where(fin_new, new, 0.0)))
    inc = new + jnp.log(-jnp.expm1(-jnp.where(resolved, delta, 1.0)))
    out = jnp.where(resolved, inc, jnp.nan)
    out = jnp.where(fin_old & fin_new & (delta == 0.0), -jnp.inf, out)
    out = jnp.where(~fin_old & fin_new, new, out)
    return jnp.where(~fin_new, -jnp.inf, out)


def _sweep_status(old, new, tol, eps, watch, quiet_before):
    """``(converged, quiet)`` of one sweep ``old -> new`` under the values' stopping rule (module doc):
    no cell changed finiteness and every (watched) cell's change is within the tolerance — on two
    consecutive sweeps when only the watched cells count (``quiet_before`` is the sweep before's)."""
    fin_old, fin_new = jnp.isfinite(old), jnp.isfinite(new)
    diff = jnp.where(fin_old & fin_new, jnp.abs(new - old), 0.0)
    within = diff <= tol + VALUE_ULPS * eps * jnp.abs(jnp.where(fin_new, new, 0.0))
    frontier_done = jnp.all(fin_old == fin_new)
    if watch is None:
        quiet = frontier_done & jnp.all(within)
        return quiet, quiet
    quiet = frontier_done & jnp.all(jnp.where(watch, within, True))
    return quiet & quiet_before, quiet


def _divergence(old, new, increments, eps):
    """``(certificate, increments)``: the ``gamma = 1`` divergence certificate (module doc) for the step
    ``old -> new`` (a sweep, or a cycle of sweeps), given the log-increments of the two steps before."""
    d1, d2 = increments
    d = _log_increment(old, new, eps)
    active = ~(d2 == -jnp.inf)  # D_{i-2} > 0, or unresolved (NaN)
    ok = jnp.where(active, d >= d2 + DIVERGENCE_MARGIN, True)
    return jnp.any(jnp.isfinite(d2)) & jnp.all(ok), (d, d1)


def _seed(old, new, start, seeded):
    """``(values, seeded)``: once the step ``old -> new`` changed no cell's finiteness (every cell that
    reaches the goal is finite), each finite value is raised to ``start``'s where that is higher
    (module doc, "Starting from the wandering values"); later steps pass through."""
    now = ~seeded & jnp.all(jnp.isfinite(old) == jnp.isfinite(new))
    raised = jnp.where(jnp.isfinite(new), jnp.maximum(new, start), new)
    return jnp.where(now, raised, new), seeded | now


@functools.partial(jax.jit, static_argnames=("connectivity", "discount", "tol", "max_iter", "solver"))
def solve_values(reward, valid, goal, *, connectivity, discount, tol, max_iter, solver, watch=None, start=None):
    """The soft values (module doc). With ``watch`` (bool ``[H, W]``) the stopping rule looks only at
    the watched cells' changes (:mod:`deepirl.navigation.path_likelihood`, "Stopping on the paths' cells"). ``solver`` (resolved:
    ``fast-sweeping`` or ``jacobi``) picks the sweeps of :mod:`~deepirl.planning.goal.grid_sweeps`; a
    fast-sweeping step is a cycle of four sweeps, judged by its last sweep. ``start`` (``[H, W]``,
    ``discount < 1`` only): the wandering values the solve is raised to once its frontier is done."""
    dtype = reward.dtype
    eps = jnp.finfo(dtype).eps
    deltas = moves(connectivity)
    gmask = goal_mask(reward.shape, goal)
    keep = valid & ~gmask
    ninf = jnp.array(-jnp.inf, dtype)
    v0 = jnp.where(gmask & valid, jnp.zeros((), dtype), ninf)
    d0 = jnp.full(reward.shape, -jnp.inf, dtype)
    sweeps_per_step = CYCLE if solver == "fast-sweeping" else 1

    def cond(carry):
        _, _, sweeps, converged, diverged, _, _ = carry
        return (~converged) & (~diverged) & (sweeps < max_iter)

    def body(carry):
        v, increments, sweeps, _, _, quiet_before, seeded = carry
        new, (converged, quiet) = _step(v, quiet_before)
        if start is not None:
            # the step that raises the values to the start is not a converged one
            converged = converged & seeded
            new, seeded = _seed(v, new, start, seeded)
        diverged = jnp.any(jnp.isnan(new) | (new == jnp.inf))
        if discount == 1.0:
            certificate, increments = _divergence(v, new, increments, eps)
            diverged = diverged | certificate
        return new, increments, sweeps + sweeps_per_step, converged & ~diverged, diverged, quiet, seeded

    def _step(v, quiet_before):
        if solver == "jacobi":
            new = value_sweep(v, reward, keep, gmask, deltas, discount)
            return new, _sweep_status(v, new, tol, eps, watch, quiet_before)

        def after_sweep(old, new, status):
            return _sweep_status(old, new, tol, eps, watch, status[1])

        return value_cycle(v, reward, keep, gmask, deltas, discount, after_sweep, (jnp.array(False), quiet_before))

    false = jnp.array(False)
    init = (v0, (d0, d0), jnp.array(0, jnp.int32), false, false, false, jnp.array(start is None))
    v, _, sweeps, converged, diverged, _, _ = jax.lax.while_loop(cond, body, init)
    return GoalSolution(v, converged, diverged, sweeps)


@functools.partial(jax.jit, static_argnames=("connectivity", "discount", "tol", "max_iter", "solver"))
def _wander(reward, valid, *, connectivity, discount, tol, max_iter, solver):
    """The goal-free soft values ``W = r + log sum_a exp(gamma W(next))`` (module doc), from the
    per-cell estimate ``(r + log K(s)) / (1 - gamma)`` (exact on open ground of constant cost; ``K(s)``
    the moves that exist in ``s``), to the values' stopping rule."""
    dtype = reward.dtype
    eps = jnp.finfo(dtype).eps
    deltas = moves(connectivity)
    count = functools.reduce(jnp.add, [take(valid, dr, dc, False).astype(dtype) for dr, dc in deltas])
    moving = valid & (count > 0)
    ninf = jnp.array(-jnp.inf, dtype)
    w0 = jnp.where(moving, (reward + jnp.log(jnp.where(moving, count, 1.0))) / (1.0 - discount), ninf)
    nowhere = jnp.zeros(reward.shape, bool)

    def step(w):
        if solver == "jacobi":
            new = value_sweep(w, reward, moving, nowhere, deltas, discount)
            return new, _sweep_status(w, new, tol, eps, None, False)[0]

        def after_sweep(old, new, status):
            return _sweep_status(old, new, tol, eps, None, status[1])

        new, (converged, _) = value_cycle(w, reward, moving, nowhere, deltas, discount, after_sweep, (False, False))
        return new, converged

    def cond(carry):
        return (~carry[2]) & (carry[1] < max_iter)

    def body(carry):
        new, converged = step(carry[0])
        return new, carry[1] + (CYCLE if solver == "fast-sweeping" else 1), converged

    w, sweeps, converged = jax.lax.while_loop(cond, body, (w0, jnp.array(0, jnp.int32), jnp.array(False)))
    return GoalSolution(w, converged, jnp.array(False), sweeps)


def goal_values(
    reward, valid, goal, *, connectivity: int = 8, discount: float = 0.99, tol: float = 1e-6, max_iter: int = 10_000,
    solver: str = "auto", start=None,
) -> GoalSolution:
    """Soft values of reaching ``goal`` (``[2]`` ints, may be traced) on the map; see the module doc.
    ``solver``: ``fast-sweeping``, ``jacobi`` or ``auto`` (:func:`resolve_solver`); ``start``: the
    map's :func:`wander_values` (``discount < 1``; the same values, in fewer sweeps).

    Args:
        reward: float ``[H, W]``, ``-cost``, collected in the cell left.
        valid: bool ``[H, W]``, the cells inside the map.
        goal: the goal cell ``(row, col)``, valid.
        connectivity: 8 or 4 neighbours per move.
        discount: gamma, in (0, 1].
        tol, max_iter: the stopping rule's tolerance (nats) and the sweep cap (module doc).
        solver, start: as above; ``start`` float ``[H, W]`` or None (a cold start from ``-inf``).

    Returns:
        The :class:`GoalSolution`.
    """
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = check_solve_settings(discount, tol, max_iter)
    reward, valid = check_map(reward, valid)
    goal = check_cell(goal, valid, "goal")
    return solve_values(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                  solver=resolve_solver(solver), start=check_start(start, reward, discount))


def wander_values(
    reward, valid, *, connectivity: int = 8, discount: float = 0.99, tol: float = 1e-6, max_iter: int = 10_000,
    solver: str = "auto",
) -> GoalSolution:
    """The goal-free soft values of the map (``discount < 1``): ``W(s) = r(s) + log sum_a exp(gamma
    W(next(s, a)))`` on every valid cell with a move (``-inf`` elsewhere), the values of walkers who
    never stop. Far beyond the discount's horizon from a goal the goal's values are these; one solve
    per map serves as the ``start`` of all its goals' solves (module doc)."""
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = check_solve_settings(discount, tol, max_iter)
    if discount == 1.0:
        raise InputError("wander_values needs a discount below 1: undiscounted walkers who never stop have no finite value")
    reward, valid = check_map(reward, valid)
    return _wander(reward, valid, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                   solver=resolve_solver(solver))


def check_solution(converged, diverged, what: str = "the goal-conditioned value solve") -> bool:
    """Raise :class:`~deepirl.errors.DivergedError` if any ``diverged``; return whether all
    ``converged`` (the caller warns about non-convergence; nothing is issued here)."""
    if bool(np.any(np.asarray(diverged))):
        raise DivergedError(
            f"{what} diverged (values grew without bound or became NaN); the likely cause is discount 1 with "
            "costs smaller than the moves' entropy log K (log 8 = 2.08 for 8 moves, log 4 = 1.39 for 4): "
            "use a discount below 1 or larger costs"
        )
    return bool(np.all(np.asarray(converged)))
