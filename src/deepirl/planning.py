"""Planning on an MDP: soft and hard value iteration, policy evaluation and iteration, state visitation.

Every solver is a pure function of ``(mdp, reward, ...)``, jitted, and loops with ``lax.while_loop``
until the update meets its stopping rule (:data:`RULES`; docs/conventions.md, "Stopping rules": soft
values absolute in nats, visitations relative to their mass, reward-scaled values relative to their
largest entry). Solvers return how many sweeps they used and whether they converged; called eagerly,
they also warn (:class:`~deepirl.NotConvergedWarning`) when they did not.

Inside the loops the per-action quantities are kept as tuples of ``[S]`` arrays and combined
elementwise: this lets XLA fuse a whole sweep into one pass over the states (stacking them into one
``[S, A]`` array and reducing was several times slower on the grid).

The discounted solvers (soft value iteration, policy evaluation — also inside policy iteration —
and visitation) use Anderson acceleration on problems of up to ``ANDERSON_MAX_STATES`` states —
about a third of the sweeps, with the same stopping test and returned point as plain iteration — and
plain iteration above, where the extra passes over its history cost more than they save
(docs/performance.md). Hard value iteration
(a max, not smooth) and the goal-conditioned solver (values from -inf) always iterate plainly.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError, NotConvergedWarning
from .mdp import MDP, _is_concrete

__all__ = [
    "SoftSolution",
    "HardSolution",
    "Visitation",
    "NotConvergedWarning",
    "soft_value_iteration",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "state_visitation",
    "goal_soft_value_iteration",
    "goal_policy_propagation",
    "DEFAULT_MAX_ITER",
    "VALUE_TOL",
    "VISITATION_TOL",
    "HARD_VALUE_TOL",
]

#: Default cap on sweeps. From V = 0 a discount of 0.9 needs ~100-250 sweeps to reach 1e-4 even for
#: rewards of 1e4; the cap only stops pathological problems (discount near 1, non-proper episodes).
DEFAULT_MAX_ITER = 10_000

#: Soft value iteration's tolerance (SPEC §4.1): absolute, in nats. Soft values are log-sums of
#: exponentials at temperature 1, so their errors are errors of log π whatever the reward's scale.
VALUE_TOL = 1e-4
#: The visitation's tolerance, relative to its total mass (the ``"mass"`` rule of :data:`RULES`). The
#: answer's scale is the mass of the start term (1/S per state for a start distribution, counts for
#: demonstrations), so an absolute tolerance stops a 1024x1024 solve after one sweep; 1e-5 of the
#: mass keeps the benchmarks' accuracy under SPEC's absolute 1e-4 (relative L1 error 4-6e-5 against
#: 1-8e-5) with as many sweeps (29-30 against 28-36, docs/conventions.md).
VISITATION_TOL = 1e-5
#: Hard value iteration's tolerance, relative to the largest |V|: V scales with the reward, and
#: 1e-5 of the benchmarks' |V| <= ~10 is SPEC §4.4's absolute 1e-4.
HARD_VALUE_TOL = 1e-5

# Every stopping test is max|Δx| <= threshold + _ULPS * eps * max|x|, the threshold being ``tol``
# (absolute rules) or ``tol * max|x|`` (relative rules): a few units in the last place of the largest
# value are added, so float32 runs with large values (|V| ~ 1e5) can still meet tol = 1e-4, and a
# tight tol (1e-10) stops at the dtype's resolution instead of cycling on rounding. Values below
# -sqrt(max) are the goal solver's stand-ins for -inf: ignored.
_ULPS = 8.0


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


class Visitation(eqx.Module):
    """Discounted state visitation ``d [S]`` with its iteration count and convergence flag."""

    d: jax.Array
    iterations: jax.Array
    converged: jax.Array


# --- shared helpers ------------------------------------------------------------------------------


def _working_dtype(mdp: MDP, *arrays: Any) -> Any:
    return jnp.result_type(mdp.discount.dtype, *[jnp.asarray(a).dtype for a in arrays])


def _check_reward(mdp: MDP, reward: jax.Array) -> None:
    if reward.shape != (mdp.num_states,):
        raise InputError(f"reward must have shape ({mdp.num_states},) = [S], got {tuple(reward.shape)}")
    if _is_concrete(reward):
        r = np.asarray(reward)
        bad = ~np.isfinite(r)
        if bad.any():
            raise InputError(f"reward is {r[bad][0]} at state {int(np.argmax(bad))}: rewards must be finite")


def _check_policy(mdp: MDP, policy: jax.Array) -> None:
    expected = (mdp.num_states, mdp.num_actions)
    if policy.shape != expected:
        raise InputError(f"policy must have shape {expected} = [S, A], got {tuple(policy.shape)}")
    if _is_concrete(policy):
        p = np.asarray(policy, np.float64)
        bad = ~np.isfinite(p) | (p < 0)
        if bad.any():
            s, a = np.argwhere(bad)[0]
            raise InputError(f"policy(a={a} | s={s}) is {p[s, a]}: must be finite and >= 0")
        sums = p.sum(axis=1)
        bad = np.abs(sums - 1.0) > 1e-5
        if bad.any():
            s = int(np.argmax(bad))
            raise InputError(f"policy row of state {s} sums to {sums[s]:.9g}, not 1")


def _check_state_vector(mdp: MDP, x: jax.Array, name: str) -> None:
    if x.shape != (mdp.num_states,):
        raise InputError(f"{name} must have shape ({mdp.num_states},) = [S], got {tuple(x.shape)}")
    if _is_concrete(x):
        bad = ~np.isfinite(np.asarray(x))
        if bad.any():
            raise InputError(f"{name} is not finite at state {int(np.argmax(bad))}")


def _warn_if_not_converged(result: Any, what: str) -> None:
    if _is_concrete(result.converged) and not bool(np.all(np.asarray(result.converged))):
        warnings.warn(
            f"{what} did not converge within {int(np.max(np.asarray(result.iterations)))} sweeps; "
            "raise max_iter or loosen tol",
            NotConvergedWarning,
            stacklevel=3,
        )


#: Stopping rules (static): ``"absolute"`` — ``max|Δx| <= tol``; ``"relative"`` — ``max|Δx| <= tol ·
#: max|x|``; ``"mass"`` — ``Σ|Δx| <= tol · Σ|x|``, for visitations: the visitation update is a
#: γ-contraction in the total-mass (L1) norm, so this rule bounds the relative error of the answer,
#: ``Σ|D - D*| <= tol γ / (1 - γ) · Σ|D|``, whatever the mass of the start term and the number of states.
RULES = ("absolute", "relative", "mass")


def _change(new: jax.Array, old: jax.Array, tol: Any, rule: str) -> jax.Array:
    """How far the update is above the stopping threshold of ``rule``: converged when <= 0.

    The dtype's resolution, ``_ULPS · eps`` of the largest (or, for ``"mass"``, the total) magnitude,
    is added to the threshold. Entries both infinite (same sign) change by 0; NaN never converges.
    Under the absolute rule (values in nats) values below ``-sqrt(max)`` are the goal solver's
    stand-ins for -inf and are ignored; the other rules take every finite value as it is (a
    visitation of mass 1e20 is still a visitation).
    """
    info = jnp.finfo(new.dtype)
    magnitude = jnp.abs(new)
    real = (new > -jnp.sqrt(info.max)) if rule == "absolute" else jnp.isfinite(new)
    same = new == old  # covers -inf == -inf
    diff = jnp.where(same | ~real, 0.0, jnp.abs(new - old))
    diff = jnp.where(jnp.isnan(diff), jnp.inf, diff)
    reduce = jnp.sum if rule == "mass" else jnp.max
    size = reduce(jnp.where(real, magnitude, 0.0))
    threshold = (tol if rule == "absolute" else tol * size) + _ULPS * info.eps * size
    return reduce(diff) - threshold


def _fixed_point(step, x0: jax.Array, tol: Any, max_iter: int, rule: str = "absolute"):
    """Iterate ``x <- step(x)`` until the change meets the threshold of ``rule`` (:data:`RULES`).

    Returns ``(x, sweeps, converged)``.
    """

    def cond(state):
        i, _, excess = state
        return (excess > 0) & (i < max_iter)

    def body(state):
        i, x, _ = state
        x_new = step(x)
        return i + 1, x_new, _change(x_new, x, tol, rule)

    init = (jnp.asarray(0, jnp.int32), x0, jnp.asarray(jnp.inf, x0.dtype))
    sweeps, x, excess = jax.lax.while_loop(cond, body, init)
    return x, sweeps, excess <= 0


#: Past iterates Anderson acceleration combines. On a 32x32 grid memories 2-8 all cut the sweeps
#: about threefold; 2 has the cheapest sweeps (soft VI 1.17 -> 0.65 ms, visitation 0.43 -> 0.27 ms).
ANDERSON_MEMORY = 2
#: Above this many states the history passes cost more than the sweeps they save (measured: even
#: at 128x128, 3x slower per sweep at 1024x1024), so larger problems iterate plainly.
ANDERSON_MAX_STATES = 64 * 64


def _solve_fixed_point(step, x0: jax.Array, tol: Any, max_iter: int, rule: str = "absolute"):
    """The fixed-point iteration of the discounted solvers: accelerated on small problems."""
    if x0.shape[0] <= ANDERSON_MAX_STATES:
        return _accelerated_fixed_point(step, x0, tol, max_iter, rule)
    return _fixed_point(step, x0, tol, max_iter, rule)


class _AndersonState(eqx.Module):
    sweeps: jax.Array
    x: jax.Array  # the next point to apply the step to
    step_x: jax.Array  # step(x) of the last evaluation: the returned solution
    residual: jax.Array  # step(x) - x of the last evaluation
    delta_residuals: jax.Array  # [m, S] circular history of residual differences
    delta_steps: jax.Array  # [m, S] circular history of step-value differences
    gram: jax.Array  # [m, m] inner products of the delta_residuals rows, kept up to date
    filled: jax.Array  # how many history rows are valid (0 after a restart)
    change: jax.Array  # excess of max|step(x) - x| over the stopping threshold, last evaluation


def _accelerated_fixed_point(
    step, x0: jax.Array, tol: Any, max_iter: int, rule: str = "absolute", memory: int = ANDERSON_MEMORY
):
    """``x = step(x)`` by Anderson acceleration (type II); same stopping test as :func:`_fixed_point`.

    Each sweep evaluates ``g = step(x)`` and stops once ``g - x`` meets the threshold of ``rule``
    (:func:`_change`), returning ``g`` —
    exactly the test and the returned point of plain iteration, so the accuracy guarantee of a
    contraction is unchanged. Between sweeps the next ``x`` is ``g`` corrected by the combination of
    the last ``memory`` steps that best cancels the residual (a small least-squares problem). On the
    discounted problems here this needs about a third of the sweeps of plain iteration (the
    visitation equation is linear, where it behaves like GMRES). When the residual grows, the
    history is dropped and the next step is a plain one, so the iteration cannot run away.
    Per sweep it adds three passes over the ``[m, S]`` history (two matrix-vector products and the
    correction); the Gram matrix is updated one row at a time.
    """
    size = x0.shape[0]
    eye = jnp.eye(memory, dtype=x0.dtype)

    def cond(state: _AndersonState):
        return (state.change > 0) & (state.sweeps < max_iter)

    def body(state: _AndersonState) -> _AndersonState:
        g = step(state.x)
        residual = g - state.x
        change = _change(g, state.x, tol, rule)  # the excess over the threshold
        row = state.sweeps % memory
        # Row `row` is overwritten even on the first sweep (it is then excluded by `filled`),
        # so the update stays in place.
        new_delta = residual - state.residual
        delta_residuals = state.delta_residuals.at[row].set(new_delta)
        delta_steps = state.delta_steps.at[row].set(g - state.step_x)
        # Elementwise products and sums rather than matmuls: XLA fuses them into one pass, where a
        # dot on these thin shapes pays a library call per sweep.
        new_products = jnp.sum(delta_residuals * new_delta, axis=1)
        rhs = jnp.sum(delta_residuals * residual, axis=1)
        gram = state.gram.at[row, :].set(new_products).at[:, row].set(new_products)
        # Restart on growth: the history no longer describes a contraction near the solution.
        grew = change > state.change
        has_previous = (state.sweeps > 0).astype(jnp.int32)
        filled = jnp.where(grew, 0, jnp.minimum(state.filled + has_previous, memory))
        valid = _valid_rows(filled, row, memory)
        masked = jnp.where(valid[:, None] & valid[None, :], gram, eye)
        # Tikhonov regularisation on the scale of the history and of the current residual, so the
        # method does not depend on the units of x (a unit diagonal from the unused rows did), and a
        # history of residual differences far smaller than the residual (stagnation) cannot give
        # wild extrapolation coefficients.
        valid_trace = jnp.sum(jnp.where(valid, jnp.diagonal(gram), 0.0))
        regularised = masked + 1e-8 * (valid_trace / memory + jnp.sum(residual * residual)) * eye
        coefficients = _solve_small(regularised, jnp.where(valid, rhs, 0.0))
        coefficients = jnp.where(valid & jnp.all(jnp.isfinite(coefficients)), coefficients, 0.0)
        x_next = g - jnp.sum(coefficients[:, None] * delta_steps, axis=0)
        return _AndersonState(state.sweeps + 1, x_next, g, residual, delta_residuals, delta_steps, gram, filled, change)

    zeros = jnp.zeros((memory, size), x0.dtype)
    init = _AndersonState(
        jnp.asarray(0, jnp.int32), x0, x0, jnp.zeros_like(x0), zeros, zeros,
        jnp.zeros((memory, memory), x0.dtype), jnp.asarray(0, jnp.int32), jnp.asarray(jnp.inf, x0.dtype),
    )
    final = jax.lax.while_loop(cond, body, init)
    return final.step_x, final.sweeps, final.change <= 0


def _solve_small(matrix: jax.Array, rhs: jax.Array) -> jax.Array:
    """Solve a small symmetric positive definite system by unrolled Gaussian elimination.

    For the m x m (m ~ 5) Anderson system, plain array ops that XLA fuses are several times
    cheaper per sweep than a LAPACK call. No pivoting is needed: the matrix is regularised SPD.
    """
    n = matrix.shape[0]
    a = jnp.concatenate([matrix, rhs[:, None]], axis=1)
    for k in range(n):
        pivot_row = a[k] / a[k, k]
        a = a - jnp.outer(a[:, k], pivot_row)
        a = a.at[k].set(pivot_row)
    return a[:, n]


def _valid_rows(filled: jax.Array, newest: jax.Array, memory: int) -> jax.Array:
    """Mask of the ``filled`` most recent rows of a circular history whose newest row is ``newest``."""
    age = (newest - jnp.arange(memory)) % memory  # 0 for the newest row
    return age < filled


def _q_values(mdp: MDP, reward: jax.Array, v: jax.Array, discount: jax.Array) -> tuple[jax.Array, ...]:
    return tuple(reward + discount * ev for ev in mdp.backup(v))


def _soft_sweep(mdp, reward, v, discount, terminal):
    return jnp.where(terminal, 0.0, mdp.soft_backup(reward, v, discount))


def _soft_solution(mdp, reward, v, discount, terminal, sweeps, converged) -> SoftSolution:
    """Q, V and log π from the final values; terminal states get V = 0 and a uniform policy."""
    q = jnp.stack(_q_values(mdp, reward, v, discount), axis=1)
    log_uniform = -jnp.log(jnp.asarray(mdp.num_actions, q.dtype))
    q = jnp.where(terminal[:, None], log_uniform, q)
    v_out = jax.nn.logsumexp(q, axis=1)
    # log π = Q - V, formed as (Q - max Q) - log Σ exp(Q - max Q): with |V| ~ 1e5 in float32 the
    # rounding of V itself would otherwise leave π summing to 1 only within ~1e-3.
    log_policy = jax.nn.log_softmax(q, axis=1)
    # A state that cannot reach any reward (V = -inf, goal-conditioned only) gets a uniform policy.
    log_policy = jnp.where(jnp.isfinite(v_out)[:, None], log_policy, log_uniform)
    return SoftSolution(v_out, q, log_policy, sweeps, converged)


# --- discounted soft value iteration (SPEC §4.1) -------------------------------------------------


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _soft_value_iteration(mdp, reward, init_v, tol, max_iter):
    reward = reward.astype(init_v.dtype)
    discount = mdp.discount.astype(init_v.dtype)
    step = functools.partial(_soft_sweep, mdp, reward, discount=discount, terminal=mdp.terminal)
    v, sweeps, converged = _solve_fixed_point(step, init_v, tol, max_iter)
    return _soft_solution(mdp, reward, v, discount, mdp.terminal, sweeps, converged)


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
    """
    reward = jnp.asarray(reward)
    _check_reward(mdp, reward)
    dtype = _working_dtype(mdp, reward)
    init_v = jnp.zeros((mdp.num_states,), dtype) if init_v is None else jnp.asarray(init_v, dtype)
    _check_state_vector(mdp, init_v, "init_v")
    result = _soft_value_iteration(mdp, reward, init_v, tol, max_iter)
    _warn_if_not_converged(result, "soft value iteration")
    return result


# --- hard value iteration and policy evaluation (SPEC §4.4) --------------------------------------


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _value_iteration(mdp, reward, tol, max_iter):
    dtype = _working_dtype(mdp, reward)
    reward = reward.astype(dtype)
    discount = mdp.discount.astype(dtype)

    def step(v):
        v_new = functools.reduce(jnp.maximum, _q_values(mdp, reward, v, discount))
        return jnp.where(mdp.terminal, 0.0, v_new)

    v, sweeps, converged = _fixed_point(step, jnp.zeros((mdp.num_states,), dtype), tol, max_iter, rule="relative")
    q = jnp.stack(_q_values(mdp, reward, v, discount), axis=1)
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
    """
    reward = jnp.asarray(reward)
    _check_reward(mdp, reward)
    result = _value_iteration(mdp, reward, tol, max_iter)
    _warn_if_not_converged(result, "value iteration")
    return result


def _policy_weights(policy: jax.Array) -> tuple[jax.Array, ...]:
    return tuple(policy[:, a] for a in range(policy.shape[1]))


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _policy_evaluation(mdp, reward, policy, tol, max_iter):
    dtype = _working_dtype(mdp, reward, policy)
    reward = reward.astype(dtype)
    pi = _policy_weights(policy.astype(dtype))
    discount = mdp.discount.astype(dtype)

    def step(v):
        q = _q_values(mdp, reward, v, discount)
        v_new = functools.reduce(jnp.add, [p * qa for p, qa in zip(pi, q)])
        return jnp.where(mdp.terminal, 0.0, v_new)

    v, sweeps, converged = _solve_fixed_point(step, jnp.zeros((mdp.num_states,), dtype), tol, max_iter, rule="relative")
    return Visitation(v, sweeps, converged)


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
    _check_reward(mdp, reward)
    _check_policy(mdp, policy)
    result = _policy_evaluation(mdp, reward, policy, tol, max_iter)
    _warn_if_not_converged(result, "policy evaluation")
    return result.d


# --- discounted state visitation (SPEC §4.2) -----------------------------------------------------


def _visitation_sweep(mdp, policy_weights, init, discount, terminal, d):
    moved = mdp.push([p * d for p in policy_weights])
    return jnp.where(terminal, 0.0, init + discount * moved)


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _state_visitation(mdp, policy, init, init_d, tol, max_iter):
    dtype = init_d.dtype
    pi = _policy_weights(policy.astype(dtype))
    discount = mdp.discount.astype(dtype)
    step = functools.partial(
        _visitation_sweep, mdp, pi, init.astype(dtype), discount, mdp.terminal
    )
    d, sweeps, converged = _solve_fixed_point(step, init_d, tol, max_iter, rule="mass")
    return Visitation(d, sweeps, converged)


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
    """
    policy = jnp.asarray(policy)
    init = jnp.asarray(init)
    _check_policy(mdp, policy)
    _check_state_vector(mdp, init, "init")
    dtype = _working_dtype(mdp, policy, init)
    init_d = init.astype(dtype) if init_d is None else jnp.asarray(init_d, dtype)
    _check_state_vector(mdp, init_d, "init_d")
    result = _state_visitation(mdp, policy, init, init_d, tol, max_iter)
    _warn_if_not_converged(result, "state visitation")
    return result


# --- goal-conditioned variant: the paper's Algorithms 2 and 3 (SPEC §4.3) -------------------------


def _goal_mask(mdp: MDP, goal: Any) -> jax.Array:
    goal = jnp.asarray(goal)
    if goal.ndim == 0:
        if _is_concrete(goal) and not 0 <= int(goal) < mdp.num_states:
            raise InputError(f"goal state {int(goal)} is outside 0..{mdp.num_states - 1}")
        return jnp.arange(mdp.num_states) == goal
    if goal.shape != (mdp.num_states,):
        raise InputError(f"goal must be a state index or a mask of shape ({mdp.num_states},), got {goal.shape}")
    return goal.astype(bool)


def _unreachable_value(dtype) -> tuple[float, float]:
    """A finite stand-in for V = -inf, and the level below which a value counts as -inf.

    Expected values mix successors with weights in [0, 1], and ``0 * -inf`` would be NaN; a huge
    finite value mixes safely. Any mixture with weight >= 1e-6 stays below ``-sqrt(max)``, far below
    any real value.
    """
    big = float(jnp.finfo(dtype).max)
    return -big / 16.0, -float(np.sqrt(big))


@functools.partial(jax.jit, static_argnames=("horizon", "max_iter"))
def _goal_soft_value_iteration(mdp, reward, goal, discount, init_value, tol, horizon, max_iter):
    dtype = _working_dtype(mdp, reward)
    reward = reward.astype(dtype)
    discount = jnp.asarray(discount, dtype)
    absorbing = goal | mdp.terminal
    unreachable, threshold = _unreachable_value(dtype)
    init_value = jnp.asarray(init_value, dtype)
    init_value = jnp.where(jnp.isneginf(init_value), unreachable, init_value)
    v0 = jnp.where(absorbing, 0.0, init_value).astype(dtype)
    step = functools.partial(_soft_sweep, mdp, reward, discount=discount, terminal=absorbing)
    if horizon is None:
        v, sweeps, converged = _fixed_point(step, v0, tol, max_iter)
    else:
        # The final Q/V below is sweep number `horizon`.
        v = jax.lax.fori_loop(0, horizon - 1, lambda _, x: step(x), v0)
        sweeps, converged = jnp.asarray(horizon, jnp.int32), jnp.asarray(True)
    v = jnp.where(v < threshold, -jnp.inf, v)
    return _soft_solution(mdp, reward, v, discount, absorbing, sweeps, converged)


def goal_soft_value_iteration(
    mdp: MDP,
    reward: jax.Array,
    goal: Any,
    *,
    discount: float = 1.0,
    horizon: int | None = None,
    init_value: float = -np.inf,
    tol: float = VALUE_TOL,
    max_iter: int = DEFAULT_MAX_ITER,
) -> SoftSolution:
    """Goal-conditioned soft value iteration, the paper's Algorithm 2 (SPEC §4.3).

    Starts from ``V = init_value`` (the paper: ``-inf``) except ``V(goal) = 0``, keeps the goal
    absorbing with value 0, and iterates ``Q = r + discount · E_{s'} V(s')``, ``V = log Σ_a exp Q`` —
    ``horizon`` sweeps when given, else until ``max|ΔV| <= tol``. The printed algorithm has no
    discount: the default is 1. ``goal`` is a state index or a boolean mask ``[S]``.

    With ``init_value = -inf`` and deterministic moves, ``V(s)`` is the log-sum over action
    sequences that reach the goal (within ``horizon`` steps) of ``exp(Σ r)``. Because ``E V`` is an
    expectation, a state keeps ``V = -inf`` unless some action sequence reaches the goal with
    certainty, so with noisy moves start from ``init_value = 0`` instead. States left at
    ``V = -inf`` get a uniform policy.
    """
    reward = jnp.asarray(reward)
    _check_reward(mdp, reward)
    if not 0.0 <= float(discount) <= 1.0:
        raise InputError(f"discount must lie in [0, 1], got {discount}")
    if horizon is not None and int(horizon) < 1:
        raise InputError(f"horizon must be a positive number of steps, got {horizon}")
    if np.isnan(init_value) or init_value == np.inf:
        raise InputError(f"init_value must be finite or -inf, got {init_value}")
    goal_mask = _goal_mask(mdp, goal)
    result = _goal_soft_value_iteration(mdp, reward, goal_mask, discount, init_value, tol, horizon, max_iter)
    _warn_if_not_converged(result, "goal-conditioned soft value iteration")
    return result


@functools.partial(jax.jit, static_argnames=("horizon",))
def _goal_policy_propagation(mdp, policy, start, goal, horizon):
    dtype = _working_dtype(mdp, policy, start)
    pi = _policy_weights(policy.astype(dtype))
    absorbing = goal | mdp.terminal

    def step(carry, _):
        mu = jnp.where(absorbing, 0.0, carry)  # E_i[μ(goal)] = 0: mass at the goal stops
        return mdp.push([p * mu for p in pi]), mu

    _, per_step = jax.lax.scan(step, start.astype(dtype), None, length=horizon)
    return per_step.sum(axis=0)


def goal_policy_propagation(
    mdp: MDP, policy: jax.Array, start: Any, goal: Any, *, horizon: int
) -> jax.Array:
    """Expected state visitation over ``horizon`` steps, the paper's Algorithm 3 (SPEC §4.3).

    ``E_1 = start`` (a state index or a distribution ``[S]``); for ``i = 1..horizon``: zero the
    goal entry of ``E_i``, then ``E_{i+1}(s) = Σ_{s',a} P(s|s',a) π(a|s') E_i(s')``. Returns
    ``Σ_{i=1..horizon} E_i`` (goal entries zeroed): mass that reaches the goal is absorbed.
    """
    policy = jnp.asarray(policy)
    _check_policy(mdp, policy)
    if int(horizon) < 1:
        raise InputError(f"horizon must be a positive number of steps, got {horizon}")
    start = jnp.asarray(start)
    if start.ndim == 0:
        if _is_concrete(start) and not 0 <= int(start) < mdp.num_states:
            raise InputError(f"start state {int(start)} is outside 0..{mdp.num_states - 1}")
        start = (jnp.arange(mdp.num_states) == start).astype(policy.dtype)
    _check_state_vector(mdp, start, "start")
    return _goal_policy_propagation(mdp, policy, start, _goal_mask(mdp, goal), int(horizon))


# --- exact hard policy iteration (SPEC §8.1, the NPB-FIRL likelihood's solver) ---------------------

#: Cap on policy-improvement rounds. From a cold start a 32x32 grid needs ~5-10 rounds; warm-started
#: from a nearby reward's policy, 1-3. The cap only stops a policy that keeps changing.
DEFAULT_MAX_POLICY_ITER = 1_000


def _select_action_values(actions: jax.Array, q: tuple[jax.Array, ...]) -> jax.Array:
    """``q[actions[s]][s]`` for a deterministic policy, elementwise (fuses into the sweep)."""
    return functools.reduce(jnp.add, [jnp.where(actions == a, qa, 0.0) for a, qa in enumerate(q)])


def _improvement_margin(v: jax.Array, tol: jax.Array, discount: jax.Array) -> jax.Array:
    """How much better than the current action another must be before policy iteration switches.

    The evaluation stops at ``max|ΔV| <= tol · max|V|`` (relative) plus the dtype allowance of
    :func:`_change`, so ``V^π`` is off by at most ``(tol + allowance) γ / (1 − γ)`` with the
    threshold taken in value units, and Q by about as much. Switching only on a
    gain above twice that bound keeps rounding noise between (near-)tied actions from changing the
    policy forever; the policy is then optimal to within that margin, ``V^π ≥ V* − margin / (1 − γ)``.
    ``1 − γ`` is floored at 0.01 for episodic problems with ``γ = 1``.
    """
    info = jnp.finfo(v.dtype)
    threshold = (tol + _ULPS * info.eps) * jnp.max(jnp.abs(v))
    return 2.0 * threshold / jnp.maximum(1.0 - discount, 0.01)


@functools.partial(jax.jit, static_argnames=("max_iter", "max_policy_iter"))
def _policy_iteration(mdp, reward, init_actions, init_v, tol, max_iter, max_policy_iter):
    dtype = init_v.dtype
    reward = reward.astype(dtype)
    discount = mdp.discount.astype(dtype)
    tol = jnp.asarray(tol, dtype)

    def evaluate(actions, v0):
        def step(v):
            v_new = _select_action_values(actions, _q_values(mdp, reward, v, discount))
            return jnp.where(mdp.terminal, 0.0, v_new)

        return _solve_fixed_point(step, v0, tol, max_iter, rule="relative")

    def cond(state):
        rounds, _, _, changed, _ = state
        return changed & (rounds < max_policy_iter)

    def body(state):
        rounds, actions, v, _, evaluated = state
        v, _, ok = evaluate(actions, v)
        q = _q_values(mdp, reward, v, discount)
        best_value = functools.reduce(jnp.maximum, q)
        best = jnp.argmax(jnp.stack(q, axis=1), axis=1).astype(jnp.int32)
        gain = best_value - _select_action_values(actions, q)
        improve = (gain > _improvement_margin(v, tol, discount)) & ~mdp.terminal
        return rounds + 1, jnp.where(improve, best, actions), v, jnp.any(improve), evaluated & ok

    init = (jnp.asarray(0, jnp.int32), init_actions, init_v, jnp.asarray(True), jnp.asarray(True))
    rounds, _, v, changed, evaluated = jax.lax.while_loop(cond, body, init)
    q = jnp.stack(_q_values(mdp, reward, v, discount), axis=1)
    actions = jnp.argmax(q, axis=1).astype(jnp.int32)  # first maximum: ties to the lowest index
    return HardSolution(v, q, actions, rounds, ~changed & evaluated)


def _check_actions(mdp: MDP, actions: jax.Array, name: str) -> None:
    if actions.shape != (mdp.num_states,) or not jnp.issubdtype(actions.dtype, jnp.integer):
        raise InputError(
            f"{name} must be integer actions of shape ({mdp.num_states},) = [S], "
            f"got {actions.dtype} of shape {tuple(actions.shape)}"
        )
    if _is_concrete(actions):
        a = np.asarray(actions)
        bad = (a < 0) | (a >= mdp.num_actions)
        if bad.any():
            s = int(np.argmax(bad))
            raise InputError(f"{name} has action {a[s]} at state {s}, outside 0..{mdp.num_actions - 1}")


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
    _check_reward(mdp, reward)
    dtype = _working_dtype(mdp, reward)
    if init_policy is None:
        init_policy = jnp.zeros((mdp.num_states,), jnp.int32)
    init_policy = jnp.asarray(init_policy)
    _check_actions(mdp, init_policy, "init_policy")
    init_v = jnp.zeros((mdp.num_states,), dtype) if init_v is None else jnp.asarray(init_v, dtype)
    _check_state_vector(mdp, init_v, "init_v")
    if int(max_policy_iter) < 1:
        raise InputError(f"max_policy_iter must be at least 1, got {max_policy_iter}")
    result = _policy_iteration(
        mdp, reward, init_policy.astype(jnp.int32), init_v, tol, int(max_iter), int(max_policy_iter)
    )
    _warn_if_not_converged(result, "policy iteration")
    return result
