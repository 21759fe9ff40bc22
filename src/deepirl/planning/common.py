"""What the planners share: their result types, checks of their inputs and the soft backup.

The checks raise :class:`~deepirl.InputError` naming the bad entry; they look at values only when
the array is concrete (under ``jit`` only shapes are checked). :func:`working_dtype` is the dtype a
planner computes in. Inside the loops the per-action quantities are kept as tuples of ``[S]`` arrays
and combined elementwise (:func:`policy_weights`, :func:`q_values`): this lets XLA fuse a whole
sweep into one pass over the states (stacking them into one ``[S, A]`` array and reducing was
several times slower on the grid).
"""

from __future__ import annotations

import warnings
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError, NotConvergedWarning
from ..mdp import MDP, is_concrete

__all__ = [
    "SoftSolution",
    "HardSolution",
    "PolicyValues",
    "Visitation",
    "working_dtype",
    "check_reward",
    "check_policy",
    "check_state_vector",
    "check_actions",
    "warn_if_not_converged",
    "policy_weights",
    "q_values",
    "soft_sweep",
    "soft_solution",
    "zero_cotangent",
]


class SoftSolution(eqx.Module):
    """Soft (maximum-entropy) optimal values: ``v [S]``, ``q [S, A]``, ``log_policy [S, A]``."""

    v: jax.Array
    q: jax.Array
    log_policy: jax.Array
    iterations: jax.Array
    converged: jax.Array

    @property
    def policy(self) -> jax.Array:
        return jnp.exp(self.log_policy)


class HardSolution(eqx.Module):
    """Optimal values ``v [S]``, ``q [S, A]`` and the greedy policy (ties to the lowest action)."""

    v: jax.Array
    q: jax.Array
    actions: jax.Array
    iterations: jax.Array
    converged: jax.Array

    @property
    def policy(self) -> jax.Array:
        """The greedy policy as a one-hot ``[S, A]`` array."""
        return jax.nn.one_hot(self.actions, self.q.shape[1], dtype=self.q.dtype)


class PolicyValues(eqx.Module):
    """The value ``v [S]`` of a fixed policy with its iteration count and convergence flag."""

    v: jax.Array
    iterations: jax.Array
    converged: jax.Array


class Visitation(eqx.Module):
    """Discounted state visitation ``d [S]`` with its iteration count and convergence flag."""

    d: jax.Array
    iterations: jax.Array
    converged: jax.Array


# --- checks --------------------------------------------------------------------------------------


def working_dtype(mdp: MDP, *arrays: Any) -> Any:
    """The dtype a planner computes in: the discount's dtype promoted with those of ``arrays``."""
    return jnp.result_type(mdp.discount.dtype, *[jnp.asarray(a).dtype for a in arrays])


def check_reward(mdp: MDP, reward: jax.Array) -> None:
    """A reward is ``[S]`` and, when concrete, finite."""
    if reward.shape != (mdp.num_states,):
        raise InputError(f"reward must have shape ({mdp.num_states},) = [S], got {tuple(reward.shape)}")
    if is_concrete(reward):
        r = np.asarray(reward)
        bad = ~np.isfinite(r)
        if bad.any():
            raise InputError(f"reward is {r[bad][0]} at state {int(np.argmax(bad))}: rewards must be finite")


def check_policy(mdp: MDP, policy: jax.Array) -> None:
    """A policy is ``[S, A]`` and, when concrete, finite, non-negative, rows summing to 1 (within 1e-5)."""
    expected = (mdp.num_states, mdp.num_actions)
    if policy.shape != expected:
        raise InputError(f"policy must have shape {expected} = [S, A], got {tuple(policy.shape)}")
    if is_concrete(policy):
        p = np.asarray(policy, np.float64)
        bad = ~np.isfinite(p) | (p < 0)
        if bad.any():
            s, a = np.argwhere(bad)[0]
            raise InputError(f"policy(a={a} | s={s}) is {p[s, a]}: must be finite and >= 0")
        # einsum, not sum(axis=1): NumPy reduces a short last axis ~4x slower (41 against 9 ms
        # for a 1024x1024 grid's [S, 5] policy, one core).
        sums = np.einsum("sa->s", p)
        bad = np.abs(sums - 1.0) > 1e-5
        if bad.any():
            s = int(np.argmax(bad))
            raise InputError(f"policy row of state {s} sums to {sums[s]:.9g}, not 1")


def check_state_vector(mdp: MDP, x: jax.Array, name: str) -> None:
    """``x`` (called ``name`` in the error) is ``[S]`` and, when concrete, finite."""
    if x.shape != (mdp.num_states,):
        raise InputError(f"{name} must have shape ({mdp.num_states},) = [S], got {tuple(x.shape)}")
    if is_concrete(x):
        bad = ~np.isfinite(np.asarray(x))
        if bad.any():
            raise InputError(f"{name} is not finite at state {int(np.argmax(bad))}")


def check_actions(mdp: MDP, actions: jax.Array, name: str) -> None:
    """``actions`` (called ``name``) are integers ``[S]`` and, when concrete, in ``0..A-1``."""
    if actions.shape != (mdp.num_states,) or not jnp.issubdtype(actions.dtype, jnp.integer):
        raise InputError(
            f"{name} must be integer actions of shape ({mdp.num_states},) = [S], "
            f"got {actions.dtype} of shape {tuple(actions.shape)}"
        )
    if is_concrete(actions):
        a = np.asarray(actions)
        bad = (a < 0) | (a >= mdp.num_actions)
        if bad.any():
            s = int(np.argmax(bad))
            raise InputError(f"{name} has action {a[s]} at state {s}, outside 0..{mdp.num_actions - 1}")


def warn_if_not_converged(result: Any, what: str) -> None:
    """Warn (:class:`~deepirl.NotConvergedWarning`) when a concrete ``result.converged`` is not all true.

    Called by a public solver on its result, so the warning points at that solver's caller.
    """
    if is_concrete(result.converged) and not bool(np.all(np.asarray(result.converged))):
        warnings.warn(
            f"{what} did not converge within {int(np.max(np.asarray(result.iterations)))} sweeps; "
            "raise max_iter or loosen tol",
            NotConvergedWarning,
            stacklevel=3,
        )


# --- per-action pieces of a sweep ----------------------------------------------------------------


def policy_weights(policy: jax.Array) -> tuple[jax.Array, ...]:
    """The columns ``π(a | ·)`` of a policy ``[S, A]`` as a tuple of ``A`` arrays ``[S]``."""
    return tuple(policy[:, a] for a in range(policy.shape[1]))


def q_values(mdp: MDP, reward: jax.Array, v: jax.Array, discount: jax.Array) -> tuple[jax.Array, ...]:
    """``Q(·, a) = r + γ Σ_s' P(s'|·, a) V(s')`` as a tuple of ``A`` arrays ``[S]``."""
    return tuple(reward + discount * ev for ev in mdp.backup(v))


def soft_sweep(mdp, reward, v, discount, terminal):
    """One soft backup ``V <- log Σ_a exp Q(·, a)``, with ``V = 0`` where ``terminal``."""
    return jnp.where(terminal, 0.0, mdp.soft_backup(reward, v, discount))


def soft_solution(mdp, reward, v, discount, terminal, sweeps, converged) -> SoftSolution:
    """Q, V and log π from the final values; terminal states get V = 0 and a uniform policy."""
    q = jnp.stack(q_values(mdp, reward, v, discount), axis=1)
    log_uniform = -jnp.log(jnp.asarray(mdp.num_actions, q.dtype))
    q = jnp.where(terminal[:, None], log_uniform, q)
    v_out = jax.nn.logsumexp(q, axis=1)
    # log π = Q - V, formed as (Q - max Q) - log Σ exp(Q - max Q): with |V| ~ 1e5 in float32 the
    # rounding of V itself would otherwise leave π summing to 1 only within ~1e-3.
    log_policy = jax.nn.log_softmax(q, axis=1)
    # A state that cannot reach any reward (V = -inf, goal-conditioned only) gets a uniform policy.
    log_policy = jnp.where(jnp.isfinite(v_out)[:, None], log_policy, log_uniform)
    return SoftSolution(v_out, q, log_policy, sweeps, converged)


def zero_cotangent(tree: Any) -> Any:
    """Zero cotangents for the non-differentiated inputs of a custom VJP (``float0`` for integers)."""

    def zero(x):
        x = jnp.asarray(x)
        if jnp.issubdtype(x.dtype, jnp.inexact):
            return jnp.zeros_like(x)
        return np.zeros(x.shape, dtype=jax.dtypes.float0)

    return jax.tree_util.tree_map(zero, tree)
