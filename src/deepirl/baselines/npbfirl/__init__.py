"""NPB-FIRL (Choi & Kim 2013): Bayesian nonparametric feature construction for IRL (SPEC §8).

The reward is a weighted sum of *composite* features, each a conjunction of possibly negated
*atomic* binary features (the world's binary features plus a constant-1 column):

    ψ_k(s) = ∧_{m : Z_mk = 1, T_m = 1} ( U_sm if A_mk = 1 else ¬U_sm )   (empty conjunction → 0),
    r(s)   = Σ_k w_k ψ_k(s).

Priors: ``T ∈ {0,1}^M`` selects which atomic features may be used (Bernoulli with a Beta(a, b)
rate, integrated out); ``Z ∈ {0,1}^{M×K}`` follows the two-parameter Indian buffet process (α, β),
so the number of composites ``K`` is unbounded; ``A`` (literal polarity) is Bernoulli(½); weights
``w_k ~ N(0, σ²)``. The likelihood is BIRL's: ``P(a|s) = softmax_a(η Q*_r(s, a))`` with ``Q*`` of the
optimal deterministic policy for ``r`` (exact policy iteration, :func:`deepirl.planning.policy_iteration`,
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

* :mod:`.config` — :class:`NPBFIRLConfig`, the settings.
* :mod:`.priors` — the selector, IBP and weight priors, and the atomic and composite features.
* :mod:`.chain` — the sampler: one sweep's moves over (T, Z, A, w), the initial sample.
* :mod:`.fit` — the BIRL likelihood, :func:`fit_npbfirl` (burn-in, estimate) and :class:`NPBFIRLResult`.

Each module's docstring gives its choices, and why.
"""

from .chain import Chain as Chain
from .chain import Sample as Sample
from .chain import initial_sample as initial_sample
from .config import ESTIMATES as ESTIMATES
from .config import NPBFIRLConfig as NPBFIRLConfig
from .fit import NPBFIRLResult as NPBFIRLResult
from .fit import fit_npbfirl as fit_npbfirl
from .priors import atomic_features as atomic_features
from .priors import composite_features as composite_features
from .priors import ibp_log_prior as ibp_log_prior
from .priors import selector_log_prior as selector_log_prior
from .priors import weight_log_prior as weight_log_prior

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
