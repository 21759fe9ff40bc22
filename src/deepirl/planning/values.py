"""Values of an MDP: soft and hard value iteration, policy evaluation and exact policy iteration.

Each solver is a checked public function of ``(mdp, reward, ...)`` that calls a jitted solve and
warns (:class:`~deepirl.NotConvergedWarning`) when it did not converge. The ``solve_*`` functions
are those solves on checked inputs, for other modules that trace them inside their own jitted
functions: no checks, no warnings, solver settings positional.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..errors import InputError
from ..mdp import MDP
from .common import (
    HardSolution,
    PolicyValues,
    SoftSolution,
    check_actions,
    check_policy,
    check_reward,
    check_state_vector,
    policy_weights,
    q_values,
    soft_solution,
    soft_sweep,
    warn_if_not_converged,
    working_dtype,
)
from .fixed_point import DEFAULT_MAX_ITER, HARD_VALUE_TOL, ULPS, VALUE_TOL, iterate_fixed_point, solve_fixed_point

__all__ = [
    "soft_value_iteration",
    "value_iteration",
    "policy_evaluation",
    "policy_iteration",
    "DEFAULT_MAX_POLICY_ITER",
    "solve_soft_value_iteration",
    "solve_policy_evaluation",
    "solve_policy_iteration",
]


# --- discounted soft value iteration (SPEC §4.1) -------------------------------------------------


def solve_soft_value_iteration(mdp, reward, init_v, tol, max_iter) -> SoftSolution:
    """:func:`soft_value_iteration` on checked inputs, not jitted (traced by the caller's ``jit``).

    Computes in ``init_v``'s dtype; ``max_iter`` must be static.
    """
    reward = reward.astype(init_v.dtype)
    discount = mdp.discount.astype(init_v.dtype)
    step = functools.partial(soft_sweep, mdp, reward, discount=discount, terminal=mdp.terminal)
    v, sweeps, converged = solve_fixed_point(step, init_v, tol, max_iter)
    return soft_solution(mdp, reward, v, discount, mdp.terminal, sweeps, converged)


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _soft_value_iteration(mdp, reward, init_v, tol, max_iter):
    return solve_soft_value_iteration(mdp, reward, init_v, tol, max_iter)


def soft_value_iteration(
    mdp: MDP,
    reward: jax.Array,
    *,
    tol: float = VALUE_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
    init_v: jax.Array | None = None,
) -> SoftSolution:
    """Discounted soft value iteration to convergence (SPEC §4.1).

    ``Q(s,a) = r(s) + γ Σ_s' P(s'|s,a) V(s')``, ``V(s) = log Σ_a exp Q(s,a)``, from ``V = 0`` or
    ``init_v`` (a warm start), until ``max_s |ΔV| <= tol`` — absolute, in nats (the values are
    log-sums at temperature 1); then ``max|V - V*| <= tol γ / (1 - γ)``. Terminal states keep ``V = 0``.
    Returns ``SoftSolution(v, q, log_policy, iterations, converged)`` with ``π = exp(Q - V)``.

    Args:
        mdp: the MDP (its ``discount``, ``terminal`` and transitions are used; ``start`` is not).
        reward: the state reward ``[S]``, finite. Computed in its dtype promoted with the discount's.
        tol: the stopping tolerance on ``max_s |ΔV|`` of one sweep, absolute, in nats.
        max_iter: the cap on sweeps (a Python int, static under ``jit``).
        init_v: the values ``[S]`` to start from, finite; None: ``V = 0``.

    Returns:
        :class:`~deepirl.planning.SoftSolution`: ``v [S]``, ``q [S, A]``, ``log_policy [S, A]``, ``iterations``
        (int32 scalar: sweeps) and ``converged`` (bool scalar); ``.policy`` is ``exp(log_policy)``. A terminal
        state has ``v = 0``, ``q = -log A`` and the uniform policy. Stopping at ``max_iter`` gives
        ``converged`` False and, called eagerly, a :class:`~deepirl.NotConvergedWarning`.

    Raises:
        InputError: ``reward`` or ``init_v`` is not ``[S]`` or (when concrete) not finite.
    """
    reward = jnp.asarray(reward)
    check_reward(mdp, reward)
    dtype = working_dtype(mdp, reward)
    init_v = jnp.zeros((mdp.num_states,), dtype) if init_v is None else jnp.asarray(init_v, dtype)
    check_state_vector(mdp, init_v, "init_v")
    result = _soft_value_iteration(mdp, reward, init_v, tol, max_iter)
    warn_if_not_converged(result, "soft value iteration")
    return result


# --- hard value iteration and policy evaluation (SPEC §4.4) --------------------------------------


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _value_iteration(mdp, reward, tol, max_iter):
    dtype = working_dtype(mdp, reward)
    reward = reward.astype(dtype)
    discount = mdp.discount.astype(dtype)

    def step(v):
        v_new = functools.reduce(jnp.maximum, q_values(mdp, reward, v, discount))
        return jnp.where(mdp.terminal, 0.0, v_new)

    v0 = jnp.zeros((mdp.num_states,), dtype)
    v, sweeps, converged = iterate_fixed_point(step, v0, tol, max_iter, rule="relative")
    q = jnp.stack(q_values(mdp, reward, v, discount), axis=1)
    actions = jnp.argmax(q, axis=1)  # first maximum: ties go to the lowest index (stay on grids)
    return HardSolution(v, q, actions.astype(jnp.int32), sweeps, converged)


def value_iteration(
    mdp: MDP, reward: jax.Array, *, tol: float = HARD_VALUE_TOL, max_iter: int = DEFAULT_MAX_ITER
) -> HardSolution:
    """Hard (standard) value iteration from ``V = 0``; greedy policy (SPEC §4.4).

    Stops when ``max|ΔV| <= tol · max|V|``: relative, because ``V`` scales with the reward (a cost
    map in metres or in millimetres gives the same policy with the same number of sweeps).

    The greedy action is the first maximiser of ``Q(s, ·)``: ties go to the lowest action index,
    which is ``stay`` on grids. Terminal states keep ``V = 0`` (their action is irrelevant).

    Args:
        mdp: the MDP (its ``discount``, ``terminal`` and transitions are used; ``start`` is not).
        reward: the state reward ``[S]``, finite. Computed in its dtype promoted with the discount's.
        tol: the stopping tolerance, relative: a sweep's ``max|ΔV|`` against ``max|V|``.
        max_iter: the cap on sweeps (a Python int, static under ``jit``).

    Returns:
        :class:`~deepirl.planning.HardSolution`: ``v [S]``, ``q [S, A]``, the greedy ``actions [S]`` (int32),
        ``iterations`` (int32 scalar: sweeps) and ``converged`` (bool scalar); ``.policy`` is the one-hot
        ``[S, A]`` greedy policy. Stopping at ``max_iter`` gives ``converged`` False and, called eagerly, a
        :class:`~deepirl.NotConvergedWarning`.

    Raises:
        InputError: ``reward`` is not ``[S]`` or (when concrete) not finite.
    """
    reward = jnp.asarray(reward)
    check_reward(mdp, reward)
    result = _value_iteration(mdp, reward, tol, max_iter)
    warn_if_not_converged(result, "value iteration")
    return result


@functools.partial(jax.jit, static_argnames=("max_iter",))
def solve_policy_evaluation(mdp, reward, policy, tol, max_iter) -> PolicyValues:
    """:func:`policy_evaluation` on checked inputs, jitted: :class:`PolicyValues` ``(v, iterations, converged)``.

    Computes in the working dtype of ``reward`` and ``policy``; ``max_iter`` is static.
    """
    dtype = working_dtype(mdp, reward, policy)
    reward = reward.astype(dtype)
    pi = policy_weights(policy.astype(dtype))
    discount = mdp.discount.astype(dtype)

    def step(v):
        q = q_values(mdp, reward, v, discount)
        v_new = functools.reduce(jnp.add, [p * qa for p, qa in zip(pi, q)])
        return jnp.where(mdp.terminal, 0.0, v_new)

    v, sweeps, converged = solve_fixed_point(step, jnp.zeros((mdp.num_states,), dtype), tol, max_iter, rule="relative")
    return PolicyValues(v, sweeps, converged)


def policy_evaluation(
    mdp: MDP,
    reward: jax.Array,
    policy: jax.Array,
    *,
    tol: float = 1e-10,
    max_iter: int = DEFAULT_MAX_ITER,
) -> jax.Array:
    """Value ``V^π [S]`` of a stochastic (or one-hot) policy ``[S, A]`` under ``reward``.

    Solves ``V = r + γ P_π V`` by iteration until ``max|ΔV| <= tol · max|V|`` (relative: ``V`` scales
    with the reward; default 1e-10, or the dtype's resolution). Terminal states have value 0.
    """
    reward = jnp.asarray(reward)
    policy = jnp.asarray(policy)
    check_reward(mdp, reward)
    check_policy(mdp, policy)
    result = solve_policy_evaluation(mdp, reward, policy, tol, max_iter)
    warn_if_not_converged(result, "policy evaluation")
    return result.v


# --- exact hard policy iteration (SPEC §8.1, the NPB-FIRL likelihood's solver) ---------------------

#: Cap on policy-improvement rounds. From a cold start a 32x32 grid needs ~5-10 rounds; warm-started
#: from a nearby reward's policy, 1-3. The cap only stops a policy that keeps changing.
DEFAULT_MAX_POLICY_ITER = 1_000


def _select_action_values(actions: jax.Array, q: tuple[jax.Array, ...]) -> jax.Array:
    """``q[actions[s]][s]`` for a deterministic policy, elementwise (fuses into the sweep)."""
    return functools.reduce(jnp.add, [jnp.where(actions == a, qa, 0.0) for a, qa in enumerate(q)])


def _improvement_margin(v: jax.Array, tol: jax.Array, discount: jax.Array) -> jax.Array:
    """How much better than the current action another must be before policy iteration switches.

    The evaluation stops at ``max|ΔV| <= tol · max|V|`` (relative) plus the dtype allowance of the
    stopping rules (``ULPS · eps · max|V|``, :mod:`~deepirl.planning.fixed_point`), so ``V^π`` is
    off by at most ``(tol + allowance) γ / (1 − γ)`` with the
    threshold taken in value units, and Q by about as much. Switching only on a
    gain above twice that bound keeps rounding noise between (near-)tied actions from changing the
    policy forever; the policy is then optimal to within that margin, ``V^π ≥ V* − margin / (1 − γ)``.
    ``1 − γ`` is floored at 0.01 for episodic problems with ``γ = 1``.
    """
    info = jnp.finfo(v.dtype)
    threshold = (tol + ULPS * info.eps) * jnp.max(jnp.abs(v))
    return 2.0 * threshold / jnp.maximum(1.0 - discount, 0.01)


@functools.partial(jax.jit, static_argnames=("max_iter", "max_policy_iter"))
def solve_policy_iteration(mdp, reward, init_actions, init_v, tol, max_iter, max_policy_iter) -> HardSolution:
    """:func:`policy_iteration` on checked inputs, jitted, warm-started at ``(init_actions, init_v)``.

    Computes in ``init_v``'s dtype; ``init_actions`` are int32; ``max_iter`` and ``max_policy_iter``
    are static.
    """
    dtype = init_v.dtype
    reward = reward.astype(dtype)
    discount = mdp.discount.astype(dtype)
    tol = jnp.asarray(tol, dtype)

    def evaluate(actions, v0):
        def step(v):
            v_new = _select_action_values(actions, q_values(mdp, reward, v, discount))
            return jnp.where(mdp.terminal, 0.0, v_new)

        return solve_fixed_point(step, v0, tol, max_iter, rule="relative")

    def cond(state):
        rounds, _, _, changed, _ = state
        return changed & (rounds < max_policy_iter)

    def body(state):
        rounds, actions, v, _, evaluated = state
        v, _, ok = evaluate(actions, v)
        q = q_values(mdp, reward, v, discount)
        best_value = functools.reduce(jnp.maximum, q)
        best = jnp.argmax(jnp.stack(q, axis=1), axis=1).astype(jnp.int32)
        gain = best_value - _select_action_values(actions, q)
        improve = (gain > _improvement_margin(v, tol, discount)) & ~mdp.terminal
        return rounds + 1, jnp.where(improve, best, actions), v, jnp.any(improve), evaluated & ok

    init = (jnp.asarray(0, jnp.int32), init_actions, init_v, jnp.asarray(True), jnp.asarray(True))
    rounds, _, v, changed, evaluated = jax.lax.while_loop(cond, body, init)
    q = jnp.stack(q_values(mdp, reward, v, discount), axis=1)
    actions = jnp.argmax(q, axis=1).astype(jnp.int32)  # first maximum: ties to the lowest index
    return HardSolution(v, q, actions, rounds, ~changed & evaluated)


def policy_iteration(
    mdp: MDP,
    reward: jax.Array,
    *,
    init_policy: jax.Array | None = None,
    init_v: jax.Array | None = None,
    tol: float = 1e-10,
    max_iter: int = DEFAULT_MAX_ITER,
    max_policy_iter: int = DEFAULT_MAX_POLICY_ITER,
) -> HardSolution:
    """Exact hard policy iteration: the optimal values, Q and greedy deterministic policy (SPEC §8.1).

    Alternates exact policy evaluation ``V^π = r + γ P_π V^π`` with greedy improvement until no state
    changes its action. ``init_policy`` (integer actions ``[S]``, default all 0) warm-starts the
    policy — from the policy of a nearby reward this takes 1-3 rounds — and ``init_v`` (default 0)
    the first evaluation. Each evaluation iterates the linear fixed point to ``max|ΔV| <= tol · max|V|``
    (relative, as :func:`policy_evaluation`; default 1e-10, or the dtype's resolution), Anderson-accelerated like :func:`policy_evaluation`:
    on a 32×32 grid that is ≈ 0.4 ms against ≈ 180 ms for a dense ``[S, S]`` LU solve (2-core CPU,
    docs/npbfirl.md). A state switches action only when another action beats the current one by more
    than the evaluation's error bound (:func:`_improvement_margin`), so near-ties cannot make the
    policy cycle. Terminal states keep ``V = 0``.

    Returns :class:`HardSolution` ``(v, q, actions, iterations, converged)``: ``v`` the value of the
    final policy, ``q = r + γ P v``, ``actions`` the first maximiser of ``q`` (ties to the lowest action
    index, ``stay`` on grids, as :func:`value_iteration`), ``iterations`` the number of policy
    evaluations and ``converged`` whether the policy stopped changing with every evaluation converged.
    """
    reward = jnp.asarray(reward)
    check_reward(mdp, reward)
    dtype = working_dtype(mdp, reward)
    if init_policy is None:
        init_policy = jnp.zeros((mdp.num_states,), jnp.int32)
    init_policy = jnp.asarray(init_policy)
    check_actions(mdp, init_policy, "init_policy")
    init_v = jnp.zeros((mdp.num_states,), dtype) if init_v is None else jnp.asarray(init_v, dtype)
    check_state_vector(mdp, init_v, "init_v")
    if int(max_policy_iter) < 1:
        raise InputError(f"max_policy_iter must be at least 1, got {max_policy_iter}")
    result = solve_policy_iteration(
        mdp, reward, init_policy.astype(jnp.int32), init_v, tol, int(max_iter), int(max_policy_iter)
    )
    warn_if_not_converged(result, "policy iteration")
    return result
