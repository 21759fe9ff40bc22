"""The settings of :func:`deepirl.navigation.fit.fit_navigation` (the ``deepirl train --data`` options)
and the defaults that depend on the data's size (goals per step, the learning-rate warmup)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import optax

from ..errors import InputError
from ..validation import check_int, check_real, set_frozen
from ..planning.goal.grid_moves import check_connectivity
from .network import KINDS
from ..planning.goal.grid_values import resolve_solver
from .path_likelihood import VALUE_STOPS
from ..planning.goal.grid_sweeps import SOLVERS

__all__ = ["NavigationConfig", "GOALS_PER_STEP", "WARMUP_EPOCHS", "MIN_WARMUP_STEPS", "MAX_WARMUP_STEPS", "GOAL_SOLVES",
           "SOLVE_STARTS", "starts_from_wandering"]

#: Goals per step when ``NavigationConfig.batch`` is None.
GOALS_PER_STEP = 16
#: The default learning-rate warmup: this many epochs' steps, within [MIN_WARMUP_STEPS, MAX_WARMUP_STEPS].
WARMUP_EPOCHS = 2.0
MIN_WARMUP_STEPS = 10
MAX_WARMUP_STEPS = 200
#: How a batch's goal solves run (:attr:`NavigationConfig.goal_solves`).
GOAL_SOLVES = ("auto", "vmap", "map")
#: How a goal's value solve starts (:attr:`NavigationConfig.solve_start`).
SOLVE_STARTS = ("auto", "wander", "cold")

def starts_from_wandering(settings: dict[str, Any], side: int) -> bool:
    """:attr:`NavigationConfig.solve_start` of the solver ``settings`` resolved for maps of longer side
    ``side`` (the ``auto`` rule: wander beyond the discount's horizon)."""
    start, discount = settings["solve_start"], settings["discount"]
    if start == "cold" or discount >= 1.0:
        return False
    return start == "wander" or side > 1.0 / (1.0 - discount) + 1e-6  # (1 - 0.99 is not 0.01 in floats)


@dataclass(frozen=True)
class NavigationConfig:
    """Settings of :func:`fit_navigation` (the ``deepirl train --data`` options).

    * ``model`` — ``conv`` (fully convolutional, 3x3 layers, any map size), ``mlp`` (per cell) or
      ``linear``; ``hidden`` its hidden widths.
    * ``connectivity`` — 8 or 4 neighbouring cells per move; ``discount`` — gamma of the soft values
      (1 is allowed: divergence is then an error, :class:`~deepirl.DivergedError`).
    * ``epochs`` (passes over the training paths), ``batch`` (goals per step, drawn across maps; the
      paths that share a goal share one solve; None: :data:`GOALS_PER_STEP`, or every goal when there
      are fewer), ``optimiser`` (an optax name), ``learning_rate``, ``warmup`` (steps over which the
      learning rate rises linearly to ``learning_rate``; None: :data:`WARMUP_EPOCHS` epochs' steps, at
      least :data:`MIN_WARMUP_STEPS` and at most :data:`MAX_WARMUP_STEPS`), ``weight_decay`` (lambda
      of the prior ``lambda/2 |w|^2``, added to the NLL per move).
    * ``patience`` — epochs without a better held-out NLL before training stops (0: never stop early).
    * ``bucket`` — map sides are padded up to a multiple of it (fewer compilations; more padding).
    * ``tol``, ``max_iter`` — the soft value iteration's stopping rule (nats) and sweep cap;
      ``visitation_tol`` — the adjoint propagation's (relative mass).
    * ``initial_cost`` — the cost the untrained network predicts for a cell of average features (its
      output bias); None: the best constant cost of the training paths, so training starts from the
      yardstick it is compared with. (Costs below the moves' entropy ``log K`` would make soft values
      positive: walkers wander instead of heading for the goal and every solve takes ~1/(1 - gamma)
      sweeps.)
    * ``goal_solves`` — how a batch's goal solves run: ``vmap`` (side by side: every solve runs until
      the slowest of the batch has converged; what keeps an accelerator busy), ``map`` (one after
      another inside the compiled step, each to its own convergence: 1.5x faster on the CPU, where
      side by side buys nothing) or ``auto`` (``map`` on the CPU, ``vmap`` elsewhere). The results
      are the same.
    * ``value_stop`` — ``all`` (default): a value solve stops when every cell has converged;
      ``paths`` (opt-in, experimental): when the cells the paths visit and their neighbours have
      (:mod:`deepirl.navigation.path_likelihood`, "Stopping on the paths' cells"); fewer sweeps on large maps.
    * ``solver`` — the sweeps of the value solves and their adjoints (:mod:`deepirl.planning.goal.grid_sweeps`):
      ``fast-sweeping`` (Gauss–Seidel in alternating directions: a value crosses the map in one
      sweep along straight stretches), ``jacobi`` (one cell per sweep) or ``auto`` (fast sweeping
      on the CPU, Jacobi elsewhere). The same fixed points, to the tolerances.
    * ``solve_start`` — ``wander``: with ``discount < 1`` each step solves every map's goal-free
      ("wandering") values once and starts its goals' solves from them — cells beyond the discount's
      horizon from a goal are then right from the start, where a cold solve reaches them only at the
      discount's rate (:func:`deepirl.planning.goal.grid_values.wander_values`); ``cold``: every solve from
      ``-inf``; ``auto`` (default): ``wander`` on maps whose longer side exceeds the horizon
      ``1 / (1 - discount)`` cells, where it pays for the extra solve per map, ``cold`` on smaller
      ones. The same values, to the tolerance; with ``discount = 1`` solves start cold.
    * ``seed`` — the network's initialisation and the order of the batches.
    """

    model: str = "conv"
    hidden: tuple[int, ...] = (32, 32)
    connectivity: int = 8
    discount: float = 0.99
    epochs: int = 40
    batch: int | None = None
    optimiser: str = "adam"
    learning_rate: float = 0.01
    warmup: int | None = None
    weight_decay: float = 3e-3
    patience: int = 6
    bucket: int = 16
    tol: float = 1e-4
    max_iter: int = 5000
    visitation_tol: float = 1e-5
    initial_cost: float | None = None
    goal_solves: str = "auto"
    value_stop: str = "all"
    solver: str = "auto"
    solve_start: str = "auto"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.model not in KINDS:
            raise InputError(f"model must be one of {', '.join(KINDS)}, got {self.model!r}")
        set_frozen(self, "hidden", tuple(check_int("hidden width", width, 1) for width in self.hidden))
        set_frozen(self, "connectivity", check_connectivity(self.connectivity))
        set_frozen(self, "discount", check_real("discount", self.discount, 0.0, 1.0, open_low=True))
        for name in ("batch", "warmup"):
            if getattr(self, name) is not None:
                set_frozen(self, name, check_int(name, getattr(self, name), 1 if name == "batch" else 0))
        for name, minimum in (("epochs", 1), ("patience", 0), ("bucket", 1), ("max_iter", 1), ("seed", 0)):
            set_frozen(self, name, check_int(name, getattr(self, name), minimum))
        set_frozen(self, "learning_rate", check_real("learning_rate", self.learning_rate, 0.0, math.inf, open_low=True))
        set_frozen(self, "weight_decay", check_real("weight_decay", self.weight_decay, 0.0, math.inf))
        for name in ("tol", "visitation_tol"):
            set_frozen(self, name, check_real(name, getattr(self, name), 0.0, 1.0, open_low=True))
        if self.initial_cost is not None:
            set_frozen(self, "initial_cost", check_real("initial_cost", self.initial_cost, 0.0, math.inf, open_low=True))
        if self.value_stop not in VALUE_STOPS:
            raise InputError(f"value_stop must be one of {', '.join(VALUE_STOPS)}, got {self.value_stop!r}")
        if self.solver not in SOLVERS:
            raise InputError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if self.solve_start not in SOLVE_STARTS:
            raise InputError(f"solve_start must be one of {', '.join(SOLVE_STARTS)}, got {self.solve_start!r}")
        if self.goal_solves not in GOAL_SOLVES:
            raise InputError(f"goal_solves must be one of {', '.join(GOAL_SOLVES)}, got {self.goal_solves!r}")
        if not callable(getattr(optax, self.optimiser, None)):
            raise InputError(f"optimiser must name an optax optimiser (adam, adagrad, sgd, ...), got {self.optimiser!r}")

    def goals_per_step(self, goals: int) -> int:
        """The goals of one step for a pass over ``goals`` goals: ``batch``, or the default."""
        return self.batch if self.batch is not None else max(1, min(GOALS_PER_STEP, goals))

    def warmup_steps(self, steps_per_epoch: int) -> int:
        """The learning-rate warmup in steps: ``warmup``, or the default for this many steps an epoch."""
        if self.warmup is not None:
            return self.warmup
        return int(min(MAX_WARMUP_STEPS, max(MIN_WARMUP_STEPS, round(WARMUP_EPOCHS * steps_per_epoch))))

    def goal_solve_mode(self) -> str:
        """``vmap`` or ``map``: :attr:`goal_solves` with ``auto`` resolved for the default backend."""
        if self.goal_solves != "auto":
            return self.goal_solves
        return "map" if jax.default_backend() == "cpu" else "vmap"

    def solver_settings(self) -> dict[str, Any]:
        """The keyword settings of :func:`~deepirl.navigation.path_likelihood.goal_log_likelihood_and_status`."""
        return {"connectivity": self.connectivity, "discount": self.discount, "tol": self.tol,
                "max_iter": self.max_iter, "visitation_tol": self.visitation_tol, "value_stop": self.value_stop,
                "solver": resolve_solver(self.solver),
                "solve_start": self.solve_start if self.discount < 1.0 else "cold"}

    def starts_from_wandering(self, side: int) -> bool:
        """Whether the goal solves on maps of longer side ``side`` start from the wandering values
        (:attr:`solve_start`, ``auto`` resolved)."""
        return starts_from_wandering(self.solver_settings(), side)
