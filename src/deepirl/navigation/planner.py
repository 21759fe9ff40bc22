"""The goal-conditioned soft planner on grid maps (SPEC §14; [DIRL] Algorithms 2 and 3).

Model
-----
A map has ``H x W`` cells; ``valid`` (bool ``[H, W]``) marks the cells inside the map (False: the
padding of a smaller map inside a batch; such cells are never entered and have value ``-inf``). The
moves are :func:`deepirl.navigation.moves.moves` (8 or 4, deterministic, no "stay"); a move off the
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
    Gauss–Seidel sweeps in alternating directions (:mod:`deepirl.navigation.sweeps`), judges each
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
    consecutive sweeps, every watched cell (:func:`watch_region`: the paths' cells and their
    neighbours) met the values' tolerance (two: 4-connected grids are bipartite). The values are then
    exact to the tolerance on the watched cells only; the far cells' policy need not sum to one, so
    the gradient's adjoint uses the policy normalised per cell (without it, sums of 1e16 made the
    adjoint blow up).

Visitation stopping rule
    :func:`propagate` sums pushes ``E_i`` until ``sum |E_i| <= tol max(sum |source|, tiny)``, at
    most ``max_iter`` pushes.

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

from ..errors import DivergedError, InputError
from .moves import check_connectivity, moves
from .sweeps import CYCLE, SOLVERS, mass_push, take, value_cycle, value_sweep

__all__ = [
    "GoalSolution",
    "LikelihoodStatus",
    "goal_values",
    "log_policy",
    "propagate",
    "expected_visitation",
    "goal_log_likelihood",
    "goal_log_likelihood_and_status",
    "check_solution",
    "check_cell",
    "goal_policy",
    "watch_region",
    "VALUE_STOPS",
    "SOLVERS",
    "resolve_solver",
    "wander_values",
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


class LikelihoodStatus(NamedTuple):
    """The value solve behind a likelihood: ``converged``, ``diverged``, ``sweeps``."""

    converged: jax.Array
    diverged: jax.Array
    sweeps: jax.Array


# ----------------------------------------------------------------------------------------------
# input checks (concrete values only)


def _concrete(x):
    """``x`` as a NumPy array when it is concrete, ``None`` when it is traced."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except Exception:  # pragma: no cover - other abstract values
        return None


def _float_reward(reward):
    reward = jnp.asarray(reward)
    if not jnp.issubdtype(reward.dtype, jnp.floating):
        reward = reward.astype(jnp.result_type(float))
    if reward.ndim != 2:
        raise InputError(f"reward must be a [H, W] array of the map's cells, got shape {tuple(reward.shape)}")
    return reward


def _check_map(reward, valid):
    reward = _float_reward(reward)
    valid = jnp.asarray(valid)
    if tuple(valid.shape) != tuple(reward.shape):
        raise InputError(f"valid must have the reward's shape {tuple(reward.shape)}, got {tuple(valid.shape)}")
    if valid.dtype != jnp.bool_:
        v = _concrete(valid)
        if v is not None and not np.all((v == 0) | (v == 1)):
            raise InputError(f"valid must be a bool mask (or 0/1), got dtype {valid.dtype} with other values")
        valid = valid.astype(bool)
    return reward, valid


def _check_cell(cell, valid, what):
    cell = jnp.asarray(cell)
    if tuple(cell.shape) != (2,):
        raise InputError(f"{what} must be a (row, col) pair of shape [2], got shape {tuple(cell.shape)}")
    if not jnp.issubdtype(cell.dtype, jnp.integer):
        c = _concrete(cell)
        if c is not None and not np.all(c == np.round(c)):
            raise InputError(f"{what} must be integer (row, col), got {c.tolist()}")
        cell = cell.astype(jnp.int32)
    c = _concrete(cell)
    v = _concrete(valid)
    if c is not None:
        h, w = valid.shape
        r, col = int(c[0]), int(c[1])
        if not (0 <= r < h and 0 <= col < w):
            raise InputError(f"{what} {(r, col)} is outside the {h}x{w} map")
        if v is not None and not bool(v[r, col]):
            raise InputError(f"{what} {(r, col)} is not a valid cell of the map (valid is False there)")
    return cell


def _check_settings(discount, tol, max_iter, tol_name="tol"):
    d = float(discount)
    if not (0.0 < d <= 1.0):
        raise InputError(f"discount must be in (0, 1], got {discount!r}")
    t = float(tol)
    if not (t > 0.0):
        raise InputError(f"{tol_name} must be positive, got {tol!r}")
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or int(max_iter) < 1:
        raise InputError(f"max_iter must be a positive integer, got {max_iter!r}")
    return d, t, int(max_iter)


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


def _goal_mask(shape, goal):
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
def _solve(reward, valid, goal, *, connectivity, discount, tol, max_iter, solver, watch=None, start=None):
    """The soft values (module doc). With ``watch`` (bool ``[H, W]``) the stopping rule looks only at
    the watched cells' changes (module doc, "Stopping on the paths' cells"). ``solver`` (resolved:
    ``fast-sweeping`` or ``jacobi``) picks the sweeps of :mod:`deepirl.navigation.sweeps`; a
    fast-sweeping step is a cycle of four sweeps, judged by its last sweep. ``start`` (``[H, W]``,
    ``discount < 1`` only): the wandering values the solve is raised to once its frontier is done."""
    dtype = reward.dtype
    eps = jnp.finfo(dtype).eps
    deltas = moves(connectivity)
    gmask = _goal_mask(reward.shape, goal)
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


#: Which cells the value solve's stopping rule looks at (:func:`goal_log_likelihood_and_status`).
VALUE_STOPS = ("all", "paths")


def watch_region(left, entered, valid, connectivity: int = 8):
    """The cells a likelihood reads: those its paths visit and their neighbours (one move away)."""
    used = (left != 0) | (entered != 0)
    ring = [used] + [take(used, dr, dc, False) for dr, dc in moves(connectivity)]
    return functools.reduce(jnp.logical_or, ring) & valid


def goal_values(
    reward, valid, goal, *, connectivity: int = 8, discount: float = 0.99, tol: float = 1e-6, max_iter: int = 10_000,
    solver: str = "auto", start=None,
) -> GoalSolution:
    """Soft values of reaching ``goal`` (``[2]`` ints, may be traced) on the map; see the module doc.
    ``solver``: ``fast-sweeping``, ``jacobi`` or ``auto`` (:func:`resolve_solver`); ``start``: the
    map's :func:`wander_values` (``discount < 1``; the same values, in fewer sweeps)."""
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = _check_settings(discount, tol, max_iter)
    reward, valid = _check_map(reward, valid)
    goal = _check_cell(goal, valid, "goal")
    return _solve(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                  solver=resolve_solver(solver), start=_check_start(start, reward, discount))


def wander_values(
    reward, valid, *, connectivity: int = 8, discount: float = 0.99, tol: float = 1e-6, max_iter: int = 10_000,
    solver: str = "auto",
) -> GoalSolution:
    """The goal-free soft values of the map (``discount < 1``): ``W(s) = r(s) + log sum_a exp(gamma
    W(next(s, a)))`` on every valid cell with a move (``-inf`` elsewhere), the values of walkers who
    never stop. Far beyond the discount's horizon from a goal the goal's values are these; one solve
    per map serves as the ``start`` of all its goals' solves (module doc)."""
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = _check_settings(discount, tol, max_iter)
    if discount == 1.0:
        raise InputError("wander_values needs a discount below 1: undiscounted walkers who never stop have no finite value")
    reward, valid = _check_map(reward, valid)
    return _wander(reward, valid, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                   solver=resolve_solver(solver))


def _check_start(start, reward, discount):
    """``start`` in the reward's dtype, checked: a ``[H, W]`` array, and only for ``discount < 1`` (the
    raise to it is sound for a contraction only: module doc)."""
    if start is None:
        return None
    if float(discount) == 1.0:
        raise InputError("start (the wandering values) needs a discount below 1; at discount 1 solves start cold")
    start = jnp.asarray(start, reward.dtype)
    if start.shape != reward.shape:
        raise InputError(f"start must have the reward's shape {tuple(reward.shape)}, got {tuple(start.shape)}")
    return start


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
            lp = jnp.where(_goal_mask(values.shape, goal), ninf, lp)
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
    reward, valid = _check_map(reward, valid)
    values = jnp.asarray(values, reward.dtype)
    if values.shape != reward.shape:
        raise InputError(f"values must have the reward's shape {tuple(reward.shape)}, got {tuple(values.shape)}")
    if goal is not None:
        goal = _check_cell(goal, valid, "goal")
    return jnp.stack(_log_policy_list(reward, values, valid, goal, moves(connectivity), float(discount)))


@functools.partial(jax.jit, static_argnames=("connectivity", "discount", "tol", "max_iter"))
def _propagate(log_pi, valid, source, goal, *, connectivity, discount, tol, max_iter):
    """``(sum_i E_i, converged)`` (:func:`propagate`): the pushes summed, stopping on the last push
    (the partial sum's residual)."""
    deltas = moves(connectivity)
    dtype = log_pi.dtype
    probs = [jnp.exp(log_pi[k]) for k in range(len(deltas))]
    drop = _goal_mask(valid.shape, goal) | ~valid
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
    discount, tol, max_iter = _check_settings(discount, tol, max_iter)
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
    goal = _check_cell(goal, valid, "goal")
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
    (divide by the sum) for display."""
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = _check_settings(discount, tol, max_iter)
    _check_settings(1.0, visitation_tol, max_iter, "visitation_tol")
    reward, valid = _check_map(reward, valid)
    goal = _check_cell(goal, valid, "goal")
    start = _check_cell(start, valid, "start")
    solver = resolve_solver(solver)
    sol = _solve(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                 solver=solver)
    lp = _policy(reward, sol.values, valid, goal, connectivity=connectivity, discount=discount)
    source = _goal_mask(reward.shape, start).astype(reward.dtype)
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
    return _solve(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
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
    discount, tol, max_iter = _check_settings(discount, tol, max_iter)
    _check_settings(1.0, visitation_tol, max_iter, "visitation_tol")
    reward, valid = _check_map(reward, valid)
    goal = _check_cell(goal, valid, "goal")
    left = jnp.asarray(left, reward.dtype)
    entered = jnp.asarray(entered, reward.dtype)
    for name, x in (("left", left), ("entered", entered)):
        if x.shape != reward.shape:
            raise InputError(f"{name} must have the reward's shape {tuple(reward.shape)}, got {tuple(x.shape)}")
    start = _check_start(start, reward, discount)
    ll, converged, diverged, sweeps = _ll_core(
        reward, valid, goal, left, entered, start, connectivity, discount, tol, max_iter, float(visitation_tol),
        (value_stop, resolve_solver(solver)),
    )
    return ll, LikelihoodStatus(converged, diverged, sweeps)


def goal_log_likelihood(reward, valid, goal, left, entered, **settings):
    """The log-likelihood of :func:`goal_log_likelihood_and_status` without the status."""
    return goal_log_likelihood_and_status(reward, valid, goal, left, entered, **settings)[0]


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


def check_cell(cell, valid, what: str):
    """``cell`` as an int ``[2]`` (row, col) inside the map and valid; :class:`InputError` naming ``what``."""
    return _check_cell(cell, valid, what)


def goal_policy(reward, valid, goal, *, connectivity: int = 8, discount: float = 0.99, tol: float = 1e-6,
                max_iter: int = 10_000, solver: str = "auto"):
    """``(log_pi [K, H, W], GoalSolution)``: the goal-conditioned soft policy (the goal absorbing: no
    move is taken there) from one value solve; what :mod:`deepirl.navigation.paths` walks."""
    connectivity = check_connectivity(connectivity)
    discount, tol, max_iter = _check_settings(discount, tol, max_iter)
    reward, valid = _check_map(reward, valid)
    goal = _check_cell(goal, valid, "goal")
    sol = _solve(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter,
                 solver=resolve_solver(solver))
    return _policy(reward, sol.values, valid, goal, connectivity=connectivity, discount=discount), sol
