"""The sweeps of the goal-conditioned planner: Jacobi, and Gauss–Seidel in alternating directions.

The planner (:mod:`~deepirl.planning.goal.grid_values` and :mod:`~deepirl.planning.goal.grid_policy`)
solves two fixed points on a map's ``[H, W]`` cells:
the soft values ``V(s) = r(s) + log sum_a exp(gamma V(next(s, a)))`` and the adjoint (mass)
propagation ``w(s') = c(s') + gamma sum_{s, a: next(s, a) = s'} pi(a|s) w(s)``.

* **Jacobi** (:func:`value_sweep`, :func:`mass_push`): every cell from the previous iterate's
  neighbours, all cells at once. A value (or mass) moves one cell per sweep, so a solve needs at least
  as many sweeps as the goal is far from the cells it must reach.
* **Fast sweeping** (:func:`value_cycle`, values only): a cycle of four Gauss–Seidel sweeps,
  top to bottom, bottom to top, left to right and right to left. A sweep visits the rows in its
  direction and computes each row from the row just computed (new values) and from the rows not yet
  visited (old values), so a value crosses the whole map in one sweep along any path that keeps
  moving in the sweep's direction; a path that turns needs one sweep per straight stretch.

What it buys (docs/performance.md, measured on one core). A Gauss–Seidel sweep costs about 1.5x a
Jacobi sweep. Where the values are set by the way to the goal (costs well above the moves' entropy,
cells within the discount's horizon ``~1 / (1 - gamma)`` moves) the sweeps no longer grow with the
map: a 256x256 map of cost 40 converges in 8 sweeps instead of 172. Where they are set by wandering
(costs near the entropy ``log K``, or cells beyond the horizon, whose values saturate near
``(log K - c) / (1 - gamma)``) every order converges at the discount's rate, about ``log(|V| / tol) /
(1 - gamma)`` sweeps, and fast sweeping saves only about half of them. The adjoint is propagated by
Jacobi pushes: its mass wanders in the same way, and the Gauss–Seidel version of the push measured
1.6x slower there (and no faster elsewhere), so it was not kept.

Directions. A sweep runs "downwards" on an oriented view of the arrays: ``orient(x, d)`` is ``x``
itself (``d = 0``, top to bottom), flipped upside down (1, bottom to top), transposed (2, left to
right) or transposed and flipped (3, right to left). The move sets of 4- and 8-connectivity are
closed under these symmetries (a move of the map is a move of the view), so a sweep of the values
needs no bookkeeping of which move is which.

Why the sweeps keep today's guarantees (the planner's module doc has the rules themselves):

* A Gauss–Seidel sweep of the values is a ``gamma``-contraction in the max norm with the same fixed
  point as the Jacobi sweep (each cell's update is ``gamma``-Lipschitz in the max norm of the values
  it reads, old or new), so a sweep whose change is at most ``delta`` leaves the values within
  ``gamma delta / (1 - gamma)`` of the fixed point — the bound the Jacobi rule has.
* With ``gamma = 1`` and ``Z = exp(V)`` a sweep is an affine map ``Z -> M Z + b`` with ``M >= 0``
  (solving the triangular recursion keeps the coefficients non-negative), and so is a cycle; the
  increments of whole cycles are ``D_{j+1} = C D_j`` with ``C >= 0``, which is what the divergence
  certificate needs (compared two cycles apart, as the Jacobi increments are two sweeps apart).

All loops are written elementwise over shifted ``[H, W]`` (or ``[W]``) arrays (pad with the neutral
value and slice), never by stacking the moves into one array: measured faster on the CPU.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp

__all__ = [
    "SOLVERS",
    "take",
    "log_sum_exp",
    "value_sweep",
    "mass_push",
    "value_cycle",
    "orient",
    "unorient",
    "CYCLE",
]

#: How the planner's loops sweep: ``fast-sweeping`` (Gauss–Seidel in alternating directions) or
#: ``jacobi``; ``auto`` is resolved by :func:`~deepirl.planning.goal.grid_values.resolve_solver`.
SOLVERS = ("auto", "fast-sweeping", "jacobi")
#: Sweeps in one fast-sweeping cycle (one per direction).
CYCLE = 4


def take(x, dr: int, dc: int, fill):
    """``out[i, j] = x[i + dr, j + dc]``, ``fill`` where that lies off the array."""
    h, w = x.shape
    p = jnp.pad(x, 1, constant_values=fill)
    return p[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]


def _take_row(x, dc: int, fill):
    """``out[j] = x[j + dc]`` of a row, ``fill`` off its ends."""
    (w,) = x.shape
    p = jnp.pad(x, 1, constant_values=fill)
    return p[1 + dc : 1 + dc + w]


def log_sum_exp(terms: Sequence[jax.Array]) -> jax.Array:
    """Elementwise ``log sum exp`` of same-shaped arrays, stable, ``-inf`` where every term is."""
    m = functools.reduce(jnp.maximum, terms)
    finite = jnp.isfinite(m)
    m_safe = jnp.where(finite, m, 0.0)
    total = functools.reduce(jnp.add, [jnp.exp(x - m_safe) for x in terms])
    return jnp.where(finite, m_safe + jnp.log(total), jnp.array(-jnp.inf, m.dtype))


def _finish_values(lse, reward, keep, goal_mask):
    """``r + lse`` on the cells that move, ``-inf`` off the map, ``0`` in the goal."""
    new = jnp.where(keep, reward + lse, jnp.array(-jnp.inf, reward.dtype))
    return jnp.where(goal_mask, jnp.zeros((), reward.dtype), new)


# --- Jacobi ------------------------------------------------------------------------------------------------


def value_sweep(values, reward, keep, goal_mask, deltas, discount):
    """One Jacobi sweep of the soft values."""
    ninf = jnp.array(-jnp.inf, values.dtype)
    lse = log_sum_exp([discount * take(values, dr, dc, ninf) for dr, dc in deltas])
    return _finish_values(lse, reward, keep, goal_mask)


def mass_push(probs, mass, drop, deltas, discount):
    """One push of the mass along the policy: ``discount sum_{s -> s'} pi(a|s) mass(s)``, zero where ``drop``."""
    zero = jnp.zeros((), mass.dtype)
    pushed = [take(p * mass, -dr, -dc, zero) for p, (dr, dc) in zip(probs, deltas)]
    return jnp.where(drop, zero, discount * functools.reduce(jnp.add, pushed))


# --- orientations ------------------------------------------------------------------------------------------


def _flip(x):
    return x[::-1]


def _transpose(x):
    return x.T


#: ``orient``'s view of each direction as the functions applied in turn (0 down, 1 up, 2 right, 3 left).
_VIEWS = ((), (_flip,), (_transpose,), (_transpose, _flip))


def orient(x, direction: int):
    """The view of ``x`` in which sweep ``direction`` (0 down, 1 up, 2 right, 3 left) runs top to bottom."""
    for view in _VIEWS[direction]:
        x = view(x)
    return x


def unorient(y, direction: int):
    """The inverse of :func:`orient` (each step undone, last first; both are their own inverses)."""
    for view in reversed(_VIEWS[direction]):
        y = view(y)
    return y


# --- one downward Gauss–Seidel sweep on an oriented view ---------------------------------------------------


def _value_sweep_down(values, reward, keep, goal_mask, deltas, discount):
    """Rows top to bottom: row ``i`` reads the new row ``i - 1`` and the old rows ``i`` and ``i + 1``.

    The old rows' terms of every cell's log-sum-exp are reduced for all rows at once, to their
    maximum and the sum of their exponentials relative to it; the scan over the rows adds the
    up-moves' terms from the row just computed (the one sequential part) to that pair."""
    ninf = jnp.array(-jnp.inf, values.dtype)
    old = [discount * take(values, dr, dc, ninf) for dr, dc in deltas if dr >= 0]
    old_max = functools.reduce(jnp.maximum, old)
    old_safe = jnp.where(jnp.isfinite(old_max), old_max, 0.0)
    old_sum = functools.reduce(jnp.add, [jnp.exp(x - old_safe) for x in old])
    up = [dc for dr, dc in deltas if dr == -1]

    def row(previous, xs):
        max_row, safe_row, sum_row, reward_row, keep_row, goal_row = xs
        terms = [_take_row(discount * previous, dc, ninf) for dc in up]
        m = functools.reduce(jnp.maximum, terms, max_row)
        finite = jnp.isfinite(m)
        m_safe = jnp.where(finite, m, 0.0)
        # the old terms' sum rescaled to the new maximum; none (0) where there were no old terms
        rescaled = jnp.where(jnp.isfinite(max_row), sum_row * jnp.exp(safe_row - m_safe), 0.0)
        total = functools.reduce(jnp.add, [jnp.exp(t - m_safe) for t in terms], rescaled)
        lse = jnp.where(finite, m_safe + jnp.log(total), ninf)
        new = _finish_values(lse, reward_row, keep_row, goal_row)
        return new, new

    first = jnp.full(values.shape[1:], -jnp.inf, values.dtype)
    xs = (old_max, old_safe, old_sum, reward, keep, goal_mask)
    # (unrolling the scan over rows measured 8x slower on the CPU)
    _, new = jax.lax.scan(row, first, xs)
    return new


# --- cycles of four directions -----------------------------------------------------------------------------


def value_cycle(values, reward, keep, goal_mask, deltas, discount, after_sweep, carry):
    """Four Gauss–Seidel sweeps of the values; ``after_sweep(old, new, carry) -> carry`` after each of
    the last two (the stopping rule's bookkeeping: a cycle is judged by its last sweep, and the rule
    on the paths' cells by its last two). Returns ``(values, carry)``."""
    for direction in range(CYCLE):
        view = [orient(x, direction) for x in (values, reward, keep, goal_mask)]
        new = unorient(_value_sweep_down(*view, deltas, discount), direction)
        if direction >= CYCLE - 2:
            carry = after_sweep(values, new, carry)
        values = new
    return values, carry
