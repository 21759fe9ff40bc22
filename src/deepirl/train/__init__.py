"""Algorithm 1 of the paper: train a reward network by maximum-entropy deep IRL.

Each iteration is one jitted step over all states (full batch): reward forward pass → soft value
iteration → visitation → ``∂L_D/∂r = μ_D − E[μ]`` → back-propagation through the network → optimiser
update, ascending ``L_D + L_θ`` with the weight-decay prior ``L_θ = −λ ½ Σ w²``. Soft value
iteration and the visitation are warm-started from the previous iteration's solution.

Iterations run in jitted chunks (``lax.scan``); between chunks the Python loop reports progress,
checks early stopping and writes checkpoints. Several random initialisations train side by side
under ``jax.vmap`` and the best (highest final objective) is kept.

One idea a module:

* :mod:`.configs` — :class:`ModelConfig`, :class:`OptimiserConfig` and :class:`TrainConfig` (the
  settings the paper's study tuned per benchmark feature kind are
  :func:`deepirl.paper.recommended.recommended_configs`);
* :mod:`.step` — the pure step (:func:`train_step`), its compiled chunks (:func:`run_steps`) and a
  run's first state and fixed data;
* :mod:`.loop` — :func:`fit`, :func:`fit_many` and :class:`FitResult`: the host loop, early stopping,
  divergence and non-convergence;
* :mod:`.run_checkpoints` — what identifies a run, and its checkpoint (:mod:`deepirl.checkpoints`) written and read back.

:class:`~deepirl.problem.Problem` (what a fit is given) lives in :mod:`deepirl.problem` and the
progress bar in :mod:`deepirl.progress`.
"""

from .configs import ModelConfig as ModelConfig
from .configs import OptimiserConfig as OptimiserConfig
from .configs import TrainConfig as TrainConfig
from .loop import FitResult as FitResult
from .loop import fit as fit
from .loop import fit_many as fit_many
from .step import StepData as StepData
from .step import StepRecord as StepRecord
from .step import StepSettings as StepSettings
from .step import TrainState as TrainState
from .step import run_steps as run_steps
from .step import step_data as step_data
from .step import step_settings as step_settings
from .step import train_step as train_step

__all__ = [
    "ModelConfig",
    "OptimiserConfig",
    "TrainConfig",
    "FitResult",
    "fit",
    "fit_many",
]
