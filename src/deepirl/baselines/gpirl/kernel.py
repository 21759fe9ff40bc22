"""GPIRL's reward model: a Gaussian process over features, ``r = K_ru K_uu⁻¹ u`` (SPEC §7.1–7.2).

The reward at every state is the deterministic training conditional of a Gaussian process whose
values ``u`` at a set of inducing feature vectors ``X_u`` are the optimisation variables:

    r = K_ru K_uu⁻¹ u,
    k(x_i, x_j) = β exp(−½ Σ_k λ_k (x_ik − x_jk)² − 1[i≠j] σ² Σ_k λ_k),   2σ² = 10⁻² (fixed),

with ``λ_k = exp θ_k`` and ``β = exp θ_β``. The "input noise" factor ``exp(−σ² Σλ)`` multiplies every
off-diagonal entry of ``K_uu`` and *every* entry of ``K_ru``: a state and an inducing point are always
treated as distinct, even when the state is an inducing point, so ``r`` does not interpolate ``u``
exactly (SPEC §7.1). :func:`reward_and_log_prior` gives ``r`` and the GP and hyperprior terms of the
log posterior that :mod:`.fit` maximises.

Choices, and why:

* **Kernels.** ``warp=False`` (default) is the plain ARD kernel, the toolkit's kernel for discrete
  features; ``warp=True`` is the warped kernel of SPEC §7.2 for continuous features: every coordinate
  goes through ``w_k(x) = sigmoid((x − m_k)/ℓ_k)`` before the distance, and the noise exponent becomes
  ``¼·noise·Σ_k λ_k (w^σ_k(x_ik) + w^σ_k(x_jk))`` with ``w^σ_k = ∂w_k/∂x + s_k`` (so ``w^σ = 1``
  gives back the plain ``½·noise·Σλ``). ``ℓ, m, s`` are learned through exp, start at 1, 2, 1, and
  carry the priors ``−½ℓ²``, ``−½s²`` and ``log m − ½m`` (Gamma, shape 2, rate ½).
* **Inverting K_uu.** A Cholesky factorisation of ``K_uu + jitter·β·I`` (``jitter`` = 1e-6, relative
  to the kernel's scale, so that a float32 factorisation survives nearly duplicate inducing rows; it is
  part of the objective, so values and gradients stay consistent). If the factor is not finite, the
  fallback is the eigendecomposition of the (symmetric) matrix — its SVD — with eigenvalues floored at
  ``n_u · eps · max eigenvalue``, giving a pseudo-inverse and a pseudo-log-determinant (SPEC §7.1
  "Cholesky with SVD fallback"). ``Inverse.fallback`` (and so ``GPIRLObjective.fallback``) reports
  which branch ran. The noise term keeps ``K_uu`` positive definite by itself (it is ``β e^{−σ²Σλ}``
  times a PSD RBF matrix plus ``β(1 − e^{−σ²Σλ}) I``), so the fallback fires only when ``Σλ``
  collapses towards 0.
* **Squared distances** use ``|a|²_λ + |b|²_λ − 2 aᵀΛb`` (one matrix product, no ``[S, n_u, D]``
  temporary — the "all states" variant on 32×32 would need 130 M entries), clamped at 0; the diagonal
  of ``K_uu`` is set exactly.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

__all__ = [
    "GPIRLParams",
    "Inverse",
    "ard_kernel",
    "cholesky_inverse",
    "eigen_inverse",
    "gpirl_kernel",
    "reward_and_log_prior",
    "safe_inverse",
]


class GPIRLParams(eqx.Module):
    """The optimisation variables: ``u [n_u]``, ``log_lambda [D]`` (λ = exp) and ``log_beta`` (β = exp).

    With the warped kernel also ``log_scale``, ``log_centre``, ``log_noise`` ``[D]`` (ℓ, m, s = exp);
    they are ``None`` for the plain ARD kernel.
    """

    u: jax.Array
    log_lambda: jax.Array
    log_beta: jax.Array
    log_scale: jax.Array | None = None
    log_centre: jax.Array | None = None
    log_noise: jax.Array | None = None

    @property
    def warped(self) -> bool:
        return self.log_centre is not None


# --- the kernel ----------------------------------------------------------------------------------


def _squared_distances(a: jax.Array, b: jax.Array, lam: jax.Array) -> jax.Array:
    """``Σ_k λ_k (a_ik − b_jk)²`` as ``[n_a, n_b]``, by one matrix product (clamped at 0 against rounding)."""
    aw = a * lam
    sq = jnp.sum(aw * a, axis=1)[:, None] + jnp.sum(b * b * lam, axis=1)[None, :] - 2.0 * aw @ b.T
    return jnp.maximum(sq, 0.0)


def ard_kernel(a: jax.Array, b: jax.Array, log_lambda: jax.Array, log_beta: jax.Array, noise: float, *, same: bool):
    """ARD kernel matrix ``[n_a, n_b]`` with the input-noise factor (SPEC §7.1, [GP11] eq. 5).

    ``same=True`` builds ``K_uu`` (``a is b``): exact diagonal ``β``, noise on off-diagonal entries only.
    ``same=False`` builds ``K_ru``: the noise factor ``exp(−½ noise Σλ)`` on every entry.
    """
    lam = jnp.exp(log_lambda)
    beta = jnp.exp(log_beta)
    penalty = 0.5 * noise * jnp.sum(lam)  # σ² Σλ with 2σ² = noise
    sq = _squared_distances(a, b, lam)
    if not same:
        return beta * jnp.exp(-0.5 * sq - penalty)
    diagonal = jnp.eye(a.shape[0], dtype=bool)
    return beta * jnp.exp(jnp.where(diagonal, 0.0, -0.5 * sq - penalty))


def _warp(x: jax.Array, params: GPIRLParams) -> tuple[jax.Array, jax.Array]:
    """Warped coordinates ``w(x)`` and ``w^σ(x) = ∂w/∂x + s`` (SPEC §7.2), both ``[n, D]``."""
    scale = jnp.exp(params.log_scale)
    w = jax.nn.sigmoid((x - jnp.exp(params.log_centre)) / scale)
    return w, w * (1.0 - w) / scale + jnp.exp(params.log_noise)


def gpirl_kernel(a: jax.Array, b: jax.Array, params: GPIRLParams, noise: float, *, same: bool) -> jax.Array:
    """The fit's kernel: :func:`ard_kernel`, or with ``params.warped`` the warped kernel of SPEC §7.2.

    Warped: ``β exp(−½ Σ_k λ_k (w_k(a_ik) − w_k(b_jk))² − 1[i≠j] ¼·noise·Σ_k λ_k (w^σ_ik + w^σ_jk))``.
    """
    if not params.warped:
        return ard_kernel(a, b, params.log_lambda, params.log_beta, noise, same=same)
    lam = jnp.exp(params.log_lambda)
    wa, noise_a = _warp(a, params)
    wb, noise_b = _warp(b, params)
    penalty = 0.25 * noise * ((noise_a @ lam)[:, None] + (noise_b @ lam)[None, :])
    exponent = -0.5 * _squared_distances(wa, wb, lam) - penalty
    if same:
        exponent = jnp.where(jnp.eye(a.shape[0], dtype=bool), 0.0, exponent)
    return jnp.exp(params.log_beta) * jnp.exp(exponent)


def _warp_log_prior(params: GPIRLParams) -> jax.Array:
    """``Σ_k −½ℓ_k² − ½s_k² + log m_k − ½m_k`` (Gaussian ℓ, s; Gamma(2, rate ½) m), SPEC §7.2; 0 unwarped."""
    if not params.warped:
        return jnp.asarray(0.0, params.u.dtype)
    scale, centre, noise = (jnp.exp(x) for x in (params.log_scale, params.log_centre, params.log_noise))
    return jnp.sum(-0.5 * scale**2 - 0.5 * noise**2 + params.log_centre - 0.5 * centre)


class Inverse(NamedTuple):
    """``K⁻¹``, ``log|K|`` and whether they came from the eigendecomposition fallback."""

    matrix: jax.Array  # K⁻¹ (or the pseudo-inverse)
    log_det: jax.Array
    fallback: jax.Array


def cholesky_inverse(k: jax.Array) -> Inverse:
    """Inverse and log-determinant from the Cholesky factor (NaN where ``k`` is not positive definite)."""
    chol = jnp.linalg.cholesky(k)
    inverse = jax.scipy.linalg.cho_solve((chol, True), jnp.eye(k.shape[0], dtype=k.dtype))
    return Inverse(inverse, 2.0 * jnp.sum(jnp.log(jnp.diag(chol))), jnp.asarray(False))


def eigen_inverse(k: jax.Array) -> Inverse:
    """Pseudo-inverse from the symmetric eigendecomposition (= SVD of a symmetric PSD matrix)."""
    values, vectors = jnp.linalg.eigh(0.5 * (k + k.T))
    floor = k.shape[0] * jnp.finfo(k.dtype).eps * jnp.max(jnp.abs(values))
    values = jnp.maximum(values, floor)
    return Inverse((vectors / values) @ vectors.T, jnp.sum(jnp.log(values)), jnp.asarray(True))


def safe_inverse(k: jax.Array) -> Inverse:
    """Cholesky inverse, or the eigendecomposition fallback when the factor is not finite.

    ``lax.cond`` differentiates only the branch taken, so a failed factor's NaNs never reach gradients.
    """
    chol_ok = jnp.all(jnp.isfinite(jnp.linalg.cholesky(k)))
    return jax.lax.cond(chol_ok, cholesky_inverse, eigen_inverse, k)


def _kernel_uu(inducing, params, noise, jitter):
    k = gpirl_kernel(inducing, inducing, params, noise, same=True)
    return k + jitter * jnp.exp(params.log_beta) * jnp.eye(k.shape[0], dtype=k.dtype)


def reward_and_log_prior(features, inducing, params, noise, jitter):
    """``r = K_ru K_uu⁻¹ u`` and the GP + hyperprior terms of the log posterior (SPEC §7.1)."""
    inverse = safe_inverse(_kernel_uu(inducing, params, noise, jitter))
    alpha = inverse.matrix @ params.u
    k_ru = gpirl_kernel(features, inducing, params, noise, same=False)
    n_u = params.u.shape[0]
    log_prior = (
        -0.5 * params.u @ alpha
        - 0.5 * inverse.log_det
        - 0.5 * n_u * math.log(2.0 * math.pi)
        - 0.5 * jnp.sum(inverse.matrix**2)  # tr(K⁻²) = Σ_ij (K⁻¹)²_ij, K⁻¹ symmetric
        - jnp.sum(jnp.log1p(jnp.exp(params.log_lambda)))  # −Σ log(λ_k + 1)
        + _warp_log_prior(params)
    )
    return k_ru @ alpha, log_prior, inverse.fallback
