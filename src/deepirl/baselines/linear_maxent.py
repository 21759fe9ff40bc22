"""Linear MaxEnt IRL (Ziebart 2008) as the IRL toolkit implements it (SPEC §6, [TK] ``MaxEnt/``).

The reward is linear in a design matrix ``F = [features, 1]`` (the constant column is optional):
``r = F w``. The objective, minimised over ``w``, is the negative discounted soft-MDP log-likelihood of
the demonstrations plus an optional Laplace (L1) prior,

    J(w) = −[ Σ_{s,a} μ_D(s,a) log π_{Fw}(a|s) − λ Σ_k |w_k| ],
    ∇J(w) = −[ Fᵀ(μ_D − D) − λ sign(w) ],

with ``π`` from soft value iteration and ``D`` the visitation from the demonstration-derived initial
term (SPEC §4.1–4.2), both supplied by :func:`deepirl.maxent_gradient`. ``λ = 0`` is the papers'
"MaxEnt", ``λ = 1`` their "MaxEnt/Lp". Transfer is ``r_new = F_new w`` (:meth:`LinearMaxEntResult.reward`).

Choices, and why:

* **Optimiser: optax L-BFGS, the whole loop jitted.** The toolkit uses minFunc's L-BFGS. Both
  ``scipy.optimize.minimize(method="L-BFGS-B", jac=True)`` and ``optax.lbfgs`` were measured on
  Objectworld 32×32, discrete features, N = 64, seed 0 (docs/linear_maxent.md): scipy stopped after
  99 iterations (115 evaluations, 2.6 s) at J = 583.26 on its relative-reduction test; the jitted optax
  loop reached a lower J = 582.49 in 161 iterations and 0.5 s (plus ~2 s compilation once per shape).
  optax also needs no new runtime dependency (SciPy is a test extra) and keeps the fit one compiled
  function, like the deep trainer. The loop is :func:`deepirl.baselines.lbfgs.minimise`, shared with GPIRL.
* **Stopping** follows minFunc: at most ``max_iterations`` (500) iterations; stop when the gradient's
  L1 norm ``Σ|∇J|`` is at most ``tolerance`` (minFunc ``optTol`` = 1e-5), or when a step moves no
  weight by ``progress_tolerance`` (minFunc ``progTol`` = 1e-9; a failed line search gives a zero
  step). minFunc also stops when ``|ΔJ| < progTol``; that test is left out. ``J`` is computed from a
  value iteration solved to 1e-4 (SPEC §4.1), and in float32 it rounds to the same number on a plateau
  while the weights still move by O(1): on Objectworld seed 0 that test ended the fit at iteration 95
  with J = 583.26, where continuing reaches 582.49. Because of the 1e-4 solver tolerance the gradient
  is never accurate to 1e-5 on the benchmarks, so fits end on the step test or at ``max_iterations``.
* **Warm starts.** Each iteration starts soft value iteration and the visitation solve from the
  previous iterate's ``V`` and ``D``; the line search's trial points start from the current iterate's.
* **The L1 prior** is used as is, with the subgradient ``sign(w)`` (0 at 0), as the toolkit does:
  L-BFGS assumes a smooth objective, so with ``λ > 0`` weights oscillate around 0 rather than land on
  it, and the fit usually ends on the progress test. No smoothing is applied, so "MaxEnt/Lp" is the
  toolkit's method, not an improved one.
* **Initialisation:** ``w ~ Uniform(0, 1)`` per column (constant included), from
  ``jax.random.key(config.seed)`` ([TK] ``maxentrun``: ``rand``; each algorithm reseeds per run, SPEC §2.6).
* The constant column does not change the soft policy of a discounted MDP without terminal states (a
  shift of every reward shifts every ``V`` by ``shift / (1 − γ)``), so its gradient is ``Σ(μ_D − D) = 0``;
  it matters only under the L1 prior, which pulls it towards 0. It is kept by default for fidelity.
  Without the prior its weight drifts (to about −100 … −200 on the benchmarks): the 1e-4 solver
  tolerance leaves a small non-zero gradient along a direction of zero curvature, where L-BFGS takes
  long steps. That shifts every reward equally and changes no policy, EVD or correlation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..validation import check_bool, check_int, check_real, resolve_config, set_frozen
from ..demos import Demonstrations
from ..errors import InputError
from ..maxent import maxent_gradient, maxent_log_likelihood
from ..maxent import visitation_tol_for
from ..mdp import MDP
from ..problem import Problem
from ..planning.common import working_dtype
from ..rewards import matmul_last_axis, prepare_features
from .features import as_state_features, design_matrix
from .lbfgs import minimise

__all__ = [
    "LinearMaxEntConfig",
    "LinearMaxEntResult",
    "LinearMaxEntObjective",
    "fit_linear_maxent",
    "linear_maxent_objective",
    "design_matrix",
]


@dataclass(frozen=True)
class LinearMaxEntConfig:
    """Settings of :func:`fit_linear_maxent`; defaults are the toolkit's (SPEC §6).

    * ``l1`` — weight λ of the Laplace prior ``λ Σ|w|``: 0 ("MaxEnt", [GP11]/[DIRL]); 1 is
      "MaxEnt/Lp" ([GP11] Fig. 1; [TK] ``laplace_prior``).
    * ``constant_feature`` — append a constant-1 column to the features: True ([TK] ``all_features = 1``).
    * ``max_iterations`` — L-BFGS iterations: 500 (minFunc ``MaxIter`` default).
    * ``tolerance`` — stop when ``Σ|∇J| ≤ tolerance``: 1e-5 (minFunc ``optTol``/TolFun default).
    * ``progress_tolerance`` — stop when a step's ``max|Δw|`` falls below it: 1e-9 (minFunc
      ``progTol``/TolX default).
    * ``memory_size`` — L-BFGS corrections kept: 100 (minFunc ``Corr`` default).
    * ``solver_tolerance`` — soft value iteration's tolerance (absolute, in nats): 1e-4 (SPEC §4.1,
      [TK] ``linearvalueiteration``); the visitation solves to a tenth of it relative to its mass
      (:func:`deepirl.maxent.visitation_tol_for`, docs/conventions.md "Stopping rules").
    * ``seed`` — seed of the ``Uniform(0, 1)`` initial weights: 0 (SPEC §2.6, every algorithm
      reseeds to its ``seed`` parameter, default 0).
    """

    l1: float = 0.0
    constant_feature: bool = True
    max_iterations: int = 500
    tolerance: float = 1e-5
    progress_tolerance: float = 1e-9
    memory_size: int = 100
    solver_tolerance: float = 1e-4
    seed: int = 0

    def __post_init__(self) -> None:
        set_frozen(self, "l1", check_real("l1", self.l1, 0.0, np.inf))
        set_frozen(self, "constant_feature", check_bool("constant_feature", self.constant_feature))
        set_frozen(self, "max_iterations", check_int("max_iterations", self.max_iterations, 1))
        set_frozen(self, "tolerance", check_real("tolerance", self.tolerance, 0.0, np.inf, open_low=True))
        set_frozen(self, "progress_tolerance", check_real("progress_tolerance", self.progress_tolerance, 0.0, np.inf))
        set_frozen(self, "memory_size", check_int("memory_size", self.memory_size, 1))
        set_frozen(
            self, "solver_tolerance", check_real("solver_tolerance", self.solver_tolerance, 0.0, np.inf, open_low=True)
        )
        set_frozen(self, "seed", check_int("seed", self.seed, 0))


class LinearMaxEntObjective(eqx.Module):
    """``J(w)``, ``∇J(w)`` and the solver state at ``w`` (warm starts for a nearby ``w``)."""

    value: jax.Array
    grad: jax.Array  # [D'] with D' = D (+ 1 for the constant column)
    v: jax.Array  # soft values [S]
    visitation: jax.Array  # D [S]


class LinearMaxEntResult(eqx.Module):
    """A fitted linear reward ``r = F w`` and how the fit ended.

    ``weights [D']`` are the feature weights followed, when ``constant_feature``, by the constant's.
    ``iterations`` counts L-BFGS iterations; ``objective`` is the final ``J(w)``; ``gradient_norm`` is
    ``Σ|∇J|`` there; ``converged`` says the fit stopped on the gradient or progress test, not on
    ``max_iterations`` (and that ``J`` is finite).
    """

    weights: jax.Array
    iterations: jax.Array
    objective: jax.Array
    gradient_norm: jax.Array
    converged: jax.Array
    constant_feature: bool = eqx.field(static=True)
    num_features: int = eqx.field(static=True)  # D, the feature depth the reward expects

    def reward(self, features: Any) -> jax.Array:
        """The reward ``F w`` on any world's features: ``[S, D] → [S]`` or ``[H, W, D] → [H, W]``."""
        features = prepare_features(features, self.num_features, (2, 3), "LinearMaxEntResult", self.weights.dtype)
        reward = matmul_last_axis(features, self.weights[: self.num_features])
        return reward + self.weights[self.num_features] if self.constant_feature else reward

    def __call__(self, features: Any) -> jax.Array:
        return self.reward(features)

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this result's structure from (:mod:`deepirl.saved`)."""
        return {"class": "LinearMaxEntResult", "in_features": self.num_features, "constant_feature": self.constant_feature}

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> LinearMaxEntResult:
        """A result of the described structure (its values are irrelevant: :mod:`deepirl.saved` loads them)."""
        depth, constant = int(spec["in_features"]), bool(spec["constant_feature"])
        return cls(
            weights=jnp.zeros(depth + constant, dtype),
            iterations=jnp.zeros((), jnp.int32),
            objective=jnp.zeros((), dtype),
            gradient_norm=jnp.zeros((), dtype),
            converged=jnp.zeros((), bool),
            constant_feature=constant,
            num_features=depth,
        )


# --- the objective -------------------------------------------------------------------------------


def _objective(mdp, design, demos, weights, l1, init_v, init_d, tol) -> LinearMaxEntObjective:
    """``J``, ``∇J`` via ``maxent_gradient`` (traceable: validation is skipped under ``jit``)."""
    solve = maxent_gradient(mdp, design @ weights, demos, tol=tol, visitation_tol=visitation_tol_for(tol), init_v=init_v, init_d=init_d)
    value = -(solve.log_likelihood - l1 * jnp.sum(jnp.abs(weights)))
    grad = -(design.T @ solve.grad - l1 * jnp.sign(weights))
    return LinearMaxEntObjective(value, grad, solve.v, solve.visitation)


def _line_search_value(mdp, design, demos, l1, init_v, init_d, tol):
    """``w ↦ J(w)`` for the line search, which differentiates it with ``jax.grad``.

    ``maxent_log_likelihood``'s custom VJP gives the same ``Fᵀ(μ_D − D)``; ``jnp.abs`` differentiates
    to ``sign(w)`` (0 at 0), matching :func:`_objective`. Trial points warm-start from the iterate.
    """

    def value(weights):
        log_likelihood = maxent_log_likelihood(mdp, design @ weights, demos, tol=tol, visitation_tol=visitation_tol_for(tol), init_v=init_v, init_d=init_d)
        return -(log_likelihood - l1 * jnp.sum(jnp.abs(weights)))

    return value


def linear_maxent_objective(
    mdp: MDP,
    features: Any,
    demos: Demonstrations,
    weights: Any,
    *,
    l1: float = 0.0,
    constant_feature: bool = True,
    solver_tolerance: float = 1e-4,
    init_v: jax.Array | None = None,
    init_d: jax.Array | None = None,
) -> LinearMaxEntObjective:
    """The objective ``J(w)`` minimised by :func:`fit_linear_maxent` and its gradient, at ``weights [D']``."""
    design = design_matrix(as_state_features(mdp, features), check_bool("constant_feature", constant_feature))
    weights = jnp.asarray(weights, design.dtype)
    if weights.shape != (design.shape[1],):
        raise InputError(
            f"weights must have shape ({design.shape[1]},): {design.shape[1] - constant_feature} features"
            f"{' and the constant' if constant_feature else ''}, got {tuple(weights.shape)}"
        )
    l1 = check_real("l1", l1, 0.0, np.inf)
    return _objective(mdp, design, demos, weights, l1, init_v, init_d, solver_tolerance)


# --- the fit -------------------------------------------------------------------------------------


# solver_tolerance is static because maxent_log_likelihood takes its tolerance as a static argument.
@functools.partial(jax.jit, static_argnames=("solver_tolerance", "memory_size"))
def _fit(mdp, design, demos, init_weights, l1, max_iterations, tolerance, progress_tolerance, solver_tolerance, memory_size):
    """The L-BFGS run (:func:`.lbfgs.minimise`, minFunc's step test: its |ΔJ| test is left out, see above)."""
    outcome = minimise(
        lambda weights, init_v, init_d: _objective(mdp, design, demos, weights, l1, init_v, init_d, solver_tolerance),
        lambda init_v, init_d: _line_search_value(mdp, design, demos, l1, init_v, init_d, solver_tolerance),
        init_weights,
        max_iterations=max_iterations,
        tolerance=tolerance,
        progress_tolerance=progress_tolerance,
        memory_size=memory_size,
    )
    return outcome.params, outcome.iterations, outcome.objective.value, outcome.gradient_norm, outcome.converged


def initial_weights(num_weights: int, seed: int, dtype: Any) -> jax.Array:
    """``w ~ Uniform(0, 1)`` per column from ``jax.random.key(seed)`` ([TK] ``maxentrun``)."""
    return jax.random.uniform(jax.random.key(seed), (num_weights,), dtype)


def fit_linear_maxent(problem: Problem, config: LinearMaxEntConfig | None = None) -> LinearMaxEntResult:
    """Fit ``r = F w`` by L-BFGS on the MaxEnt objective (SPEC §6); see the module docstring.

    ``problem`` (:class:`deepirl.Problem`) holds the MDP, the features (``[S, D]`` or, on a grid,
    ``[H, W, D]``) and the demonstrations. The same config and problem give the same result. Runs in the features' floating dtype.

    Args:
        problem: the :class:`~deepirl.Problem`; its features are ``[S, D]``, or ``[H, W, D]`` on a grid only.
        config: the :class:`LinearMaxEntConfig`; None: its defaults.

    Returns:
        The :class:`LinearMaxEntResult`: ``weights [D']`` (``D' = D + 1`` with the constant column, last),
        ``iterations`` (L-BFGS iterations, an int32 scalar), ``objective`` (the final ``J``), ``gradient_norm``
        (``Σ|∇J|`` there) and ``converged`` (bool: the L-BFGS tests only; the inner solves' convergence is
        not reported); ``result.reward(features)`` is ``F w``.

    Raises:
        InputError: ``config`` is not a :class:`LinearMaxEntConfig`, or the features are not ``[S, D]`` or
            the grid's ``[H, W, D]`` (a map on a non-grid MDP is refused here).
    """
    config = resolve_config(config, LinearMaxEntConfig)
    mdp, features, demos = problem.mdp, problem.features, problem.demos
    state_features = as_state_features(mdp, features)
    design = design_matrix(state_features, config.constant_feature)
    dtype = working_dtype(mdp, design)
    design = design.astype(dtype)
    weights, iterations, objective, norm, converged = _fit(
        mdp,
        design,
        demos,
        initial_weights(design.shape[1], config.seed, dtype),
        jnp.asarray(config.l1, dtype),
        jnp.asarray(config.max_iterations, jnp.int32),
        jnp.asarray(config.tolerance, dtype),
        jnp.asarray(config.progress_tolerance, dtype),
        config.solver_tolerance,
        config.memory_size,
    )
    return LinearMaxEntResult(
        weights=weights,
        iterations=iterations,
        objective=objective,
        gradient_norm=norm,
        converged=converged,
        constant_feature=config.constant_feature,
        num_features=state_features.shape[1],
    )
