"""Fitting GPIRL as the IRL toolkit does: the objective, the inducing points, L-BFGS with restarts (SPEC §7).

The objective maximised over ``(u, θ)`` (the reward model of :mod:`.kernel`) is the log posterior

    log P(D|r) − ½ uᵀK_uu⁻¹u − ½ log|K_uu| − (n_u/2) log 2π − ½ tr(K_uu⁻²) − Σ_k log(λ_k + 1),

and :func:`fit_gpirl` minimises its negative ``J``. ``log P(D|r)`` is
:func:`deepirl.maxent_gradient` (soft value iteration + visitation, gradient ``μ_D − D``); that
gradient is pulled back to ``(u, θ)`` by reverse-mode autodiff through the kernel algebra only, never
through solver iterations.

* **Optimiser: optax L-BFGS, jitted whole, as for linear MaxEnt** (docs/linear_maxent.md measured
  optax against SciPy's L-BFGS-B there). The loop is linear MaxEnt's,
  :func:`deepirl.baselines.lbfgs.minimise`, with minFunc's stopping tests: ``Σ|∇J| ≤ tolerance`` or a
  step with ``max|Δ| < progress_tolerance``; minFunc's ``MaxFunEvals`` is not counted.
* **Restarts (SPEC §7.3, without warping).** ``initialisations`` (5) runs from ``u ~ Uniform(0, 1)``
  at the inducing points — the first mean-subtracted, a toolkit quirk kept for fidelity — with the
  hyperparameters at their initial values (λ = 1, β = 5), each to the loose ``initial_tolerance``
  (TolFun = 10); the best is kept. Then ``restarts`` (1) run(s) restart L-BFGS (fresh memory) from the
  best, and a final run goes from the best to ``tolerance`` = 1e-5. Without warping the toolkit's
  restart is deterministic, so here it only resets the L-BFGS memory; with warping there are 4
  restarts, each from the best with the warp centres re-drawn, ``m_k ~ Gamma(shape 2, scale 2)``.
* **Inducing points ("examplesplus", the "GPIRL" curve):** the features of all distinct states in the
  demonstrations (in increasing state order), topped up with uniformly drawn unvisited states until
  there are ``num_inducing`` = 64; no cap when more are visited. ``inducing="all"`` uses every state
  ("GPIRL (all states)", [GP11] §5). Inducing points are states of the training world; their features
  are stored so the model transfers.
* **Randomness:** ``jax.random.key(config.seed)`` is split into the key that draws the top-up states,
  one key per initialisation and one per restart, so the same config and inputs give the same fit.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ...validation import check_real, resolve_config
from ...demos import Demonstrations
from ...errors import InputError
from ...maxent import maxent_gradient, maxent_log_likelihood
from ...maxent import visitation_tol_for
from ...mdp import MDP
from ...problem import Problem
from ...planning.common import working_dtype
from ...rewards import prepare_features
from ..features import as_state_features
from ..lbfgs import LBFGSResult, minimise
from .config import INDUCING_CHOICES, GPIRLConfig
from .kernel import GPIRLParams, reward_and_log_prior

__all__ = [
    "INDUCING_CHOICES",
    "GPIRLConfig",
    "GPIRLObjective",
    "GPIRLResult",
    "fit_gpirl",
    "fit_keys",
    "gpirl_objective",
    "inducing_states",
    "initial_params",
    "restart_params",
]

class GPIRLObjective(eqx.Module):
    """``J = −log posterior``, its gradient (a :class:`GPIRLParams`) and the solver state at the point."""

    value: jax.Array
    grad: GPIRLParams
    log_likelihood: jax.Array  # log P(D | r)
    v: jax.Array  # soft values [S], a warm start
    visitation: jax.Array  # D [S], a warm start
    fallback: jax.Array  # True where K_uu needed the eigendecomposition fallback


# --- the objective -------------------------------------------------------------------------------


def _objective(mdp, features, inducing, demos, params, noise, jitter, init_v, init_d, tol) -> GPIRLObjective:
    """``J`` and ``∇J``: ``μ_D − D`` from ``maxent_gradient`` pulled back through the kernel algebra."""

    def parts(p):
        reward, log_prior, fallback = reward_and_log_prior(features, inducing, p, noise, jitter)
        return (reward, log_prior), fallback

    (reward, log_prior), pull, fallback = jax.vjp(parts, params, has_aux=True)
    solve = maxent_gradient(mdp, reward, demos, tol=tol, visitation_tol=visitation_tol_for(tol), init_v=init_v, init_d=init_d)
    (grad,) = pull((solve.grad, jnp.ones_like(log_prior)))
    value = -(solve.log_likelihood + log_prior)
    grad = jax.tree_util.tree_map(jnp.negative, grad)
    return GPIRLObjective(value, grad, solve.log_likelihood, solve.v, solve.visitation, fallback)


# Jitted whole so that eager calls (finite differences, diagnostics) compile once per shape.
_objective_jit = jax.jit(_objective, static_argnums=(5, 6, 9))


def _line_search_value(mdp, features, inducing, demos, noise, jitter, init_v, init_d, tol):
    """``params ↦ J`` for optax's line search (autodiff; the likelihood's custom VJP gives ``μ_D − D``)."""

    def value(params):
        reward, log_prior, _ = reward_and_log_prior(features, inducing, params, noise, jitter)
        log_likelihood = maxent_log_likelihood(mdp, reward, demos, tol=tol, visitation_tol=visitation_tol_for(tol), init_v=init_v, init_d=init_d)
        return -(log_likelihood + log_prior)

    return value


def _check_params(params: GPIRLParams, num_inducing: int, depth: int, dtype: Any) -> GPIRLParams:
    if not isinstance(params, GPIRLParams):
        raise InputError(f"params must be a GPIRLParams, got {type(params).__name__}")
    warp_fields = ("log_scale", "log_centre", "log_noise")
    given = [getattr(params, name) is not None for name in warp_fields]
    if any(given) and not all(given):
        raise InputError(f"params must give all of {', '.join(warp_fields)} (warped kernel) or none of them")
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), params)
    shapes = {"u": (num_inducing,), "log_lambda": (depth,), "log_beta": ()}
    shapes.update({name: (depth,) for name in warp_fields} if all(given) else {})
    for name, shape in shapes.items():
        if getattr(params, name).shape != shape:
            raise InputError(f"params.{name} must have shape {shape}, got {tuple(getattr(params, name).shape)}")
    return params


def gpirl_objective(
    mdp: MDP,
    features: Any,
    inducing_features: Any,
    demos: Demonstrations,
    params: GPIRLParams,
    *,
    noise: float = 1e-2,
    jitter: float = 1e-6,
    solver_tolerance: float = 1e-4,
) -> GPIRLObjective:
    """The objective ``J = −log posterior`` minimised by :func:`fit_gpirl`, and its gradient, at ``params``.

    ``features`` are the MDP's ``[S, D]`` (or ``[H, W, D]``); ``inducing_features`` are ``[n_u, D]``.
    """
    features = as_state_features(mdp, features)
    demos.validate(mdp)
    inducing = prepare_features(inducing_features, features.shape[1], (2,), "GPIRL inducing points", features.dtype)
    params = _check_params(params, inducing.shape[0], features.shape[1], features.dtype)
    noise = check_real("noise", noise, 0.0, np.inf, open_low=True)
    jitter = check_real("jitter", jitter, 0.0, np.inf)
    return _objective_jit(mdp, features, inducing, demos, params, noise, jitter, None, None, solver_tolerance)


# --- inducing points -----------------------------------------------------------------------------


def inducing_states(
    demos: Demonstrations, num_states: int, *, choice: str = "examplesplus", count: int = 64, key: Any
) -> np.ndarray:
    """Inducing states: the distinct demonstrated states (increasing), topped up to ``count`` (SPEC §7.1).

    The top-up draws unvisited states uniformly without replacement with ``key``; no cap applies when
    more than ``count`` states are visited. ``choice="all"`` returns every state.
    """
    if choice not in INDUCING_CHOICES:
        raise InputError(f"choice must be one of {', '.join(INDUCING_CHOICES)}, got {choice!r}")
    if choice == "all":
        return np.arange(num_states)
    visited = np.unique(np.asarray(demos.states)[np.asarray(demos.mask)])
    missing = min(count, num_states) - visited.size
    if missing <= 0:
        return visited
    unvisited = np.setdiff1d(np.arange(num_states), visited)
    extra = np.asarray(jax.random.choice(key, unvisited.size, (missing,), replace=False))
    return np.sort(np.concatenate([visited, unvisited[extra]]))


# --- the fit -------------------------------------------------------------------------------------


# solver_tolerance, noise and jitter are static: Python floats fold into the compiled kernel algebra,
# and maxent_log_likelihood takes its tolerance as a static argument.
@functools.partial(jax.jit, static_argnames=("noise", "jitter", "solver_tolerance", "memory_size"))
def _run(mdp, features, inducing, demos, start, max_iterations, tolerance, progress_tolerance,
         noise, jitter, solver_tolerance, memory_size) -> LBFGSResult:
    """One L-BFGS run from ``start`` (fresh memory) until a minFunc-style stopping test (:mod:`..lbfgs`)."""
    return minimise(
        lambda params, init_v, init_d: _objective(
            mdp, features, inducing, demos, params, noise, jitter, init_v, init_d, solver_tolerance
        ),
        lambda init_v, init_d: _line_search_value(
            mdp, features, inducing, demos, noise, jitter, init_v, init_d, solver_tolerance
        ),
        start,
        max_iterations=max_iterations,
        tolerance=tolerance,
        progress_tolerance=progress_tolerance,
        memory_size=memory_size,
    )


class GPIRLResult(eqx.Module):
    """A fitted GPIRL reward and how the fit ended.

    ``inducing_features [n_u, D]`` are the training world's inducing feature vectors
    (``inducing_states`` their state indices there); ``params`` holds ``u`` and the log-hyperparameters.
    ``iterations`` sums L-BFGS iterations over all runs; ``objective`` is the final ``J``;
    ``gradient_norm`` is ``Σ|∇J|`` there; ``converged`` says the final run stopped on its gradient or
    step test; ``fallback`` says the final ``K_uu`` needed the eigendecomposition fallback.
    """

    inducing_features: jax.Array
    inducing_states: jax.Array
    params: GPIRLParams
    iterations: jax.Array
    objective: jax.Array
    gradient_norm: jax.Array
    converged: jax.Array
    fallback: jax.Array
    noise: float = eqx.field(static=True)
    jitter: float = eqx.field(static=True)

    @property
    def num_features(self) -> int:
        return self.inducing_features.shape[1]

    @property
    def lambdas(self) -> jax.Array:
        """The ARD weights ``λ_k = exp θ_k``."""
        return jnp.exp(self.params.log_lambda)

    @property
    def beta(self) -> jax.Array:
        return jnp.exp(self.params.log_beta)

    def reward(self, features: Any) -> jax.Array:
        """``K(X_new, X_u) K_uu⁻¹ u`` on any world's features: ``[S, D] → [S]``, ``[H, W, D] → [H, W]``."""
        features = prepare_features(features, self.num_features, (2, 3), "GPIRLResult", self.params.u.dtype)
        flat = features.reshape(-1, self.num_features)
        reward, _, _ = reward_and_log_prior(flat, self.inducing_features, self.params, self.noise, self.jitter)
        return reward.reshape(features.shape[:-1])

    def __call__(self, features: Any) -> jax.Array:
        return self.reward(features)

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this result's structure from (:mod:`deepirl.saved`)."""
        return {
            "class": "GPIRLResult",
            "in_features": self.num_features,
            "num_inducing": int(self.inducing_features.shape[0]),
            "warped": bool(self.params.warped),
            "noise": float(self.noise),
            "jitter": float(self.jitter),
        }

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> GPIRLResult:
        """A result of the described structure (its values are irrelevant: :mod:`deepirl.saved` loads them)."""
        depth, inducing, warped = int(spec["in_features"]), int(spec["num_inducing"]), bool(spec["warped"])
        per_feature = (lambda: jnp.zeros(depth, dtype)) if warped else (lambda: None)  # noqa: E731
        params = GPIRLParams(
            u=jnp.zeros(inducing, dtype),
            log_lambda=jnp.zeros(depth, dtype),
            log_beta=jnp.zeros((), dtype),
            log_scale=per_feature(),
            log_centre=per_feature(),
            log_noise=per_feature(),
        )
        return cls(
            inducing_features=jnp.zeros((inducing, depth), dtype),
            inducing_states=jnp.zeros(inducing, jnp.int32),
            params=params,
            iterations=jnp.zeros((), jnp.int32),
            objective=jnp.zeros((), dtype),
            gradient_norm=jnp.zeros((), dtype),
            converged=jnp.zeros((), bool),
            fallback=jnp.zeros((), bool),
            noise=float(spec["noise"]),
            jitter=float(spec["jitter"]),
        )


def initial_params(num_inducing: int, depth: int, config: GPIRLConfig, key: jax.Array, first: bool, dtype: Any):
    """``u ~ Uniform(0, 1)`` (mean-subtracted for the first start, [TK]); hyperparameters at their initial values."""
    u = jax.random.uniform(key, (num_inducing,), dtype)
    if first:
        u = u - jnp.mean(u)

    def constant(value):
        return jnp.full((depth,), math.log(value), dtype)

    warp = {}
    if config.warp:
        warp = {"log_scale": constant(config.initial_warp_scale), "log_centre": constant(config.initial_warp_centre),
                "log_noise": constant(config.initial_warp_noise)}
    return GPIRLParams(
        u=u, log_lambda=constant(config.initial_lambda), log_beta=jnp.asarray(math.log(config.initial_beta), dtype),
        **warp,
    )


def restart_params(best: GPIRLParams, key: jax.Array) -> GPIRLParams:
    """The restart point of SPEC §7.3: ``best``, with warp centres re-drawn ``m_k ~ Gamma(2, scale 2)``."""
    if not best.warped:
        return best  # the toolkit's restart without warping is deterministic
    centre = 2.0 * jax.random.gamma(key, 2.0, best.log_centre.shape, best.log_centre.dtype)
    return eqx.tree_at(lambda p: p.log_centre, best, jnp.log(centre))


def fit_keys(config: GPIRLConfig) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Keys from ``config.seed``: the top-up states', one per initialisation, one per restart."""
    keys = jax.random.split(jax.random.key(config.seed), 1 + config.initialisations + config.num_restarts)
    return keys[0], keys[1 : 1 + config.initialisations], keys[1 + config.initialisations :]


def fit_gpirl(problem: Problem, config: GPIRLConfig | None = None) -> GPIRLResult:
    """Fit GPIRL by L-BFGS with the toolkit's restarts (SPEC §7); see the module docstring.

    ``problem`` (:class:`deepirl.Problem`) holds the MDP, the features (``[S, D]`` or, on a grid,
    ``[H, W, D]``) and the demonstrations. The same config and problem give the same result. Runs in the features' floating dtype.

    Args:
        problem: the :class:`~deepirl.Problem`; its features are ``[S, D]``, or ``[H, W, D]`` on a grid only.
        config: the :class:`GPIRLConfig`; None: its defaults.

    Returns:
        The :class:`GPIRLResult`: ``inducing_features [n_u, D]`` and ``inducing_states [n_u]`` (int32; ``n_u``
        is ``S`` for ``"all"``, else the distinct demonstrated states, topped up to ``min(num_inducing, S)``),
        ``params`` (``u [n_u]``, ``log_lambda [D]``, ``log_beta`` and, warped, ``log_scale`` /
        ``log_centre`` / ``log_noise [D]``), ``iterations`` (L-BFGS iterations of all runs), ``objective``
        and ``gradient_norm`` (``Σ|∇J|``) of the final run, ``converged`` (its L-BFGS tests; the inner solves'
        convergence is not reported) and ``fallback``; ``result.reward(features)`` is the transferred reward.

    Raises:
        InputError: ``config`` is not a :class:`GPIRLConfig`, or the features are not ``[S, D]`` or the
            grid's ``[H, W, D]`` (a map on a non-grid MDP is refused here).
    """
    config = resolve_config(config, GPIRLConfig)
    mdp, features, demos = problem.mdp, problem.features, problem.demos
    state_features = as_state_features(mdp, features)
    dtype = working_dtype(mdp, state_features)
    state_features = state_features.astype(dtype)
    inducing_key, start_keys, restart_keys = fit_keys(config)
    states = inducing_states(
        demos, mdp.num_states, choice=config.inducing, count=config.num_inducing, key=inducing_key
    )
    inducing = state_features[states]
    static = {
        "noise": config.noise,
        "jitter": config.jitter,
        "solver_tolerance": config.solver_tolerance,
        "memory_size": config.memory_size,
    }

    def run(start, tolerance):
        return _run(mdp, state_features, inducing, demos, start, jnp.asarray(config.max_iterations, jnp.int32),
                    jnp.asarray(tolerance, dtype), jnp.asarray(config.progress_tolerance, dtype), **static)

    total = 0
    best = None
    for i, key in enumerate(start_keys):
        start = initial_params(inducing.shape[0], state_features.shape[1], config, key, i == 0, dtype)
        outcome = run(start, config.initial_tolerance)
        total += int(outcome.iterations)
        if best is None or _better(outcome, best):
            best = outcome
    for key in restart_keys:
        outcome = run(restart_params(best.params, key), config.initial_tolerance)
        total += int(outcome.iterations)
        if _better(outcome, best):
            best = outcome
    final = run(best.params, config.tolerance)
    total += int(final.iterations)
    return GPIRLResult(
        inducing_features=inducing,
        inducing_states=jnp.asarray(states, jnp.int32),
        params=final.params,
        iterations=jnp.asarray(total, jnp.int32),
        objective=final.objective.value,
        gradient_norm=final.gradient_norm,
        converged=final.converged,
        fallback=final.objective.fallback,
        noise=config.noise,
        jitter=config.jitter,
    )


def _better(outcome: LBFGSResult, best: LBFGSResult) -> bool:
    """A finite objective below the best so far (NaN never wins)."""
    value, best_value = float(outcome.objective.value), float(best.objective.value)
    return math.isfinite(value) and not value >= best_value
