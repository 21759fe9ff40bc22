"""The MaxEnt IRL objective and its exact gradient (SPEC §4.2, the paper's Algorithm 1 lines 4-7).

``L_D(r) = Σ_{s,a} μ_D(s,a) log π_r(a|s)`` with ``π_r`` the discounted soft-optimal policy. Its gradient
with respect to the state rewards is exactly ``μ_D - D`` where ``μ_D(s)`` counts demonstrated visits
and ``D`` is the discounted visitation of ``π_r`` started from the demonstration-derived term

    init(s) = μ_D(s) - γ Σ_{i,t} P(s | s_it, a_it).

This is computed by one soft value iteration (forward) and one visitation solve (backward), never by
differentiating through solver iterations. Two entry points share that code:

* :func:`maxent_log_likelihood` — a scalar with a custom VJP, so any reward model trains with
  ``jax.grad(lambda θ: maxent_log_likelihood(mdp, model(θ, features), demos))``;
* :func:`maxent_gradient` — the value, ``∂L/∂r`` and the solver state, for trainers that warm-start
  value iteration and visitation from the previous step.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .demos import Demonstrations
from .mdp import MDP
from .planning import DEFAULT_MAX_ITER, VALUE_TOL, VISITATION_TOL
from .planning.common import check_reward, check_state_vector, warn_if_not_converged, working_dtype, zero_cotangent
from .planning.values import solve_soft_value_iteration
from .planning.visitation import solve_state_visitation

__all__ = [
    "MaxEntStatistics", "MaxEntGradient", "maxent_statistics", "maxent_log_likelihood", "maxent_gradient",
    "solve_maxent", "log_likelihood_and_policy", "visitation_tol_for",
]


class MaxEntStatistics(eqx.Module):
    """What the demonstrations contribute to the objective: counts and the visitation initial term."""

    pair_counts: jax.Array  # μ_D(s, a) [S, A]
    state_counts: jax.Array  # μ_D(s) [S]
    init: jax.Array  # μ_D(s) - γ Σ_{i,t} P(s | s_it, a_it)  [S]


class MaxEntGradient(eqx.Module):
    """Result of :func:`maxent_gradient`: ``L_D``, ``∂L_D/∂r = μ_D - D`` and the solver state."""

    log_likelihood: jax.Array
    grad: jax.Array
    v: jax.Array  # soft values, a warm start for the next solve
    visitation: jax.Array  # D, a warm start for the next visitation solve
    value_sweeps: jax.Array
    visitation_sweeps: jax.Array
    converged: jax.Array

    @property
    def iterations(self) -> jax.Array:
        return jnp.maximum(self.value_sweeps, self.visitation_sweeps)


def visitation_tol_for(tol: float) -> float:
    """The visitation tolerance that goes with a soft value iteration tolerance of ``tol``.

    For methods with one accuracy knob (the baselines' ``solver_tolerance``): the defaults' ratio,
    ``VISITATION_TOL / VALUE_TOL`` (1e-4 nats ↔ 1e-5 of the visitation's mass), kept at any ``tol``.
    """
    return float(tol) * VISITATION_TOL / VALUE_TOL


def maxent_statistics(mdp: MDP, demos: Demonstrations, dtype: Any = None) -> MaxEntStatistics:
    """Demonstration counts and the initial term of the visitation recursion (SPEC §4.2).

    They depend only on the demonstrations and dynamics, so a trainer computes them once.
    ``Σ init = NT (1 - γ)`` when no terminal state is reached, so ``Σ D = NT = Σ μ_D``.
    """
    dtype = working_dtype(mdp) if dtype is None else dtype
    return _statistics(mdp, demos, jnp.dtype(dtype))


@functools.partial(jax.jit, static_argnames=("dtype",))
def _statistics(mdp: MDP, demos: Demonstrations, dtype: Any) -> MaxEntStatistics:
    pairs = demos.state_action_counts(mdp.num_states, mdp.num_actions, dtype)
    states = pairs.sum(axis=1)
    init = states - mdp.discount.astype(dtype) * mdp.push_state_action(pairs)
    return MaxEntStatistics(pairs, states, init)


def log_likelihood_and_policy(mdp, reward, stats, init_v, tol, max_iter):
    """Forward half: soft value iteration and ``L_D``, ``(log_likelihood, SoftSolution)``.

    Unchecked and traceable, for code that calls it inside its own jitted function (the trainer's
    step); :func:`maxent_log_likelihood` is the checked entry point.
    """
    solution = solve_soft_value_iteration(mdp, reward, init_v, tol, max_iter)
    return jnp.sum(stats.pair_counts * solution.log_policy), solution


def _visitation(mdp, solution, stats, init_d, tol, max_iter):
    """Backward half: the visitation ``D`` from the demonstration-derived initial term.

    ``tol`` is relative to the total mass ``Σ|D|`` (docs/conventions.md, "Stopping rules").
    """
    visitation = solve_state_visitation(mdp, solution.policy, stats.init, init_d, tol, max_iter)
    return visitation.d, visitation.iterations, visitation.converged


def solve_maxent(mdp, reward, stats, init_v, init_d, tol, max_iter, visitation_tol=VISITATION_TOL) -> MaxEntGradient:
    """:func:`maxent_gradient` without its checks and warnings: traceable, for jitted trainers.

    ``stats`` from :func:`maxent_statistics`; ``init_v`` / ``init_d`` the warm starts; ``tol`` and
    ``visitation_tol`` as in :func:`maxent_gradient`.
    """
    log_likelihood, solution = log_likelihood_and_policy(mdp, reward, stats, init_v, tol, max_iter)
    d, d_sweeps, d_converged = _visitation(mdp, solution, stats, init_d, visitation_tol, max_iter)
    return MaxEntGradient(
        log_likelihood,
        stats.state_counts - d,
        solution.v,
        d,
        solution.iterations,
        d_sweeps,
        solution.converged & d_converged,
    )


def _prepare(mdp, reward, demos, init_v, init_d):
    reward = jnp.asarray(reward)
    check_reward(mdp, reward)
    demos.validate(mdp)
    dtype = working_dtype(mdp, reward)
    reward = reward.astype(dtype)  # so the custom VJP's cotangent has the solver's dtype
    stats = maxent_statistics(mdp, demos, dtype)
    init_v = jnp.zeros((mdp.num_states,), dtype) if init_v is None else jnp.asarray(init_v, dtype)
    # The visitation equals μ_D at the MaxEnt optimum, so the counts are a good first guess.
    init_d = stats.state_counts if init_d is None else jnp.asarray(init_d, dtype)
    check_state_vector(mdp, init_v, "init_v")
    check_state_vector(mdp, init_d, "init_d")
    return reward, stats, init_v, init_d


_maxent_gradient_jit = jax.jit(solve_maxent, static_argnames=("max_iter",))


def maxent_gradient(
    mdp: MDP,
    reward: jax.Array,
    demos: Demonstrations,
    *,
    tol: float = VALUE_TOL,
    visitation_tol: float = VISITATION_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    init_v: jax.Array | None = None,
    init_d: jax.Array | None = None,
) -> MaxEntGradient:
    """``L_D``, its exact gradient ``μ_D - D`` with respect to ``reward [S]``, and the solver state.

    ``tol`` is soft value iteration's (absolute, in nats), ``visitation_tol`` the visitation's
    (relative to its total mass ``Σ|D|``): docs/conventions.md, "Stopping rules".
    ``init_v`` / ``init_d`` warm-start soft value iteration and the visitation solve (pass the
    previous step's ``.v`` / ``.visitation``); defaults are ``V = 0`` and ``D = μ_D``.

    Args:
        mdp: the MDP (discount, terminal states and transitions).
        reward: the state reward ``[S]``, finite; computed in its dtype promoted with the discount's.
        demos: the :class:`~deepirl.Demonstrations`, checked by ``demos.validate(mdp)``; only in-mask pairs count.
        tol: soft value iteration's tolerance on a sweep's ``max|ΔV|``, absolute, in nats.
        visitation_tol: the visitation's tolerance on a sweep's ``Σ|ΔD|``, relative to ``Σ|D|``.
        max_iter: the cap on sweeps of each of the two solves (a Python int, static).
        init_v: soft values ``[S]`` to start from; None: 0.
        init_d: a visitation ``[S]`` to start from; None: the demonstrated state counts ``μ_D``.

    Returns:
        :class:`MaxEntGradient`: ``log_likelihood`` (scalar ``Σ_{s,a} μ_D(s,a) log π_r(a|s)``), ``grad [S]``
        (``μ_D - D``), ``v [S]`` and ``visitation [S]`` (the solutions, warm starts for the next call),
        ``value_sweeps`` / ``visitation_sweeps`` (int32 scalars; ``.iterations`` is their maximum) and
        ``converged`` (bool: both solves met their tolerance; if not, called eagerly, a
        :class:`~deepirl.NotConvergedWarning`).

    Raises:
        InputError: ``reward``, ``init_v`` or ``init_d`` is not ``[S]`` or not finite, or ``demos`` is not
            possible under ``mdp`` or holds no pair (values are checked only when concrete, not under ``jit``).
    """
    reward, stats, init_v, init_d = _prepare(mdp, reward, demos, init_v, init_d)
    result = _maxent_gradient_jit(mdp, reward, stats, init_v, init_d, tol, max_iter, visitation_tol)
    warn_if_not_converged(result, "MaxEnt gradient (soft value iteration or visitation)")
    return result


@functools.partial(jax.custom_vjp, nondiff_argnums=(5, 6, 7))
def _log_likelihood(reward, mdp, stats, init_v, init_d, tol, max_iter, visitation_tol):
    return log_likelihood_and_policy(mdp, reward, stats, init_v, tol, max_iter)[0]


def _log_likelihood_fwd(reward, mdp, stats, init_v, init_d, tol, max_iter, visitation_tol):
    log_likelihood, solution = log_likelihood_and_policy(mdp, reward, stats, init_v, tol, max_iter)
    return log_likelihood, (solution, mdp, stats, init_v, init_d)


def _log_likelihood_bwd(tol, max_iter, visitation_tol, residuals, g):
    solution, mdp, stats, init_v, init_d = residuals
    d, _, _ = _visitation(mdp, solution, stats, init_d, visitation_tol, max_iter)
    grad = g * (stats.state_counts - d)
    zeros = [zero_cotangent(x) for x in (mdp, stats, init_v, init_d)]
    return (grad.astype(solution.v.dtype), *zeros)


_log_likelihood.defvjp(_log_likelihood_fwd, _log_likelihood_bwd)
# Jitted whole so that eager calls compile once; under a caller's jit this is inlined.
_log_likelihood_jit = jax.jit(_log_likelihood, static_argnames=("tol", "max_iter", "visitation_tol"))


def maxent_log_likelihood(
    mdp: MDP,
    reward: jax.Array,
    demos: Demonstrations,
    *,
    tol: float = VALUE_TOL,
    visitation_tol: float = VISITATION_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    init_v: jax.Array | None = None,
    init_d: jax.Array | None = None,
) -> jax.Array:
    """MaxEnt log-likelihood ``L_D = Σ_{i,t} log π_r(a_it | s_it)``, differentiable in ``reward``.

    ``jax.grad`` of it with respect to ``reward [S]`` is exactly ``μ_D - D`` (custom VJP: one soft
    value iteration and one visitation solve); the MDP and the demonstrations get zero cotangents.
    Only first derivatives are defined. ``init_v`` / ``init_d`` warm-start the two solves; ``tol``
    and ``visitation_tol`` are as in :func:`maxent_gradient`.

    Args:
        mdp: the MDP (discount, terminal states and transitions).
        reward: the state reward ``[S]``, finite; computed in its dtype promoted with the discount's.
        demos: the :class:`~deepirl.Demonstrations`, checked by ``demos.validate(mdp)``; only in-mask pairs count.
        tol: soft value iteration's tolerance on a sweep's ``max|ΔV|``, absolute, in nats (static).
        visitation_tol: the backward visitation's tolerance on ``Σ|ΔD|``, relative to ``Σ|D|`` (static).
        max_iter: the cap on sweeps of each solve (a Python int, static).
        init_v: soft values ``[S]`` to start from; None: 0.
        init_d: a visitation ``[S]`` for the backward solve to start from; None: the state counts ``μ_D``.

    Returns:
        The scalar ``L_D`` (summed, not averaged, over the pairs). Whether the solves converged is not
        reported and no warning is issued: use :func:`maxent_gradient` for that.

    Raises:
        InputError: as :func:`maxent_gradient`.
    """
    reward, stats, init_v, init_d = _prepare(mdp, reward, demos, init_v, init_d)
    return _log_likelihood_jit(reward, mdp, stats, init_v, init_d, tol, max_iter, visitation_tol)
