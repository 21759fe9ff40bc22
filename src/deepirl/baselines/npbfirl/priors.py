"""NPB-FIRL's priors and features: the selector, IBP and weight log priors; atomic and composite features (SPEC §8.1).

Choices, and why:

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
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np

from ...errors import InputError
from ...mdp import is_concrete
from ..features import design_matrix

__all__ = [
    "atomic_features",
    "composite_features",
    "ibp_log_prior",
    "selector_log_prior",
    "weight_log_prior",
]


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
    if is_concrete(features):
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
