"""The fixed-point machinery of the planners: stopping rules, plain iteration, Anderson acceleration.

Every solver iterates ``x <- step(x)`` until the update meets its stopping rule (:data:`RULES`;
docs/conventions.md, "Stopping rules": soft values absolute in nats, visitations relative to their
mass, reward-scaled values relative to their largest entry). The default tolerances live here with
the rules they are tolerances of.

:func:`solve_fixed_point` is the iteration of the discounted solvers (soft value iteration, policy
evaluation — also inside policy iteration — and visitation): Anderson acceleration
(:func:`anderson_fixed_point`) on problems of up to :data:`ANDERSON_MAX_STATES` states — about a
third of the sweeps, with the same stopping test and returned point as plain iteration — and plain
iteration (:func:`iterate_fixed_point`) above, where the extra passes over its history cost more
than they save (docs/performance.md). Hard value iteration (a max, not smooth) and the
goal-conditioned solver (values from -inf) always iterate plainly.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

__all__ = [
    "DEFAULT_MAX_ITER",
    "VALUE_TOL",
    "VISITATION_TOL",
    "HARD_VALUE_TOL",
    "RULES",
    "ULPS",
    "ANDERSON_MEMORY",
    "ANDERSON_MAX_STATES",
    "iterate_fixed_point",
    "anderson_fixed_point",
    "solve_fixed_point",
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

#: Every stopping test is max|Δx| <= threshold + ULPS * eps * max|x|, the threshold being ``tol``
#: (absolute rules) or ``tol * max|x|`` (relative rules): a few units in the last place of the largest
#: value are added, so float32 runs with large values (|V| ~ 1e5) can still meet tol = 1e-4, and a
#: tight tol (1e-10) stops at the dtype's resolution instead of cycling on rounding. Values below
#: -sqrt(max) are the goal solver's stand-ins for -inf: ignored.
ULPS = 8.0


#: Stopping rules (static): ``"absolute"`` — ``max|Δx| <= tol``; ``"relative"`` — ``max|Δx| <= tol ·
#: max|x|``; ``"mass"`` — ``Σ|Δx| <= tol · Σ|x|``, for visitations: the visitation update is a
#: γ-contraction in the total-mass (L1) norm, so this rule bounds the relative error of the answer,
#: ``Σ|D - D*| <= tol γ / (1 - γ) · Σ|D|``, whatever the mass of the start term and the number of states.
RULES = ("absolute", "relative", "mass")


def _change(new: jax.Array, old: jax.Array, tol: Any, rule: str) -> jax.Array:
    """How far the update is above the stopping threshold of ``rule``: converged when <= 0.

    The dtype's resolution, ``ULPS · eps`` of the largest (or, for ``"mass"``, the total) magnitude,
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
    threshold = (tol if rule == "absolute" else tol * size) + ULPS * info.eps * size
    return reduce(diff) - threshold


def iterate_fixed_point(step, x0: jax.Array, tol: Any, max_iter: int, rule: str = "absolute"):
    """Iterate ``x <- step(x)`` until the change meets the threshold of ``rule`` (:data:`RULES`).

    Plain iteration from ``x0``, at most ``max_iter`` sweeps (a ``lax.while_loop``: traceable under
    ``jit``). Returns ``(x, sweeps, converged)``.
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


def solve_fixed_point(step, x0: jax.Array, tol: Any, max_iter: int, rule: str = "absolute"):
    """The fixed-point iteration of the discounted solvers: accelerated on small problems.

    :func:`anderson_fixed_point` when ``x0`` has at most :data:`ANDERSON_MAX_STATES` entries, else
    :func:`iterate_fixed_point`; same arguments and result ``(x, sweeps, converged)``.
    """
    if x0.shape[0] <= ANDERSON_MAX_STATES:
        return anderson_fixed_point(step, x0, tol, max_iter, rule)
    return iterate_fixed_point(step, x0, tol, max_iter, rule)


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


def anderson_fixed_point(
    step, x0: jax.Array, tol: Any, max_iter: int, rule: str = "absolute", memory: int = ANDERSON_MEMORY
):
    """``x = step(x)`` by Anderson acceleration (type II); same stopping test as :func:`iterate_fixed_point`.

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
