"""NPB-FIRL (Choi & Kim 2013): Bayesian nonparametric feature construction for IRL (SPEC §8).

The reward is a weighted sum of *composite* features, each a conjunction of possibly negated
*atomic* binary features (the world's binary features plus a constant-1 column):

    ψ_k(s) = ∧_{m : Z_mk = 1, T_m = 1} ( U_sm if A_mk = 1 else ¬U_sm )   (empty conjunction → 0),
    r(s)   = Σ_k w_k ψ_k(s).

Priors: ``T ∈ {0,1}^M`` selects which atomic features may be used (Bernoulli with a Beta(a, b)
rate, integrated out); ``Z ∈ {0,1}^{M×K}`` follows the two-parameter Indian buffet process (α, β),
so the number of composites ``K`` is unbounded; ``A`` (literal polarity) is Bernoulli(½); weights
``w_k ~ N(0, σ²)``. The likelihood is BIRL's: ``P(a|s) = softmax_a(η Q*_r(s, a))`` with ``Q*`` of the
optimal deterministic policy for ``r`` (exact policy iteration, :func:`deepirl.policy_iteration`,
warm-started from the current sample's policy and values), ``log L = Σ_{s,a} cnt(s,a) log P(a|s)``.

:func:`fit_npbfirl` runs the reference's MCMC ([CHOI] ``npbfirlrun``, SPEC §8.2); one sweep is

1. a Gibbs flip of each ``T_i`` (random order);
2. for each row ``i`` of ``Z`` (random order): Gibbs flips of ``Z_ik`` for the columns used by
   other rows, prior ``m_{−i,k} / (M + β − 1)``; then a Metropolis–Hastings move that replaces the
   row's singleton columns by ``k_new ~ Poisson(αβ / (β + M − 1))`` new ones (``A`` and ``w`` from
   the prior), accepted with the likelihood ratio;
3. a Gibbs flip of each ``A_ik`` (likelihood only where ``T_i = Z_ik = 1``, else a fair coin);
4. a Gaussian random-walk MH step (std λ) on each weight.

The first ``⌈iterations / 2⌉`` sweeps are burn-in; the estimate is the mean reward over the rest
(``estimate="mean"``) or their maximum-a-posteriori sample (``"map"``). Transfer rebuilds the
composites on another world's atomic features and averages likewise (:class:`NPBFIRLResult`).

Choices, and why:

* **The chain stays in NumPy, the likelihood is one jitted call.** ``K`` changes from move to move,
  so the sampler is Python over NumPy arrays (the feature matrix ``[S, K]`` is updated one column at
  a time); each likelihood evaluation receives only the candidate reward ``[S]`` and the warm start,
  fixed shapes, so the jitted policy iteration compiles once per world shape. The current sample's
  log-likelihood, policy and values are cached, so a Gibbs flip evaluates one candidate, not both
  values of the bit; a move that leaves the reward unchanged (a flip on an unselected atomic
  feature, a weight of an all-zero composite, an A entry outside every conjunction) is decided by
  the prior alone, without a solve — exactly what the reference's ``useLk`` flags do, checked here
  on the features themselves.
* **Selector prior.** :func:`selector_log_prior` is the exact Beta–Bernoulli marginal
  ``B(a + ΣT, b + M − ΣT) / B(a, b)`` and the Gibbs flip of ``T_i`` uses its conditional
  ``P(T_i = 1 | T_−i) ∝ a + n_−i``, ``P(T_i = 0 | T_−i) ∝ b + M − 1 − n_−i``. The reference's flip
  uses ``b + M − n_−i`` (the conditional of a Beta(a, b + 1) prior) and reports a different,
  unnormalised log prior; the difference is one pseudo-count of ``b`` (9 vs 10).
* **IBP prior in left-ordered form.** :func:`ibp_log_prior` is the probability of ``Z``'s
  left-ordered equivalence class, with ``K_h`` the multiplicities of identical columns, so it does not
  depend on column order (the reference counts new columns per row in storage order, which the
  singleton moves scramble). Only the reported log posterior and the MAP choice use it; the moves use
  the IBP's conditionals, as the reference does.
* **Burn-in and averaging.** Kept samples are sweeps ``⌈n/2⌉ + 1 … n``, for the mean and the MAP
  alike; the reference averages sweeps ``⌈n/2⌉ … n − 1`` and takes its MAP over ``⌈n/2⌉ … n``.
* **Randomness.** Every draw comes from ``numpy.random.default_rng(config.seed)``: the same config
  and inputs give the same chain.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..benchmarks.world import check_bool, check_int, check_real, resolve_config, set_frozen
from ..demos import Demonstrations
from ..errors import InputError
from ..mdp import MDP, _is_concrete
from ..planning import (
    DEFAULT_MAX_ITER,
    DEFAULT_MAX_POLICY_ITER,
    _policy_evaluation,
    _policy_iteration,
    _q_values,
    _working_dtype,
)
from ..rewards import _prepare_features
from .linear_maxent import _state_features, design_matrix

__all__ = [
    "ESTIMATES",
    "NPBFIRLConfig",
    "NPBFIRLResult",
    "atomic_features",
    "composite_features",
    "fit_npbfirl",
    "ibp_log_prior",
    "selector_log_prior",
    "weight_log_prior",
]

#: What the fit returns: the posterior-mean reward of the kept samples, or their MAP sample.
ESTIMATES = ("mean", "map")


@dataclass(frozen=True)
class NPBFIRLConfig:
    """Settings of :func:`fit_npbfirl`; defaults are SPEC §8.2's recommendation (Choi's experiment scripts).

    * ``eta`` — confidence η of the softmax likelihood: 5 ([CHOI] gridworld/objectworld script).
    * ``alpha`` / ``beta`` — IBP concentration α and β: 1, 1.
    * ``a`` / ``b`` — Beta(a, b) prior of the selector's rate: 1, 9 (script; the defaults file has b = 4).
    * ``sigma`` — std σ of the Gaussian weight prior: 1.
    * ``normal_prior`` — Gaussian weight prior (True), or the reference's uniform alternative:
      log prior 0, initial and new weights ``Uniform(0, 1)`` ([CHOI] ``initw``).
    * ``proposal_std`` — std λ of the random-walk weight proposal: 1.
    * ``max_iterations`` — MCMC sweeps: 300; the first ``⌈max_iterations / 2⌉`` are burn-in.
    * ``max_pre_iters`` — warm-up sweeps under the smoothed empirical policy's Q: 0 (SPEC §8.2).
    * ``estimate`` — ``"mean"`` (posterior-mean reward, ``return_mean = 1``) or ``"map"``.
    * ``solver_tolerance`` — policy evaluation tolerance inside policy iteration: 1e-8 (in float32 the
      dtype's resolution, ≈ 1e-6 relative, is reached first).
    * ``seed`` — seed of the chain's NumPy generator: 0 (SPEC §2.6).
    * ``progress`` — a progress bar on stderr: None shows it on a terminal only.
    """

    eta: float = 5.0
    alpha: float = 1.0
    beta: float = 1.0
    a: float = 1.0
    b: float = 9.0
    sigma: float = 1.0
    normal_prior: bool = True
    proposal_std: float = 1.0
    max_iterations: int = 300
    max_pre_iters: int = 0
    estimate: str = "mean"
    solver_tolerance: float = 1e-8
    seed: int = 0
    progress: bool | None = None

    def __post_init__(self) -> None:
        for name in ("eta", "alpha", "beta", "a", "b", "sigma", "proposal_std", "solver_tolerance"):
            set_frozen(self, name, check_real(name, getattr(self, name), 0.0, np.inf, open_low=True))
        set_frozen(self, "normal_prior", check_bool("normal_prior", self.normal_prior))
        set_frozen(self, "max_iterations", check_int("max_iterations", self.max_iterations, 1))
        set_frozen(self, "max_pre_iters", check_int("max_pre_iters", self.max_pre_iters, 0))
        if self.estimate not in ESTIMATES:
            raise InputError(f"estimate must be one of {', '.join(ESTIMATES)}, got {self.estimate!r}")
        set_frozen(self, "seed", check_int("seed", self.seed, 0))
        if self.progress is not None:
            set_frozen(self, "progress", check_bool("progress", self.progress))

    @property
    def burn_in(self) -> int:
        """Sweeps discarded before the kept samples: ``⌈max_iterations / 2⌉`` ([CHOI])."""
        return math.ceil(self.max_iterations / 2)


# --- priors --------------------------------------------------------------------------------------


def _log_beta(x: float, y: float) -> float:
    return math.lgamma(x) + math.lgamma(y) - math.lgamma(x + y)


def selector_log_prior(selected: Any, a: float, b: float) -> float:
    """``log P(T)`` with ``T_i ~ Bernoulli(ρ)``, ``ρ ~ Beta(a, b)`` integrated out.

    ``P(T) = B(a + n, b + M − n) / B(a, b)`` for ``n = ΣT`` ones among ``M``: the probability of this
    particular vector (summing over all ``2^M`` vectors gives 1).
    """
    selected = np.asarray(selected, bool)
    n, size = int(selected.sum()), selected.size
    return _log_beta(a + n, b + size - n) - _log_beta(a, b)


def ibp_log_prior(z: Any, alpha: float, beta: float) -> float:
    """Two-parameter IBP log probability of ``Z [M, K]``'s left-ordered equivalence class.

    ``log P([Z]) = K log(αβ) − Σ_h log K_h! − α Σ_{n=1}^{M} β / (β + n − 1) + Σ_k log B(m_k, M − m_k + β)``
    with ``m_k`` the column sums and ``K_h`` how many columns share the binary pattern (history) ``h``.
    Normalisation: summed over all equivalence classes (all multisets of non-zero columns) it is 1,
    and the classes with ``K`` columns together have the Poisson probability of ``K`` with mean
    ``α Σ_n β / (β + n − 1)``. (The same formula with ``K_h`` = new columns at row ``h`` is the
    probability of one matrix whose columns are in order of first appearance, SPEC §8.1; the two differ
    by the number of such matrices in a class.) Columns must be non-empty.
    """
    z = np.asarray(z, bool)
    if z.ndim != 2:
        raise InputError(f"Z must be a matrix [M, K], got shape {z.shape}")
    rows, columns = z.shape
    counts = z.sum(axis=0)
    if np.any(counts == 0):
        raise InputError(f"column {int(np.argmin(counts))} of Z is empty: IBP matrices have no empty columns")
    rate = alpha * sum(beta / (beta + n - 1) for n in range(1, rows + 1))
    log_p = columns * math.log(alpha * beta) - rate
    if columns:
        _, multiplicities = np.unique(z.T, axis=0, return_counts=True)
        log_p -= sum(math.lgamma(k + 1) for k in multiplicities)
        log_p += sum(_log_beta(m, rows - m + beta) for m in counts)
    return log_p


def weight_log_prior(weights: Any, sigma: float, normal_prior: bool = True) -> float:
    """``−wᵀw / (2σ²)`` for the Gaussian prior (up to its constant, as [CHOI] ``callogprw``); 0 for the uniform one."""
    weights = np.asarray(weights, np.float64)
    return float(-(weights @ weights) / (2.0 * sigma**2)) if normal_prior else 0.0


# --- features ------------------------------------------------------------------------------------


def atomic_features(features: Any) -> Any:
    """``[S, D] → [S, D + 1]``: binary features and a constant-1 column (SPEC §8.1, ``all_features = 1``).

    Raises ``ValueError`` naming the first entry that is not 0 or 1.
    """
    if _is_concrete(features):
        values = np.asarray(features)
        bad = (values != 0) & (values != 1)
        if bad.any():
            s, k = np.argwhere(bad)[0]
            raise InputError(
                f"NPB-FIRL needs binary features (0 or 1): feature {k} of state {s} is {values[s, k]:g}"
            )
    return design_matrix(jnp.asarray(features), True)


def composite_features(atoms: Any, literals: Any, polarity: Any) -> Any:
    """Composite features ``[S, K]`` (0/1, the atoms' dtype) for NumPy or JAX arrays alike.

    ``atoms [S, M]`` are 0/1; ``literals [M, K]`` (bool) says which atomic features enter each
    conjunction (``Z ∧ T``); ``polarity [M, K]`` (bool) whether a literal is the feature (True) or its
    negation. A state satisfies a conjunction when none of its literals is missed; an empty
    conjunction is 0 everywhere.
    """
    used = literals.astype(atoms.dtype)
    positive = used * polarity.astype(atoms.dtype)
    negative = used - positive
    misses = atoms @ negative + (1 - atoms) @ positive  # integers, exact in floating point
    return ((misses == 0) & literals.any(axis=0)).astype(atoms.dtype)


# --- likelihoods (jitted; fixed shapes, so one compilation per world shape) -----------------------


def _softmax_log_likelihood(q: jax.Array, counts: jax.Array, eta: jax.Array) -> jax.Array:
    """``Σ_{s,a} cnt(s,a) log softmax_a(η q(s, ·))`` ([CHOI] ``callogsoftmax``)."""
    return jnp.sum(counts * jax.nn.log_softmax(eta * q, axis=1))


@functools.partial(jax.jit, static_argnames=("max_iter", "max_policy_iter"))
def _optimal_log_likelihood(mdp, counts, eta, reward, actions, v, tol, max_iter, max_policy_iter):
    """The BIRL likelihood of ``reward`` with ``Q*`` by policy iteration warm-started at (actions, v)."""
    solution = _policy_iteration(mdp, reward, actions, v, tol, max_iter, max_policy_iter)
    return _softmax_log_likelihood(solution.q, counts, eta), solution.actions, solution.v, solution.converged


@functools.partial(jax.jit, static_argnames=("max_iter",))
def _demo_policy_log_likelihood(mdp, counts, eta, reward, policy, tol, max_iter):
    """The warm-up likelihood: ``Q`` of the smoothed empirical policy instead of ``Q*`` (SPEC §8.2)."""
    values = _policy_evaluation(mdp, reward, policy, tol, max_iter)
    q = jnp.stack(_q_values(mdp, reward.astype(values.d.dtype), values.d, mdp.discount.astype(values.d.dtype)), axis=1)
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


# --- the sampler ---------------------------------------------------------------------------------


class Sample:
    """One state of the chain: selector ``T [M]``, ``Z [M, K]``, polarity ``A [M, K]``, weights ``w [K]``."""

    __slots__ = ("selected", "z", "polarity", "weights")

    def __init__(self, selected: np.ndarray, z: np.ndarray, polarity: np.ndarray, weights: np.ndarray):
        self.selected, self.z, self.polarity, self.weights = selected, z, polarity, weights

    def copy(self) -> "Sample":
        return Sample(self.selected.copy(), self.z.copy(), self.polarity.copy(), self.weights.copy())

    @property
    def num_composites(self) -> int:
        return self.z.shape[1]


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x >= 0 else math.exp(x) / (1.0 + math.exp(x))


class _Chain:
    """The reference's sampler over (T, Z, A, w), with the current features, reward and likelihood cached.

    ``likelihood(reward, warm)`` is any function of the candidate reward (a constant one samples the
    prior, which the tests use).
    """

    def __init__(self, atoms: np.ndarray, config: NPBFIRLConfig, rng: np.random.Generator, likelihood: Any):
        self.atoms = np.asarray(atoms, np.float64)
        self.config, self.rng, self.likelihood = config, rng, likelihood
        self.num_atoms = self.atoms.shape[1]
        self.evaluations = 0
        self.failures = 0  # likelihood evaluations whose solver did not converge

    # -- state --

    def start(self, sample: Sample, warm: Any) -> None:
        self.sample = sample
        self.features = self._columns(sample.selected, sample.z, sample.polarity)
        self.log_lik, self.warm = self._evaluate(self.features @ sample.weights, warm)

    def _columns(self, selected, z, polarity) -> np.ndarray:
        used = z & selected[:, None]
        rows = np.flatnonzero(used.any(axis=1))  # few atoms are selected: multiply only their columns
        return composite_features(self.atoms[:, rows], used[rows], polarity[rows])

    def _evaluate(self, reward: np.ndarray, warm: Any) -> tuple[float, Any]:
        log_lik, warm, ok = self.likelihood(reward, warm)
        self.evaluations += 1
        self.failures += not ok
        return log_lik, warm

    def _try(self, features: np.ndarray, weights: np.ndarray, changed: bool, log_prior_ratio: float, gibbs: bool) -> bool:
        """Decide a move to ``(features, weights)``; on acceptance the caller stores the new sample.

        ``gibbs``: accept with ``σ(Δ)`` (a Gibbs flip of a bit), else MH with ``min(1, e^Δ)``, where
        ``Δ`` is the log-likelihood ratio plus ``log_prior_ratio``. An unchanged reward needs no solve.
        """
        if changed:
            log_lik, warm = self._evaluate(features @ weights, self.warm)
        else:
            log_lik, warm = self.log_lik, self.warm
        delta = log_lik - self.log_lik + log_prior_ratio
        threshold = _sigmoid(delta) if gibbs else math.exp(min(delta, 0.0))
        if self.rng.random() >= threshold:
            return False
        self.features, self.log_lik, self.warm = features, log_lik, warm
        return True

    # -- moves --

    def update_selector(self, i: int) -> None:
        """Gibbs flip of ``T_i`` under the Beta–Bernoulli conditional (see the module docstring)."""
        s, cfg = self.sample, self.config
        others = int(s.selected.sum()) - int(s.selected[i])
        log_on_odds = math.log(cfg.a + others) - math.log(cfg.b + self.num_atoms - 1 - others)
        selected = s.selected.copy()
        selected[i] = not selected[i]
        affected = np.flatnonzero(s.z[i])
        features = self.features.copy()
        features[:, affected] = self._columns(selected, s.z[:, affected], s.polarity[:, affected])
        changed = not np.array_equal(features[:, affected], self.features[:, affected])
        if self._try(features, s.weights, changed, log_on_odds if selected[i] else -log_on_odds, gibbs=True):
            s.selected = selected

    def _flip_entry(self, which: str, i: int, k: int, log_prior_ratio: float) -> None:
        """Gibbs flip of ``Z_ik`` or ``A_ik``: only column ``k`` of the features can change."""
        s = self.sample
        z, polarity = s.z.copy(), s.polarity.copy()
        target = z if which == "z" else polarity
        target[i, k] = not target[i, k]
        if s.selected[i]:
            features = self.features.copy()
            features[:, k] = self._columns(s.selected, z[:, k : k + 1], polarity[:, k : k + 1])[:, 0]
            changed = not np.array_equal(features[:, k], self.features[:, k])
        else:  # an unselected atom is in no conjunction: the prior alone decides
            features, changed = self.features, False
        if self._try(features, s.weights, changed, log_prior_ratio, gibbs=True):
            s.z, s.polarity = z, polarity

    def update_row(self, i: int) -> None:
        """Gibbs flips of row ``i`` of Z over the shared columns, then the singleton MH move (SPEC §8.2)."""
        s, cfg, size = self.sample, self.config, self.num_atoms
        shared_counts = s.z.sum(axis=0) - s.z[i]
        shared = np.flatnonzero(shared_counts > 0)
        for k in self.rng.permutation(shared):
            mu = shared_counts[k] / (size + cfg.beta - 1)
            log_on_odds = math.log(mu) - math.log1p(-mu)
            self._flip_entry("z", i, k, -log_on_odds if s.z[i, k] else log_on_odds)
        self._replace_singletons(i, shared)

    def _new_weights(self, count: int) -> np.ndarray:
        if self.config.normal_prior:
            return self.rng.normal(0.0, self.config.sigma, count)
        return self.rng.random(count)

    def _replace_singletons(self, i: int, shared: np.ndarray) -> None:
        """Propose ``Poisson(αβ / (β + M − 1))`` new columns owned by row ``i`` in place of its singletons."""
        s, cfg, size = self.sample, self.config, self.num_atoms
        count = self.rng.poisson(cfg.alpha * cfg.beta / (cfg.beta + size - 1))
        new_polarity = self.rng.random((size, count)) < 0.5
        new_weights = self._new_weights(count)
        new_z = np.zeros((size, count), bool)
        new_z[i] = True
        new_features = self._columns(s.selected, new_z, new_polarity)
        singletons = np.setdiff1d(np.arange(s.num_composites), shared)
        changed = bool(self.features[:, singletons].any() or new_features.any())
        features = np.concatenate([self.features[:, shared], new_features], axis=1)
        weights = np.concatenate([s.weights[shared], new_weights])
        if self._try(features, weights, changed, 0.0, gibbs=False):
            s.z = np.concatenate([s.z[:, shared], new_z], axis=1)
            s.polarity = np.concatenate([s.polarity[:, shared], new_polarity], axis=1)
            s.weights = weights

    def update_polarities(self) -> None:
        """Gibbs flips of A: fair coins where no conjunction uses the entry, the likelihood elsewhere.

        The coin flips change no reward, so flipping them all at once (before the others) samples the
        same distribution as the reference's interleaved order.
        """
        s = self.sample
        used = s.z & s.selected[:, None]
        coins = self.rng.random(s.polarity.shape) < 0.5
        s.polarity = s.polarity ^ (coins & ~used)
        for i in self.rng.permutation(self.num_atoms):
            for k in self.rng.permutation(np.flatnonzero(used[i])):
                self._flip_entry("a", i, k, 0.0)

    def update_weights(self) -> None:
        """Random-walk MH on each weight, proposal std λ, under the weight prior."""
        s, cfg = self.sample, self.config
        for k in self.rng.permutation(s.num_composites):
            weights = s.weights.copy()
            weights[k] += self.rng.normal(0.0, cfg.proposal_std)
            log_prior_ratio = weight_log_prior(weights[k : k + 1], cfg.sigma, cfg.normal_prior) - weight_log_prior(
                s.weights[k : k + 1], cfg.sigma, cfg.normal_prior
            )
            if self._try(self.features, weights, bool(self.features[:, k].any()), log_prior_ratio, gibbs=False):
                s.weights = weights

    def sweep(self) -> None:
        """One MCMC iteration: T, then Z row by row, then A, then w (SPEC §8.2)."""
        for i in self.rng.permutation(self.num_atoms):
            self.update_selector(i)
        for i in self.rng.permutation(self.num_atoms):
            self.update_row(i)
        self.update_polarities()
        self.update_weights()

    def log_posterior(self) -> float:
        s, cfg = self.sample, self.config
        return (
            self.log_lik
            + weight_log_prior(s.weights, cfg.sigma, cfg.normal_prior)
            + ibp_log_prior(s.z, cfg.alpha, cfg.beta)
            + selector_log_prior(s.selected, cfg.a, cfg.b)
        )


def initial_sample(num_atoms: int, config: NPBFIRLConfig, rng: np.random.Generator) -> Sample:
    """The reference's initialisation ([CHOI] ``initx``): T, Z, A and w drawn from their priors.

    ``T ~ Bernoulli(ρ)``, ``ρ ~ Beta(a, b)``, redrawn until some feature is selected; ``Z`` by the
    two-parameter IBP's generative process; ``A ~ Bernoulli(½)``, redrawn (up to 1000 times) until
    not all zero; ``w`` from the weight prior.
    """
    selected = np.zeros(num_atoms, bool)
    while not selected.any():
        selected = rng.random(num_atoms) < rng.beta(config.a, config.b)
    z = np.ones((1, rng.poisson(config.alpha)), bool)
    for row in range(2, num_atoms + 1):
        rate = config.beta + row - 1
        old = rng.random(z.shape[1]) < z.sum(axis=0) / rate
        new = rng.poisson(config.alpha * config.beta / rate)
        z = np.block([[z, np.zeros((z.shape[0], new), bool)], [old[None, :], np.ones((1, new), bool)]])
    polarity = np.zeros(z.shape, bool)
    for _ in range(1000):
        polarity = rng.random(z.shape) < 0.5
        if polarity.any() or polarity.size == 0:
            break
    weights = rng.normal(0.0, config.sigma, z.shape[1]) if config.normal_prior else rng.random(z.shape[1])
    return Sample(selected, z, polarity, weights)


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
        features = _prepare_features(features, self.num_features, (2, 3), "NPBFIRLResult", self.weights.dtype)
        atoms = atomic_features(features.reshape(-1, self.num_features))

        def add_sample(total, sample):
            selected, literals, polarity, weights, mask = sample
            used = literals & selected[:, None] & mask[None, :]
            return total + composite_features(atoms, used, polarity) @ jnp.where(mask, weights, 0.0), None

        samples = (self.selected, self.literals, self.polarity, self.weights, self.mask)
        # A scan keeps one sample's [S, K_max] features alive at a time, whatever the world's size.
        total, _ = jax.lax.scan(add_sample, jnp.zeros(atoms.shape[0], atoms.dtype), samples)
        return (total / self.num_samples).reshape(features.shape[:-1])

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


def _run_sweeps(chain: _Chain, sweeps: int, bar: Any, done: int) -> tuple[list[Sample], list[tuple[float, float]]]:
    """``sweeps`` sweeps from the chain's current state; the states after each and (log post, log lik)."""
    samples, trace = [], []
    for n in range(sweeps):
        chain.sweep()
        samples.append(chain.sample.copy())
        trace.append((chain.log_posterior(), chain.log_lik))
        bar.update(done + n + 1, trace[-1][0], trace[-1][1])
    return samples, trace


def fit_npbfirl(mdp: MDP, features: Any, demos: Demonstrations, config: NPBFIRLConfig | None = None) -> NPBFIRLResult:
    """Sample the NPB-FIRL posterior by the reference's MCMC (SPEC §8); see the module docstring.

    ``features`` are binary, ``[S, D]`` or on a grid ``[H, W, D]``; a constant column is appended.
    The same config and inputs give the same result. Runs in the features' floating dtype.
    """
    from ..train import _Progress  # the trainer's progress bar; imported here to keep import order simple

    config = resolve_config(config, NPBFIRLConfig)
    state_features = _state_features(mdp, features)
    demos.validate(mdp)
    dtype = _working_dtype(mdp, state_features)
    atoms = np.asarray(atomic_features(state_features), np.float64)
    counts = demos.state_action_counts(mdp.num_states, mdp.num_actions, dtype)
    rng = np.random.default_rng(config.seed)
    bar = _Progress(config.max_pre_iters + config.max_iterations, config.progress)
    likelihood = _Likelihood(mdp, counts, config, dtype, warm_up=False)
    start = initial_sample(atoms.shape[1], config, rng)
    if config.max_pre_iters:
        warm_up = _Chain(atoms, config, rng, _Likelihood(mdp, counts, config, dtype, warm_up=True))
        warm_up.start(start, None)
        samples, trace = _run_sweeps(warm_up, config.max_pre_iters, bar, 0)
        start = samples[int(np.argmax([t[0] for t in trace]))].copy()
    chain = _Chain(atoms, config, rng, likelihood)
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
