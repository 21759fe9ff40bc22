"""Paths on a map: their count maps, and paths walked from a goal-conditioned policy.

* :func:`path_counts` / :func:`batch_counts` — the ``left`` / ``entered`` count maps a likelihood
  reads (:func:`deepirl.navigation.path_likelihood.goal_log_likelihood_and_status`).
* :func:`follow_policy` / :func:`sample_from_policy` walk a policy ``log_pi [K, H, W]``
  (:func:`deepirl.planning.goal.grid_policy.goal_policy`); :func:`most_likely_path` and :func:`sample_paths`
  solve for the policy first. One policy serves both walks, so a caller that needs both (the
  scores of :mod:`deepirl.navigation.scores`) solves once.
* :func:`modified_hausdorff` — the distance between two paths (Dubuisson & Jain 1994).

Cells are ``(row, col)``, row 0 the top row; a path is an int ``[n, 2]`` array, start first. A walk
stops at the goal, at a cell with no move, or after ``max_steps`` moves (default ``4 (H + W)``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..planning.goal.grid_moves import check_connectivity, moves
from ..planning.goal.grid_checks import check_cell
from ..planning.goal.grid_policy import goal_policy

__all__ = [
    "path_counts", "batch_counts", "follow_policy", "sample_from_policy", "most_likely_path", "sample_paths",
    "modified_hausdorff",
]


def path_counts(cells, shape, *, connectivity: int | None = 8):
    """``(left, entered)`` float64 ``[H, W]`` counts of one path ``cells [T+1, 2]``: ``left`` counts
    ``s_t`` for ``t < T``, ``entered`` counts ``s_t`` for ``t >= 1``. Consecutive cells must be one
    move apart under ``connectivity`` (``None``: not checked)."""
    cells = np.asarray(cells)
    h, w = (int(shape[0]), int(shape[1]))
    if cells.ndim != 2 or cells.shape[1] != 2 or cells.shape[0] < 1:
        raise InputError(f"a path must be an [T+1, 2] array of (row, col) cells, got shape {cells.shape}")
    if not np.issubdtype(cells.dtype, np.integer):
        if not np.all(np.isfinite(cells)) or not np.all(cells == np.round(cells)):
            raise InputError("a path's cells must be integers (row, col)")
        cells = cells.astype(np.int64)
    bad = np.flatnonzero((cells[:, 0] < 0) | (cells[:, 0] >= h) | (cells[:, 1] < 0) | (cells[:, 1] >= w))
    if bad.size:
        raise InputError(f"path step {bad[0]}: cell {tuple(cells[bad[0]].tolist())} is outside the {h}x{w} map")
    if connectivity is not None and cells.shape[0] > 1:
        allowed = set(moves(connectivity))
        steps = np.diff(cells, axis=0)
        for t, (dr, dc) in enumerate(steps.tolist()):
            if (dr, dc) not in allowed:
                raise InputError(
                    f"path step {t}: {tuple(cells[t].tolist())} -> {tuple(cells[t + 1].tolist())} is not one move "
                    f"under {connectivity}-connectivity"
                )
    left = np.zeros((h, w))
    entered = np.zeros((h, w))
    np.add.at(left, (cells[:-1, 0], cells[:-1, 1]), 1.0)
    np.add.at(entered, (cells[1:, 0], cells[1:, 1]), 1.0)
    return left, entered


def batch_counts(paths, shape, *, connectivity: int | None = 8):
    """:func:`path_counts` summed over ``paths`` (all with the same goal)."""
    left = np.zeros((int(shape[0]), int(shape[1])))
    entered = np.zeros_like(left)
    for i, p in enumerate(paths):
        try:
            l_, e_ = path_counts(p, shape, connectivity=connectivity)
        except InputError as err:
            raise InputError(f"path {i}: {err}") from None
        left += l_
        entered += e_
    return left, entered


def _step_cap(log_pi, max_steps):
    h, w = log_pi.shape[1:]
    return 4 * (h + w) if max_steps is None else int(max_steps)


def follow_policy(log_pi, start, goal, *, connectivity: int = 8, max_steps: int | None = None):
    """Follow ``argmax_a pi(a|s)`` (first move on ties) from ``start`` until ``goal``, at most
    ``max_steps`` moves. Returns ``(cells int [n, 2], reached_goal)``."""
    cap = _step_cap(log_pi, max_steps)
    lp = np.asarray(log_pi)
    deltas = np.array(moves(check_connectivity(connectivity)))
    cell = np.asarray(start).astype(np.int64)
    g = tuple(np.asarray(goal).tolist())
    out = [cell.copy()]
    for _ in range(cap):
        if tuple(cell.tolist()) == g:
            break
        logits = lp[:, cell[0], cell[1]]
        if not np.any(np.isfinite(logits)):
            break
        cell = cell + deltas[int(np.argmax(logits))]
        out.append(cell.copy())
    return np.stack(out), tuple(cell.tolist()) == g


@functools.partial(jax.jit, static_argnames=("num", "steps", "connectivity"))
def _sample(key, lp, start, goal, *, num, steps, connectivity):
    deltas = jnp.array(moves(connectivity), jnp.int32)

    def one(k):
        def step(carry, kt):
            cell, done = carry
            logits = lp[:, cell[0], cell[1]]
            stuck = ~jnp.any(jnp.isfinite(logits))
            a = jax.random.categorical(kt, jnp.where(stuck, 0.0, logits))
            stop = done | stuck
            new = jnp.where(stop, cell, cell + deltas[a])
            return (new, stop | jnp.all(new == goal)), (new, ~stop)

        init = (start.astype(jnp.int32), jnp.all(start == goal))
        _, (cells, moved) = jax.lax.scan(step, init, jax.random.split(k, steps))
        return cells, moved

    return jax.vmap(one)(jax.random.split(key, num))


def sample_from_policy(key, log_pi, start, goal, num: int, *, connectivity: int = 8, max_steps: int | None = None):
    """``num`` paths sampled from ``pi`` (``jax.random`` ``key``: reproducible), each from ``start``
    until the goal or ``max_steps`` moves: a list of int ``[n_i, 2]`` arrays."""
    if int(num) < 0:
        raise InputError(f"num must be a non-negative number of paths, got {num!r}")
    if int(num) == 0:
        return []
    start, goal = jnp.asarray(start), jnp.asarray(goal)
    cells, moved = _sample(key, jnp.asarray(log_pi), start, goal, num=int(num), steps=_step_cap(log_pi, max_steps),
                           connectivity=check_connectivity(connectivity))
    cells, moved = np.asarray(cells), np.asarray(moved)
    s = np.asarray(start).astype(np.int64)[None]
    return [np.concatenate([s, cells[i][moved[i]].astype(np.int64)]) for i in range(int(num))]


def _policy_from(reward, valid, start, goal, connectivity, discount, tol, max_iter):
    log_pi, _ = goal_policy(reward, valid, goal, connectivity=connectivity, discount=discount, tol=tol, max_iter=max_iter)
    return log_pi, check_cell(start, jnp.asarray(valid), "start")


def most_likely_path(
    reward,
    valid,
    start,
    goal,
    *,
    connectivity: int = 8,
    discount: float = 0.99,
    tol: float = 1e-6,
    max_iter: int = 10_000,
    max_steps: int | None = None,
):
    """:func:`follow_policy` on the goal-conditioned policy of ``reward``: ``(cells, reached_goal)``.

    Args:
        reward: float ``[H, W]``, ``-cost``, collected in the cell left.
        valid: bool ``[H, W]``, the cells inside the map.
        start, goal: cells ``(row, col)``, valid.
        connectivity: 8 or 4 neighbours per move.
        discount: gamma of the soft values, in (0, 1].
        tol, max_iter: the value solve's tolerance (nats) and sweep cap.
        max_steps: the most moves walked; None: ``4 (H + W)``.

    Returns:
        ``(cells, reached_goal)``: int ``[n, 2]`` cells, ``start`` first, and whether the last is ``goal``.
    """
    log_pi, start = _policy_from(reward, valid, start, goal, connectivity, discount, tol, max_iter)
    return follow_policy(log_pi, start, goal, connectivity=connectivity, max_steps=max_steps)


def sample_paths(
    key,
    reward,
    valid,
    start,
    goal,
    num: int,
    *,
    connectivity: int = 8,
    discount: float = 0.99,
    tol: float = 1e-6,
    max_iter: int = 10_000,
    max_steps: int | None = None,
):
    """:func:`sample_from_policy` on the goal-conditioned policy of ``reward``.

    Args:
        key: a ``jax.random`` key (the same key gives the same paths).
        reward, valid, start, goal: as for :func:`most_likely_path`.
        num: the number of paths, >= 0.
        connectivity, discount, tol, max_iter, max_steps: as for :func:`most_likely_path`.

    Returns:
        A list of ``num`` int ``[n_i, 2]`` arrays of cells, each ``start`` first, ending at ``goal``, at a
        cell with no move, or after ``max_steps`` moves.
    """
    if int(num) < 0:
        raise InputError(f"num must be a non-negative number of paths, got {num!r}")
    log_pi, start = _policy_from(reward, valid, start, goal, connectivity, discount, tol, max_iter)
    return sample_from_policy(key, log_pi, start, goal, num, connectivity=connectivity, max_steps=max_steps)


def modified_hausdorff(a, b) -> float:
    """Dubuisson & Jain (1994): ``max(mean_a min_b |a - b|, mean_b min_a |a - b|)``, Euclidean in cells.

    Args:
        a, b: the two paths' cells ``(row, col)``, ``[n, 2]`` and ``[m, 2]``, non-empty.

    Returns:
        The distance in cells, a float.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    for name, x in (("a", a), ("b", b)):
        if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 1:
            raise InputError(f"{name} must be a non-empty [n, 2] array of cells, got shape {x.shape}")
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return float(max(d.min(axis=1).mean(), d.min(axis=0).mean()))
