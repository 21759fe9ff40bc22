"""Finite-horizon soft values and time-indexed occupancy (the MCE IRL planner; docs/interop.md).

With a horizon of ``H`` decisions at times ``t = 0 .. H-1`` and a discount ``γ``:

    Q_t(s, a) = r(s) + γ Σ_s' P(s'|s, a) V_{t+1}(s'),   V_t(s) = log Σ_a exp Q_t(s, a),   V_H = 0,

so the last step is ``Q_{H-1} = r`` and its policy is uniform (the reward of the state reached after
the last decision is not collected). ``π_t = exp(Q_t - V_t)``. Terminal states keep ``V_t = 0`` and a
uniform policy, and occupancy that reaches them leaves the MDP, as in the discounted solvers.

The time-indexed occupancy of a policy from a start distribution ``D_0`` is
``D_{t+1}(s') = Σ_{s,a} D_t(s) π_t(a|s) P(s'|s, a)`` for ``t = 0 .. H-1`` — ``H + 1`` rows, the last
being where the process is after its last decision — and its discounted total is
``Σ_{t=0}^{H} γ^t D_t``. These are exactly the quantities of imitation's ``mce_partition_fh`` and
``mce_occupancy_measures`` (tests compare them to 1e-8 on a committed fixture).

Each step is one backup (or one push) over all states, written per action as the discounted
solvers' sweeps are, and the ``H`` steps run in one ``lax.scan``: no tolerance, no iteration cap.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..mdp import MDP, is_concrete
from .common import check_reward, policy_weights, q_values, working_dtype

__all__ = [
    "FiniteHorizonSolution",
    "finite_horizon_soft_values",
    "finite_horizon_occupancy",
    "solve_finite_horizon_values",
    "finite_horizon_policy_step",
    "check_horizon",
    "check_discount",
]


class FiniteHorizonSolution(eqx.Module):
    """Time-indexed soft values ``v [H, S]``, ``q [H, S, A]`` and ``log_policy [H, S, A]``."""

    v: jax.Array
    q: jax.Array
    log_policy: jax.Array

    @property
    def policy(self) -> jax.Array:
        return jnp.exp(self.log_policy)

    @property
    def horizon(self) -> int:
        return self.v.shape[0]


def check_horizon(horizon: Any) -> int:
    """A horizon is a positive integer number of decisions."""
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or int(horizon) < 1:
        raise InputError(f"horizon must be a positive integer (the number of decisions), got {horizon!r}")
    return int(horizon)


def check_discount(mdp: MDP, discount: Any) -> jax.Array:
    """The finite-horizon discount: the MDP's when ``None``, else a number in ``[0, 1]``.

    A finite horizon allows ``γ = 1`` on any MDP (the sums are finite), which the discounted solvers
    refuse without terminal states; so the discount is an argument here rather than a change of MDP.
    """
    if discount is None:
        return mdp.discount
    value = float(discount)
    if not np.isfinite(value) or not 0.0 <= value <= 1.0:
        raise InputError(f"discount must lie in [0, 1], got {discount!r}")
    return jnp.asarray(value, mdp.discount.dtype)


def finite_horizon_policy_step(mdp: MDP, reward: jax.Array, v_next: jax.Array, discount: jax.Array):
    """``(Q_t [S, A], log π_t [S, A], V_t [S])`` from ``V_{t+1}``; terminal states get V = 0, π uniform."""
    q = jnp.stack(q_values(mdp, reward, v_next, discount), axis=1)
    log_uniform = -jnp.log(jnp.asarray(mdp.num_actions, q.dtype))
    q = jnp.where(mdp.terminal[:, None], log_uniform, q)
    log_policy = jax.nn.log_softmax(q, axis=1)
    v = jnp.where(mdp.terminal, 0.0, jax.nn.logsumexp(q, axis=1))
    return q, log_policy, v


def solve_finite_horizon_values(mdp: MDP, reward: jax.Array, horizon: int, discount: jax.Array) -> jax.Array:
    """The values ``V_0 .. V_H`` as one ``[H + 1, S]`` array (``V_H = 0``); traceable, ``horizon`` static.

    Only the values are kept: a caller recomputes ``π_t`` from ``V_{t+1}`` when it needs it, so the
    memory is ``(H + 1) S`` rather than ``H S A``.
    """
    discount = discount.astype(reward.dtype)

    def backward(v_next, _):
        v = jnp.where(mdp.terminal, 0.0, mdp.soft_backup(reward, v_next, discount))
        return v, v

    v_last = jnp.zeros((mdp.num_states,), reward.dtype)
    _, v_earlier = jax.lax.scan(backward, v_last, None, length=horizon)
    # scan ran t = H-1 down to 0: reverse into time order and append V_H.
    return jnp.concatenate([v_earlier[::-1], v_last[None]], axis=0)


@functools.partial(jax.jit, static_argnames=("horizon",))
def _finite_horizon_soft_values(mdp, reward, horizon, discount):
    values = solve_finite_horizon_values(mdp, reward, horizon, discount)
    step = jax.vmap(lambda v_next: finite_horizon_policy_step(mdp, reward, v_next, discount))
    q, log_policy, v = step(values[1:])
    return FiniteHorizonSolution(v, q, log_policy)


def finite_horizon_soft_values(mdp: MDP, reward: Any, horizon: int, *, discount: float | None = None) -> FiniteHorizonSolution:
    """Soft values, Q-values and the MaxEnt policy for ``horizon`` decisions (this module's recursion).

    ``discount`` defaults to the MDP's; ``γ = 1`` is allowed. Row ``t`` of each array is time ``t``.
    """
    horizon = check_horizon(horizon)
    reward = jnp.asarray(reward)
    check_reward(mdp, reward)
    dtype = working_dtype(mdp, reward)
    return _finite_horizon_soft_values(mdp, reward.astype(dtype), horizon, check_discount(mdp, discount).astype(dtype))


def _push_policy(mdp: MDP, policy: jax.Array, d: jax.Array) -> jax.Array:
    """One step of occupancy: ``Σ_{s,a} d(s) π(a|s) P(·|s, a)``, nothing left in terminal states."""
    moved = mdp.push([p * d for p in policy_weights(policy)])
    return jnp.where(mdp.terminal, 0.0, moved)


@jax.jit
def _finite_horizon_occupancy(mdp, policy, start, discount):
    def forward(d, pi):
        d_next = _push_policy(mdp, pi, d)
        return d_next, d_next

    _, later = jax.lax.scan(forward, start, policy)
    d = jnp.concatenate([start[None], later], axis=0)
    weights = discount ** jnp.arange(d.shape[0], dtype=d.dtype)
    return d, jnp.tensordot(weights, d, axes=1)


def finite_horizon_occupancy(
    mdp: MDP, policy: Any, *, start: Any | None = None, discount: float | None = None
) -> tuple[jax.Array, jax.Array]:
    """``(D [H + 1, S], Σ_t γ^t D_t [S])``: where a time-indexed policy ``[H, S, A]`` is at each time.

    ``start`` defaults to the MDP's start distribution; ``discount`` to the MDP's (it only weights
    the total). Row ``H`` is the state after the last decision.
    """
    policy = jnp.asarray(policy)
    if policy.ndim != 3 or policy.shape[1:] != (mdp.num_states, mdp.num_actions):
        raise InputError(
            f"a time-indexed policy must have shape [H, {mdp.num_states}, {mdp.num_actions}] = [H, S, A], "
            f"got {tuple(policy.shape)}"
        )
    if is_concrete(policy):
        p = np.asarray(policy, np.float64)
        bad = ~np.isfinite(p) | (p < 0)
        if bad.any():
            t, s, a = np.argwhere(bad)[0]
            raise InputError(f"policy_t(a={a} | s={s}) at t={t} is {p[t, s, a]}: must be finite and >= 0")
        sums = p.sum(axis=2)
        bad = np.abs(sums - 1.0) > 1e-5
        if bad.any():
            t, s = np.argwhere(bad)[0]
            raise InputError(f"policy row of state {s} at time {t} sums to {sums[t, s]:.9g}, not 1")
    start = mdp.start if start is None else jnp.asarray(start)
    if start.shape != (mdp.num_states,):
        raise InputError(f"start must have shape ({mdp.num_states},) = [S], got {tuple(start.shape)}")
    dtype = working_dtype(mdp, policy, start)
    return _finite_horizon_occupancy(
        mdp, policy.astype(dtype), start.astype(dtype), check_discount(mdp, discount).astype(dtype)
    )
