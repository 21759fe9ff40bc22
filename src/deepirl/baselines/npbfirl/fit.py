"""Fitting NPB-FIRL: the BIRL likelihood, the chain's run with burn-in, the kept samples as a reward (SPEC §8).

The likelihood is ``P(a|s) = softmax_a(η Q*_r(s, a))`` with ``Q*`` by exact policy iteration,
warm-started from the current sample's policy and values (or, in the warm-up sweeps, ``Q`` of the
smoothed empirical policy); one jitted call per evaluation, compiled once per world shape.

Choices, and why:

* **Burn-in and averaging.** Kept samples are sweeps ``⌈n/2⌉ + 1 … n``, for the mean and the MAP
  alike; the reference averages sweeps ``⌈n/2⌉ … n − 1`` and takes its MAP over ``⌈n/2⌉ … n``.
* **Randomness.** Every draw comes from ``numpy.random.default_rng(config.seed)``: the same config
  and inputs give the same chain.
"""

from __future__ import annotations

import functools
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ...validation import resolve_config
from ...mdp import MDP
from ...problem import Problem
from ...planning import DEFAULT_MAX_ITER
from ...planning.values import DEFAULT_MAX_POLICY_ITER
from ...planning.common import q_values, working_dtype
from ...planning.values import solve_policy_evaluation, solve_policy_iteration
from ...rewards import prepare_features
from ..features import as_state_features
from .chain import Chain, Sample, initial_sample
from .config import NPBFIRLConfig
from .priors import atomic_features, composite_features

__all__ = ["NPBFIRLResult", "fit_npbfirl"]


# --- likelihoods (jitted; fixed shapes, so one compilation per world shape) -----------------------


def _softmax_log_likelihood(q: jax.Array, counts: jax.Array, eta: jax.Array) -> jax.Array:
    """``Σ_{s,a} cnt(s,a) log softmax_a(η q(s, ·))`` ([CHOI] ``callogsoftmax``)."""
    return jnp.sum(counts * jax.nn.log_softmax(eta * q, axis=1))


@functools.partial(jax.jit, static_argnames=("max_iter", "max_policy_iter"))
def _optimal_log_likelihood(mdp, counts, eta, reward, actions, v, tol, max_iter, max_policy_iter):
    """The BIRL likelihood of ``reward`` with ``Q*`` by policy iteration warm-started at (actions, v)."""
    solution = solve_policy_iteration(mdp, reward, actions, v, tol, max_iter, max_policy_iter)
    return _softmax_log_likelihood(solution.q, counts, eta), solution.actions, solution.v, solution.converged


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _demo_policy_log_likelihood(mdp, counts, eta, reward, policy, tol, max_iter):
    """The warm-up likelihood: ``Q`` of the smoothed empirical policy instead of ``Q*`` (SPEC §8.2)."""
    values = solve_policy_evaluation(mdp, reward, policy, tol, max_iter)
    q = jnp.stack(q_values(mdp, reward.astype(values.v.dtype), values.v, mdp.discount.astype(values.v.dtype)), axis=1)
    return _softmax_log_likelihood(q, counts, eta), values.converged


class _Likelihood:
    """``evaluate(reward, warm) -> (log-likelihood, warm', converged)`` for one problem.

    ``warm`` is the warm start of policy iteration (actions, values); the warm-up likelihood has none.
    """

    def __init__(self, mdp: MDP, counts: jax.Array, config: NPBFIRLConfig, dtype: Any, *, warm_up: bool):
        self.mdp, self.counts, self.dtype = mdp, counts, dtype
        self.eta = jnp.asarray(config.eta, dtype)
        self.tol = jnp.asarray(config.solver_tolerance, dtype)
        self.warm_up = warm_up
        if warm_up:  # Laplace-smoothed empirical policy, (cnt + 1) normalised per state
            self.policy = (counts + 1.0) / jnp.sum(counts + 1.0, axis=1, keepdims=True)

    def initial_warm(self) -> Any:
        if self.warm_up:
            return None
        return jnp.zeros((self.mdp.num_states,), jnp.int32), jnp.zeros((self.mdp.num_states,), self.dtype)

    def __call__(self, reward: np.ndarray, warm: Any) -> tuple[float, Any, bool]:
        reward = np.asarray(reward, self.dtype)  # cast on the host: a device-side cast is one more dispatch
        if self.warm_up:
            log_lik, ok = _demo_policy_log_likelihood(
                self.mdp, self.counts, self.eta, reward, self.policy, self.tol, DEFAULT_MAX_ITER
            )
            return float(log_lik), None, bool(ok)
        log_lik, actions, v, ok = _optimal_log_likelihood(
            self.mdp, self.counts, self.eta, reward, warm[0], warm[1], self.tol, DEFAULT_MAX_ITER,
            DEFAULT_MAX_POLICY_ITER,
        )
        return float(log_lik), (actions, v), bool(ok)


# --- the result ----------------------------------------------------------------------------------


class NPBFIRLResult(eqx.Module):
    """The kept NPB-FIRL samples (the estimate's) and how the chain went.

    Samples are padded to a common composite count ``K_max``: ``selected [n, M]``, ``literals
    [n, M, K_max]`` (Z), ``polarity [n, M, K_max]`` (A), ``weights [n, K_max]``, ``mask [n, K_max]``
    (real composites). ``M = D + 1``: the ``D`` binary features and the constant. For
    ``estimate="mean"`` the ``n`` samples are the chain after burn-in, for ``"map"`` the one MAP sample;
    ``result(features)`` averages their rewards on any world's features.

    History over the initial state and every sweep (warm-up sweeps excluded): ``log_posterior``,
    ``log_likelihood``, ``num_composites``, ``num_selected``. ``objective`` is the log posterior of the
    MAP sample (``"map"``) or of the last sample (``"mean"``); ``iterations`` counts sweeps;
    ``evaluations`` the likelihood evaluations (policy iterations) of the chain, warm-up included;
    ``converged`` says every one of them converged.
    """

    selected: jax.Array
    literals: jax.Array
    polarity: jax.Array
    weights: jax.Array
    mask: jax.Array
    log_posterior: jax.Array
    log_likelihood: jax.Array
    num_composites: jax.Array
    num_selected: jax.Array
    objective: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    converged: jax.Array
    num_features: int = eqx.field(static=True)  # D, without the constant column
    estimate: str = eqx.field(static=True)

    @property
    def num_samples(self) -> int:
        return self.weights.shape[0]

    def reward(self, features: Any) -> jax.Array:
        """Mean reward of the samples on any world's binary features: ``[S, D] → [S]``, ``[H, W, D] → [H, W]``."""
        features = prepare_features(features, self.num_features, (2, 3), "NPBFIRLResult", self.weights.dtype)
        atoms = atomic_features(features.reshape(-1, self.num_features))

        def add_sample(total, sample):
            selected, literals, polarity, weights, mask = sample
            used = literals & selected[:, None] & mask[None, :]
            return total + composite_features(atoms, used, polarity) @ jnp.where(mask, weights, 0.0), None

        samples = (self.selected, self.literals, self.polarity, self.weights, self.mask)
        # A scan keeps one sample's [S, K_max] features alive at a time, whatever the world's size.
        total, _ = jax.lax.scan(add_sample, jnp.zeros(atoms.shape[0], atoms.dtype), samples)
        return (total / self.num_samples).reshape(features.shape[:-1])

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this result's structure from (:mod:`deepirl.saved`)."""
        samples, _, width = self.literals.shape
        return {
            "class": "NPBFIRLResult",
            "in_features": self.num_features,
            "samples": int(samples),
            "max_composites": int(width),
            "history": int(self.log_posterior.shape[0]),
            "estimate": self.estimate,
        }

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> NPBFIRLResult:
        """A result of the described structure (its values are irrelevant: :mod:`deepirl.saved` loads them)."""
        depth = int(spec["in_features"])
        samples, width, history = int(spec["samples"]), int(spec["max_composites"]), int(spec["history"])
        atoms = depth + 1  # the features and the constant column

        def flags(*shape):
            return jnp.zeros(shape, bool)

        return cls(
            selected=flags(samples, atoms),
            literals=flags(samples, atoms, width),
            polarity=flags(samples, atoms, width),
            weights=jnp.zeros((samples, width), dtype),
            mask=flags(samples, width),
            log_posterior=jnp.zeros(history, dtype),
            log_likelihood=jnp.zeros(history, dtype),
            num_composites=jnp.zeros(history, jnp.int32),
            num_selected=jnp.zeros(history, jnp.int32),
            objective=jnp.zeros((), dtype),
            iterations=jnp.zeros((), jnp.int32),
            evaluations=jnp.zeros((), jnp.int32),
            converged=jnp.zeros((), bool),
            num_features=depth,
            estimate=str(spec["estimate"]),
        )

    def __call__(self, features: Any) -> jax.Array:
        return self.reward(features)


def _pad(samples: list[Sample], dtype: Any) -> dict[str, jax.Array]:
    """The samples as arrays padded to the largest composite count (at least 1)."""
    width = max(1, max(s.num_composites for s in samples))
    size = samples[0].selected.size
    literals = np.zeros((len(samples), size, width), bool)
    polarity = np.zeros_like(literals)
    weights = np.zeros((len(samples), width))
    mask = np.zeros((len(samples), width), bool)
    for n, s in enumerate(samples):
        k = s.num_composites
        literals[n, :, :k], polarity[n, :, :k], weights[n, :k], mask[n, :k] = s.z, s.polarity, s.weights, True
    return {
        "selected": jnp.asarray(np.stack([s.selected for s in samples])),
        "literals": jnp.asarray(literals),
        "polarity": jnp.asarray(polarity),
        "weights": jnp.asarray(weights, dtype),
        "mask": jnp.asarray(mask),
    }


# --- the fit -------------------------------------------------------------------------------------


def _run_sweeps(chain: Chain, sweeps: int, bar: Any, done: int) -> tuple[list[Sample], list[tuple[float, float]]]:
    """``sweeps`` sweeps from the chain's current state; the states after each and (log post, log lik)."""
    samples, trace = [], []
    for n in range(sweeps):
        chain.sweep()
        samples.append(chain.sample.copy())
        trace.append((chain.log_posterior(), chain.log_lik))
        bar.update(done + n + 1, trace[-1][0], trace[-1][1])
    return samples, trace


def fit_npbfirl(problem: Problem, config: NPBFIRLConfig | None = None) -> NPBFIRLResult:
    """Sample the NPB-FIRL posterior by the reference's MCMC (SPEC §8); see :mod:`deepirl.baselines.npbfirl`.

    ``problem.features`` must be binary (``[S, D]``, or ``[H, W, D]`` on a grid); a constant column is
    appended. The same config and problem give the same result. Runs in the features' floating dtype.

    Args:
        problem: the :class:`~deepirl.Problem`; its features are 0/1, ``[S, D]`` or ``[H, W, D]`` on a grid only.
        config: the :class:`NPBFIRLConfig` (its ``progress`` shows a bar on stderr); None: its defaults.

    Returns:
        The :class:`NPBFIRLResult`: the kept samples (``max_iterations - burn_in`` after burn-in for
        ``"mean"``, the one MAP sample of them for ``"map"``), padded to ``K_max`` composites, the chain's
        history over its ``1 + max_iterations`` states, ``objective``, ``iterations``, ``evaluations``
        and ``converged``; ``result.reward(features)`` averages the samples' rewards.

    Raises:
        InputError: ``config`` is not an :class:`NPBFIRLConfig`, a feature is not 0 or 1, or the features
            are not ``[S, D]`` or the grid's ``[H, W, D]``.
    """
    from ...progress import FitProgress  # the progress bar of deepirl.fit

    config = resolve_config(config, NPBFIRLConfig)
    mdp, features, demos = problem.mdp, problem.features, problem.demos
    state_features = as_state_features(mdp, features)
    dtype = working_dtype(mdp, state_features)
    atoms = np.asarray(atomic_features(state_features), np.float64)
    counts = demos.state_action_counts(mdp.num_states, mdp.num_actions, dtype)
    rng = np.random.default_rng(config.seed)
    bar = FitProgress(config.max_pre_iters + config.max_iterations, config.progress)
    likelihood = _Likelihood(mdp, counts, config, dtype, warm_up=False)
    start = initial_sample(atoms.shape[1], config, rng)
    if config.max_pre_iters:
        warm_up = Chain(atoms, config, rng, _Likelihood(mdp, counts, config, dtype, warm_up=True))
        warm_up.start(start, None)
        samples, trace = _run_sweeps(warm_up, config.max_pre_iters, bar, 0)
        start = samples[int(np.argmax([t[0] for t in trace]))].copy()
    chain = Chain(atoms, config, rng, likelihood)
    chain.start(start, likelihood.initial_warm())
    history = [(chain.log_posterior(), chain.log_lik)]
    counts_history = [(start.num_composites, int(start.selected.sum()))]
    samples, trace = _run_sweeps(chain, config.max_iterations, bar, config.max_pre_iters)
    bar.close()
    history += trace
    counts_history += [(s.num_composites, int(s.selected.sum())) for s in samples]
    kept, kept_trace = samples[config.burn_in :], trace[config.burn_in :]
    if config.estimate == "map":
        best = int(np.argmax([t[0] for t in kept_trace]))
        kept, objective = [kept[best]], kept_trace[best][0]
    else:
        objective = trace[-1][0]
    history_array = np.asarray(history)
    return NPBFIRLResult(
        **_pad(kept, dtype),
        log_posterior=jnp.asarray(history_array[:, 0], dtype),
        log_likelihood=jnp.asarray(history_array[:, 1], dtype),
        num_composites=jnp.asarray([c[0] for c in counts_history], jnp.int32),
        num_selected=jnp.asarray([c[1] for c in counts_history], jnp.int32),
        objective=jnp.asarray(objective, dtype),
        iterations=jnp.asarray(config.max_iterations, jnp.int32),
        evaluations=jnp.asarray(chain.evaluations + (warm_up.evaluations if config.max_pre_iters else 0), jnp.int32),
        converged=jnp.asarray(chain.failures == 0 and (not config.max_pre_iters or warm_up.failures == 0)),
        num_features=state_features.shape[1],
        estimate=config.estimate,
    )
