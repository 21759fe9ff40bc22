"""NPB-FIRL's MCMC chain over (T, Z, A, w): the sample, the moves of one sweep, the initial draw (SPEC §8.2).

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
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import NPBFIRLConfig
from .priors import composite_features, ibp_log_prior, selector_log_prior, weight_log_prior

__all__ = ["Chain", "Sample", "initial_sample"]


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


class Chain:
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
        """Gibbs flip of ``T_i`` under the Beta–Bernoulli conditional (see :mod:`.priors`)."""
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
