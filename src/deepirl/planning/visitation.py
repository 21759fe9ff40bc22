"""The discounted state visitation ``D = init + γ P_πᵀ D`` of a policy (SPEC §4.2)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..mdp import MDP
from .common import Visitation, check_policy, check_state_vector, warn_if_not_converged, working_dtype
from .fixed_point import DEFAULT_MAX_ITER, VISITATION_TOL, solve_fixed_point

__all__ = ["state_visitation", "solve_state_visitation", "visitation_sweep"]


def visitation_sweep(push, init, discount, terminal, d):
    """One sweep ``D <- init + γ P_πᵀ D``, ``D = 0`` where ``terminal``.

    ``push`` is ``d -> P_πᵀ d`` as :meth:`~deepirl.mdp.MDP.policy_push` gives it: built once per
    solve, outside the loop, so a sweep does only the work that depends on ``d``.
    """
    return jnp.where(terminal, 0.0, init + discount * push(d))


def solve_state_visitation(mdp, policy, init, init_d, tol, max_iter) -> Visitation:
    """:func:`state_visitation` on checked inputs, not jitted (traced by the caller's ``jit``).

    Computes in ``init_d``'s dtype; ``max_iter`` must be static.
    """
    dtype = init_d.dtype
    push = mdp.policy_push(policy.astype(dtype))
    discount = mdp.discount.astype(dtype)
    step = functools.partial(visitation_sweep, push, init.astype(dtype), discount, mdp.terminal)
    d, sweeps, converged = solve_fixed_point(step, init_d, tol, max_iter, rule="mass")
    return Visitation(d, sweeps, converged)


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _state_visitation(mdp, policy, init, init_d, tol, max_iter):
    return solve_state_visitation(mdp, policy, init, init_d, tol, max_iter)


def state_visitation(
    mdp: MDP,
    policy: jax.Array,
    init: jax.Array,
    *,
    tol: float = VISITATION_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    init_d: jax.Array | None = None,
) -> Visitation:
    """Discounted state visitation ``D = init + γ P_πᵀ D`` (SPEC §4.2).

    ``policy`` is ``[S, A]``, ``init`` a vector ``[S]`` (a start distribution, or the
    demonstration-derived initial term, which may be negative). Iterates from ``init_d`` (default
    ``init``) until ``Σ|ΔD| <= tol · Σ|D|``: the tolerance is relative to the total mass, so a start
    distribution on a million states (D ~ 1e-6 per state) and demonstration counts (D ~ 1-10) are
    solved to the same relative accuracy, ``Σ|D - D*| <= tol γ / (1 - γ) · Σ|D|`` (the update is a
    γ-contraction in that norm; tested from 8×8 to 1024×1024). Mass reaching a terminal state leaves
    the MDP (D = 0 there).
    For a distribution ``init`` and no terminal states, ``Σ D = Σ init / (1 - γ)``.

    Args:
        mdp: the MDP (its ``discount``, ``terminal`` and transitions are used; ``start`` is not: pass
            ``mdp.start`` as ``init`` for the visitation from the start distribution).
        policy: ``π(a|s)`` ``[S, A]``, finite, non-negative, rows summing to 1 (within 1e-5).
        init: the initial term ``[S]``, finite; any sign.
        tol: the stopping tolerance, relative to the mass: a sweep's ``Σ|ΔD|`` against ``Σ|D|``.
        max_iter: the cap on sweeps (a Python int, static under ``jit``).
        init_d: the visitation ``[S]`` to start from (a warm start), finite; None: ``init``.

    Returns:
        :class:`~deepirl.planning.Visitation`: ``d [S]`` (0 at terminal states), ``iterations`` (int32
        scalar: sweeps) and ``converged`` (bool scalar). Computed in the dtype of ``policy`` and ``init``
        promoted with the discount's. Stopping at ``max_iter`` gives ``converged`` False and, called eagerly,
        a :class:`~deepirl.NotConvergedWarning`.

    Raises:
        InputError: ``policy``, ``init`` or ``init_d`` has the wrong shape or (when concrete) bad values.
    """
    policy = jnp.asarray(policy)
    init = jnp.asarray(init)
    check_policy(mdp, policy)
    check_state_vector(mdp, init, "init")
    dtype = working_dtype(mdp, policy, init)
    init_d = init.astype(dtype) if init_d is None else jnp.asarray(init_d, dtype)
    check_state_vector(mdp, init_d, "init_d")
    result = _state_visitation(mdp, policy, init, init_d, tol, max_iter)
    warn_if_not_converged(result, "state visitation")
    return result
