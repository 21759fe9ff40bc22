"""GPIRL (Levine, Popović, Koltun 2011) as the IRL toolkit implements it (SPEC §7, [TK] ``GPIRL/``).

The reward at every state is the deterministic training conditional of a Gaussian process whose
values ``u`` at a set of inducing feature vectors ``X_u`` are the optimisation variables:

    r = K_ru K_uu⁻¹ u,
    k(x_i, x_j) = β exp(−½ Σ_k λ_k (x_ik − x_jk)² − 1[i≠j] σ² Σ_k λ_k),   2σ² = 10⁻² (fixed).

The "input noise" factor ``exp(−σ² Σλ)`` multiplies every off-diagonal entry of ``K_uu`` and *every*
entry of ``K_ru``: a state and an inducing point are always treated as distinct, even when the state is
an inducing point, so ``r`` does not interpolate ``u`` exactly (SPEC §7.1). The objective maximised
over ``(u, θ)``, with ``λ_k = exp θ_k`` and ``β = exp θ_β``, is

    log P(D|r) − ½ uᵀK_uu⁻¹u − ½ log|K_uu| − (n_u/2) log 2π − ½ tr(K_uu⁻²) − Σ_k log(λ_k + 1),

and :func:`fit_gpirl` minimises its negative ``J`` by L-BFGS with the toolkit's restarts.

* :mod:`.kernel` — the reward model: the ARD and warped kernels, the inversion of ``K_uu`` (Cholesky
  with an eigendecomposition fallback), ``r`` and the GP and hyperprior terms; its choices.
* :mod:`.config` — the settings (:class:`GPIRLConfig`).
* :mod:`.fit` — the objective and its gradient, the inducing points, the runs and
  restarts, the fitted result; its choices. The L-BFGS loop is :mod:`deepirl.baselines.lbfgs`.
"""

from .config import INDUCING_CHOICES as INDUCING_CHOICES
from .config import GPIRLConfig as GPIRLConfig
from .fit import GPIRLObjective as GPIRLObjective
from .fit import GPIRLResult as GPIRLResult
from .fit import fit_gpirl as fit_gpirl
from .fit import fit_keys as fit_keys
from .fit import gpirl_objective as gpirl_objective
from .fit import inducing_states as inducing_states
from .fit import initial_params as initial_params
from .fit import restart_params as restart_params
from .kernel import GPIRLParams as GPIRLParams
from .kernel import ard_kernel as ard_kernel
from .kernel import cholesky_inverse as cholesky_inverse
from .kernel import eigen_inverse as eigen_inverse
from .kernel import gpirl_kernel as gpirl_kernel
from .kernel import safe_inverse as safe_inverse

__all__ = [
    "INDUCING_CHOICES",
    "GPIRLConfig",
    "GPIRLObjective",
    "GPIRLParams",
    "GPIRLResult",
    "ard_kernel",
    "fit_gpirl",
    "gpirl_kernel",
    "gpirl_objective",
    "inducing_states",
]
