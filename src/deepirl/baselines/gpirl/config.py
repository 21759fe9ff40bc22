"""The settings of GPIRL (SPEC §7): :class:`GPIRLConfig` and the inducing-point choices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...validation import check_bool, check_int, check_real, set_frozen
from ...errors import InputError

__all__ = ["INDUCING_CHOICES", "GPIRLConfig"]

#: Inducing-point choices: the demonstrated states topped up to ``num_inducing``, or every state.
INDUCING_CHOICES = ("examplesplus", "all")


@dataclass(frozen=True)
class GPIRLConfig:
    """Settings of :func:`fit_gpirl`; defaults are the toolkit's (SPEC §7).

    * ``inducing`` — ``"examplesplus"`` (demonstrated states topped up with random unvisited ones, the
      "GPIRL" curve of [GP11] Fig. 1) or ``"all"`` ("GPIRL (all states)"); SPEC §7.1.
    * ``num_inducing`` — the count ``"examplesplus"`` tops up to: 64 ([TK]; no cap above it).
    * ``noise`` — 2σ² of the kernel's input-noise term: 1e-2, fixed, not learned ([TK] ``gpirlkernel``).
    * ``initial_lambda`` / ``initial_beta`` — initial ARD weights λ_k and scale β: 1 and 5 ([TK]).
    * ``warp`` — the warped kernel of SPEC §7.2 (for continuous features): False ([TK] sets ``warp_x = 1``
      only in the ``*cont.m`` tests). ``initial_warp_scale`` / ``initial_warp_centre`` /
      ``initial_warp_noise`` — initial ℓ, m, s: 1, 2, 1 ([TK]).
    * ``initialisations`` — random starts ``u ~ Uniform(0, 1)``: 5 ([TK] ``gpirlrun``, SPEC §7.3).
    * ``restarts`` — restarts from the best start; ``None`` means the toolkit's: 1 without warping
      (deterministic), 4 with warping (warp centres re-drawn), SPEC §7.3.
    * ``initial_tolerance`` — ``Σ|∇J|`` tolerance of the starts and restarts: 10 (minFunc TolFun there).
    * ``tolerance`` — ``Σ|∇J|`` tolerance of the final run: 1e-5 (minFunc TolFun).
    * ``progress_tolerance`` — stop when a step's ``max|Δ|`` falls below it: 1e-9 (minFunc TolX).
    * ``max_iterations`` — L-BFGS iterations per run: 2000 ([TK] MaxIter).
    * ``memory_size`` — L-BFGS corrections: 100 (minFunc ``Corr`` default).
    * ``jitter`` — added to ``K_uu``'s diagonal, relative to β: 1e-6 (ours; see :mod:`.kernel`).
    * ``solver_tolerance`` — soft value iteration's tolerance, 1e-4 nats (SPEC §4.1); the visitation
      solves to a tenth of it relative to its mass (:func:`deepirl.maxent.visitation_tol_for`).
    * ``seed`` — seed of the top-up states and the initial ``u``: 0 (SPEC §2.6).
    """

    inducing: str = "examplesplus"
    num_inducing: int = 64
    noise: float = 1e-2
    initial_lambda: float = 1.0
    initial_beta: float = 5.0
    warp: bool = False
    initial_warp_scale: float = 1.0
    initial_warp_centre: float = 2.0
    initial_warp_noise: float = 1.0
    initialisations: int = 5
    restarts: int | None = None
    initial_tolerance: float = 10.0
    tolerance: float = 1e-5
    progress_tolerance: float = 1e-9
    max_iterations: int = 2000
    memory_size: int = 100
    jitter: float = 1e-6
    solver_tolerance: float = 1e-4
    seed: int = 0

    def __post_init__(self) -> None:
        if self.inducing not in INDUCING_CHOICES:
            raise InputError(f"inducing must be one of {', '.join(INDUCING_CHOICES)}, got {self.inducing!r}")
        set_frozen(self, "num_inducing", check_int("num_inducing", self.num_inducing, 1))
        positive = {"open_low": True}
        set_frozen(self, "warp", check_bool("warp", self.warp))
        for name in ("noise", "initial_lambda", "initial_beta", "initial_tolerance", "tolerance", "solver_tolerance",
                     "initial_warp_scale", "initial_warp_centre", "initial_warp_noise"):
            set_frozen(self, name, check_real(name, getattr(self, name), 0.0, np.inf, **positive))
        for name in ("progress_tolerance", "jitter"):
            set_frozen(self, name, check_real(name, getattr(self, name), 0.0, np.inf))
        set_frozen(self, "initialisations", check_int("initialisations", self.initialisations, 1))
        if self.restarts is not None:
            set_frozen(self, "restarts", check_int("restarts", self.restarts, 0))
        set_frozen(self, "max_iterations", check_int("max_iterations", self.max_iterations, 1))
        set_frozen(self, "memory_size", check_int("memory_size", self.memory_size, 1))
        set_frozen(self, "seed", check_int("seed", self.seed, 0))

    @property
    def num_restarts(self) -> int:
        """``restarts``, or the toolkit's count: 4 with warping, 1 without (SPEC §7.3)."""
        if self.restarts is not None:
            return self.restarts
        return 4 if self.warp else 1
