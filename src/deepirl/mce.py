"""The finite-horizon MCE IRL objective and its exact gradient (docs/interop.md, "Finite horizon").

Beside the discounted infinite-horizon objective of :mod:`deepirl.maxent` (the benchmarks'), this is
the objective of finite-horizon Maximum Causal Entropy IRL (Ziebart 2010, imitation's ``mce_irl``):
``H`` decisions, time-indexed soft values ``V_t`` (:mod:`deepirl.planning.finite_horizon`), a
demonstration's step ``t`` scored by the policy of time ``t``. Two forms, by where the process starts:

* ``start="initial"`` (imitation's): the MCE dual
  ``L(r) = Σ_t γ^t Σ_i r(s_it) - N Σ_s P_0(s) V_0(s)`` — the demonstrations' discounted reward minus
  the log-partition function from the MDP's start distribution. Its gradient is the occupancy gap
  ``Σ_t γ^t (μ_{D,t} - N D_t)`` with ``D_t`` the policy's occupancy from ``P_0``: at the optimum the
  model visits what the demonstrations visit. For deterministic dynamics, ``γ = 1`` and one start
  state it equals the log-likelihood of the demonstrated actions. With stochastic dynamics and
  finitely many demonstrations their occupancy is often one no policy produces, and then the dual
  is unbounded above: the reward grows without limit (imitation's trainer meets the same on
  CliffWorld). Use it to reproduce imitation; train on data with the default.
* ``start="demonstrations"`` (the default): the log-likelihood of the demonstrated actions, exactly,
  ``L(r) = Σ_{i,t} log π_t(a_it | s_it)`` — the finite-horizon counterpart of :mod:`deepirl.maxent`.
  Demonstrations are not discounted here: ``γ`` enters only through the values. It is at most 0, so
  its maximum exists whenever the reward is bounded.

Both are ``L(r) = target · r - Σ_{t<H} sources_t · V_t`` with fixed ``target [S]`` and
``sources [H, S]`` from the demonstrations (:class:`MCEStatistics`), so both have the gradient

    ∂L/∂r = target - Σ_{t<H} D_t,    D_0 = sources_0,   D_{t+1} = sources_{t+1} + γ P_{π_t}ᵀ D_t,

one backward pass over the values and one forward pass of occupancy (custom VJP), never
differentiation through the recursion. For ``"initial"``, ``sources_0 = N P_0`` and the rest are 0;
for ``"demonstrations"``, ``sources_t = c_t - γ Σ_i P(· | s_{i,t-1}, a_{i,t-1})`` with ``c_t`` the
demonstrated states at time ``t`` (the discounted objective's demonstration-derived initial term,
one per time step).
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .demos import Demonstrations
from .errors import InputError
from .mdp import MDP
from .planning.common import check_reward, policy_weights, working_dtype, zero_cotangent
from .planning.finite_horizon import (
    check_discount,
    check_horizon,
    finite_horizon_policy_step,
    solve_finite_horizon_values,
)

__all__ = [
    "MCE_STARTS",
    "MCEStatistics",
    "MCEGradient",
    "mce_statistics",
    "mce_log_likelihood",
    "mce_gradient",
    "solve_mce",
]

#: Where the finite-horizon process starts: the MDP's start distribution, or the demonstrations.
MCE_STARTS = ("initial", "demonstrations")


class MCEStatistics(eqx.Module):
    """What the demonstrations contribute to the finite-horizon objective (module docstring)."""

    target: jax.Array  # [S]: Σ_t w_t c_t, w_t = γ^t ("initial") or 1 ("demonstrations")
    sources: jax.Array  # [H, S]: where occupancy enters at each time
    discount: jax.Array  # γ of the values and the occupancy
    num_pairs: jax.Array  # demonstrated (state, action) pairs, for the mean objective

    @property
    def horizon(self) -> int:
        return self.sources.shape[0]


class MCEGradient(eqx.Module):
    """Result of :func:`mce_gradient`: the objective, ``∂L/∂r``, ``V_0`` and ``Σ_{t<H} D_t``."""

    log_likelihood: jax.Array
    grad: jax.Array
    v: jax.Array
    occupancy: jax.Array


# --- the statistics -------------------------------------------------------------------------------


def _trajectory_lengths(demos: Demonstrations) -> np.ndarray:
    """Pairs per trajectory; the mask must be a prefix (steps are times from 0)."""
    mask = np.asarray(demos.mask, bool)
    lengths = mask.sum(axis=1)
    prefix = np.arange(mask.shape[1])[None, :] < lengths[:, None]
    bad = np.flatnonzero((mask != prefix).any(axis=1))
    if bad.size:
        i = int(bad[0])
        gap = int(np.argmin(mask[i]))
        raise InputError(
            f"trajectory {i} has a gap at step {gap}: in the finite-horizon objective step t is time t, "
            "so each trajectory's pairs must be consecutive from step 0"
        )
    return lengths


def _check_lengths(lengths: np.ndarray, horizon: int) -> None:
    long = np.flatnonzero(lengths > horizon)
    if long.size:
        i = int(long[0])
        raise InputError(
            f"trajectory {i} has {int(lengths[i])} steps, more than the horizon of {horizon} "
            f"({long.size} trajectories are longer)"
        )


def _check_initial_start(mdp: MDP, demos: Demonstrations, lengths: np.ndarray, horizon: int) -> None:
    """start="initial" compares the demonstrations with a process from P_0 for all H steps."""
    start = np.asarray(mdp.start, np.float64)
    first = np.asarray(demos.states)[:, 0]
    bad = np.flatnonzero((lengths > 0) & (start[first] <= 0))
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"trajectory {i} starts in state {int(first[i])}, which the MDP's start distribution gives "
            "probability 0; with start='initial' the model's process starts there — set the MDP's start, "
            "or use start='demonstrations'"
        )
    short = np.flatnonzero(lengths < horizon)
    if short.size == 0:
        return
    # A shorter trajectory is complete only if it ended by entering a terminal state.
    states, actions = np.asarray(demos.states), np.asarray(demos.actions)
    last = np.maximum(lengths[short] - 1, 0)
    succ, probs = mdp.transitions(jnp.asarray(states[short, last]), jnp.asarray(actions[short, last]))
    reaches_terminal = (np.asarray(probs) * np.asarray(mdp.terminal)[np.asarray(succ)]).sum(axis=-1) > 0
    incomplete = short[~reaches_terminal | (lengths[short] == 0)]
    if incomplete.size:
        i = int(incomplete[0])
        raise InputError(
            f"trajectory {i} has {int(lengths[i])} steps, fewer than the horizon of {horizon}, and its last "
            "move cannot enter a terminal state; with start='initial' every demonstration must cover the "
            f"whole horizon ({incomplete.size} do not) — use start='demonstrations' to score partial trajectories"
        )


def mce_statistics(
    mdp: MDP,
    demos: Demonstrations,
    horizon: int,
    *,
    discount: float | None = None,
    start: str = "demonstrations",
    dtype: Any = None,
) -> MCEStatistics:
    """The target and sources of the finite-horizon objective (module docstring), checked.

    Step ``t`` of a demonstration is time ``t``; trajectories may be shorter than ``horizon`` (with
    ``start="initial"`` only when they ended in a terminal state), never longer.
    """
    horizon = check_horizon(horizon)
    if start not in MCE_STARTS:
        raise InputError(f"start must be one of {MCE_STARTS}, got {start!r}")
    demos.validate(mdp)
    lengths = _trajectory_lengths(demos)
    _check_lengths(lengths, horizon)
    if start == "initial":
        _check_initial_start(mdp, demos, lengths, horizon)
    dtype = working_dtype(mdp) if dtype is None else jnp.dtype(dtype)
    gamma = check_discount(mdp, discount).astype(dtype)
    return _statistics(mdp, demos, gamma, horizon, start, dtype)


@functools.partial(jax.jit, static_argnames=("horizon", "start", "dtype"))
def _statistics(mdp, demos, gamma, horizon, start, dtype):
    num_states = mdp.num_states
    states, actions = demos.states, demos.actions
    mask = demos.mask.astype(dtype)
    steps = demos.states.shape[1]
    times = jnp.broadcast_to(jnp.arange(steps), states.shape)
    # Columns past the horizon carry no pairs (checked); clip their indices so the scatter is in range.
    times = jnp.minimum(times, horizon - 1)
    counts = jnp.zeros((horizon, num_states), dtype).at[times, states].add(mask)
    num_pairs = mask.sum()
    if start == "initial":
        weights = gamma ** jnp.arange(horizon, dtype=dtype)
        target = weights @ counts
        # N trajectories from P_0 (empty rows of a padded batch are not trajectories).
        num_trajectories = demos.mask.any(axis=1).sum().astype(dtype)
        sources = jnp.zeros((horizon, num_states), dtype).at[0].set(num_trajectories * mdp.start.astype(dtype))
        return MCEStatistics(target, sources, gamma, num_pairs)
    successors, probs = mdp.transitions(states, actions)
    arrivals = jnp.minimum(times + 1, horizon - 1)
    # Mass a demonstrated move sends to time t + 1; moves from the last time step leave the horizon.
    moved = probs.astype(dtype) * (mask * (times + 1 < horizon))[..., None]
    arriving = jnp.zeros((horizon, num_states), dtype).at[
        jnp.broadcast_to(arrivals[..., None], successors.shape), successors
    ].add(moved)
    return MCEStatistics(counts.sum(axis=0), counts - gamma * arriving, gamma, num_pairs)


# --- the objective and its gradient ---------------------------------------------------------------


def _objective(mdp, reward, stats):
    """``(L, values [H + 1, S])``."""
    values = solve_finite_horizon_values(mdp, reward, stats.horizon, stats.discount)
    return stats.target @ reward - jnp.sum(stats.sources * values[:-1]), values


def _occupancy_total(mdp, reward, stats, values):
    """``Σ_{t<H} D_t`` with ``D`` propagated from ``stats.sources`` (module docstring)."""
    gamma = stats.discount.astype(reward.dtype)

    def forward(carry, step):
        arriving, total = carry
        v_next, source = step
        d = jnp.where(mdp.terminal, 0.0, source + gamma * arriving)
        _, log_policy, _ = finite_horizon_policy_step(mdp, reward, v_next, gamma)
        moved = mdp.push([p * d for p in policy_weights(jnp.exp(log_policy))])
        return (moved, total + d), None

    zeros = jnp.zeros((mdp.num_states,), reward.dtype)
    (_, total), _ = jax.lax.scan(forward, (zeros, zeros), (values[1:], stats.sources.astype(reward.dtype)))
    return total


def solve_mce(mdp: MDP, reward: jax.Array, stats: MCEStatistics) -> MCEGradient:
    """:func:`mce_gradient` on checked inputs: traceable, for jitted trainers."""
    reward = reward.astype(stats.target.dtype)
    log_likelihood, values = _objective(mdp, reward, stats)
    total = _occupancy_total(mdp, reward, stats, values)
    return MCEGradient(log_likelihood, stats.target - total, values[0], total)


@jax.custom_vjp
def _log_likelihood(reward, mdp, stats):
    return _objective(mdp, reward, stats)[0]


def _log_likelihood_fwd(reward, mdp, stats):
    log_likelihood, values = _objective(mdp, reward, stats)
    return log_likelihood, (reward, values, mdp, stats)


def _log_likelihood_bwd(residuals, g):
    reward, values, mdp, stats = residuals
    grad = g * (stats.target - _occupancy_total(mdp, reward, stats, values))
    return grad.astype(reward.dtype), zero_cotangent(mdp), zero_cotangent(stats)


_log_likelihood.defvjp(_log_likelihood_fwd, _log_likelihood_bwd)
_log_likelihood_jit = jax.jit(_log_likelihood)
_solve_mce_jit = jax.jit(solve_mce)


def _prepare(mdp, reward, demos_or_stats, horizon, discount, start):
    reward = jnp.asarray(reward)
    check_reward(mdp, reward)
    dtype = working_dtype(mdp, reward)
    if isinstance(demos_or_stats, MCEStatistics):
        stats = demos_or_stats
        if stats.sources.shape[1] != mdp.num_states:
            raise InputError(f"the statistics are for {stats.sources.shape[1]} states, the MDP has {mdp.num_states}")
    elif horizon is None:
        raise InputError("give the horizon (the number of decisions) with the demonstrations")
    else:
        stats = mce_statistics(mdp, demos_or_stats, horizon, discount=discount, start=start, dtype=dtype)
    return reward.astype(stats.target.dtype), stats


def mce_log_likelihood(
    mdp: MDP,
    reward: Any,
    demos: Demonstrations | MCEStatistics,
    horizon: int | None = None,
    *,
    discount: float | None = None,
    start: str = "demonstrations",
) -> jax.Array:
    """The finite-horizon MCE objective (module docstring), differentiable in ``reward [S]``.

    ``jax.grad`` with respect to the reward is exactly ``target - Σ_t D_t`` (custom VJP: one pass
    back over time for the values, one forward for the occupancy). ``demos`` may be precomputed
    :func:`mce_statistics` (then ``horizon``, ``discount`` and ``start`` come from them).
    """
    reward, stats = _prepare(mdp, reward, demos, horizon, discount, start)
    return _log_likelihood_jit(reward, mdp, stats)


def mce_gradient(
    mdp: MDP,
    reward: Any,
    demos: Demonstrations | MCEStatistics,
    horizon: int | None = None,
    *,
    discount: float | None = None,
    start: str = "demonstrations",
) -> MCEGradient:
    """The objective, its gradient, ``V_0`` and the summed occupancy ``Σ_{t<H} D_t``, in one call."""
    reward, stats = _prepare(mdp, reward, demos, horizon, discount, start)
    return _solve_mce_jit(mdp, reward, stats)
