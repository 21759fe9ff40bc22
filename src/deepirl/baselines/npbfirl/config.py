"""The settings of NPB-FIRL (SPEC §8.2): :class:`NPBFIRLConfig` and the estimates it can return."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...validation import check_bool, check_int, check_real, set_frozen
from ...errors import InputError

__all__ = ["ESTIMATES", "NPBFIRLConfig"]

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
