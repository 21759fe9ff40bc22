"""Training a cost network on demonstrated paths: the paper's Algorithm 1 on the goal-conditioned model.

Each step takes a batch of maps and every path on them. The network's forward pass runs once per map
(``[B, H, W, C] -> [B, H, W]`` costs), the reward is ``r = -c``, and the paths of one map that share a
goal share one goal-conditioned solve: their log-likelihood depends on the paths only through two
count maps (:func:`deepirl.navigation.planner.goal_log_likelihood`), so a goal's paths are summed into
one pair of counts. The objective is the negative log-likelihood per move of the batch plus the
weight-decay prior ``lambda/2 |w|^2``; its gradient with respect to the reward is ``-(left + w)``
(``mu_D - E[mu]`` for ``gamma = 1``), back-propagated through the network by JAX.

Maps of different sizes are batched without a compilation per size: :mod:`deepirl.navigation.batches`
pads them into buckets and batches of fixed shapes, so the compiled step is reused for every batch of
a bucket shape and goal count.

Model selection uses the demonstrations only: whole maps are held out (``val_fraction``, or a
separate validation dataset) and training stops once their NLL per move has not improved for
``patience`` epochs; the parameters of the best epoch are returned. The best constant cost (one
number fitted on the training paths) is the yardstick every report stands beside.
"""

from __future__ import annotations

import functools
import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..errors import DivergedError, InputError, NotBetterThanConstantWarning, NotConvergedWarning
from ..mdp import float_dtype
from ..validation import check_int, check_real, set_frozen
from .checkpoints import fit_fingerprint, read_fit_checkpoint, write_fit_checkpoint
from .data import Dataset
from .moves import check_connectivity
from .batches import PreparedMap, count_goals, count_paths, goal_batch_arrays, goal_batches, prepare_maps
from .network import KINDS, CostNetwork, build_cost_network, channel_statistics, trainable, weight_decay
from .training_progress import TrainingProgress
from .planner import VALUE_STOPS, LikelihoodStatus, check_solution, goal_log_likelihood_and_status

#: Goals per step when ``NavigationConfig.batch`` is None.
GOALS_PER_STEP = 16
#: The default learning-rate warmup: this many epochs' steps, within [MIN_WARMUP_STEPS, MAX_WARMUP_STEPS].
WARMUP_EPOCHS = 2.0
MIN_WARMUP_STEPS = 10
MAX_WARMUP_STEPS = 200
#: How a batch's goal solves run (:attr:`NavigationConfig.goal_solves`).
GOAL_SOLVES = ("auto", "vmap", "map")

__all__ = [
    "NavigationConfig", "NavigationResult", "fit_navigation", "negative_log_likelihood", "best_constant_cost",
    "ConstantCost", "train_step", "initial_network",
]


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
      (:mod:`deepirl.navigation.planner`, "Stopping on the paths' cells"); fewer sweeps on large maps.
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
    weight_decay: float = 1e-4
    patience: int = 6
    bucket: int = 16
    tol: float = 1e-4
    max_iter: int = 5000
    visitation_tol: float = 1e-5
    initial_cost: float | None = None
    goal_solves: str = "auto"
    value_stop: str = "all"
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
        """The keyword settings of :func:`~deepirl.navigation.planner.goal_log_likelihood_and_status`."""
        return {"connectivity": self.connectivity, "discount": self.discount, "tol": self.tol,
                "max_iter": self.max_iter, "visitation_tol": self.visitation_tol, "value_stop": self.value_stop}


# --- the objective ----------------------------------------------------------------------------------------


def _skipped_goal(reward: jax.Array) -> tuple[jax.Array, LikelihoodStatus]:
    """What an inactive (padding) goal contributes: nothing, and a solve that needed no sweep."""
    return jnp.zeros((), reward.dtype), LikelihoodStatus(jnp.asarray(True), jnp.asarray(False), jnp.asarray(0, jnp.int32))


def _batch_log_likelihood(network: CostNetwork, arrays: dict[str, jax.Array], settings: dict[str, Any], mode: str):
    """Summed log-likelihood of a batch's goals and the solves' status: the network runs once per map
    slot, then one solve per goal, side by side under ``vmap`` or one after another under ``lax.map``
    (:attr:`NavigationConfig.goal_solves`), where an inactive padding goal costs no solve."""
    rewards = -network(arrays["features"], arrays["valid"])
    goals = (arrays["goal_map"], arrays["goal_cell"], arrays["left"], arrays["entered"], arrays["active"])

    def solve(m, g, left, entered, active):
        reward, valid = rewards[m], arrays["valid"][m]
        ll, status = goal_log_likelihood_and_status(reward, valid, g, left, entered, **settings)
        return jnp.where(active, ll, 0.0), status

    if mode == "vmap":
        ll, status = jax.vmap(solve)(*goals)
    else:
        def one(args):
            active = args[-1]
            return jax.lax.cond(active, lambda: solve(*args), lambda: _skipped_goal(rewards))

        ll, status = jax.lax.map(one, goals)
    return jnp.sum(ll), status


def _objective(params, static, arrays, settings, mode, decay):
    network = eqx.combine(params, static)
    ll, status = _batch_log_likelihood(network, arrays, settings, mode)
    nll = -ll / jnp.maximum(arrays["moves"], 1.0)
    return nll + decay * weight_decay(network), (nll, status)


@eqx.filter_jit
def train_step(params, static, opt_state, arrays, optimiser, settings, mode, decay):
    """One optimiser step on a batch of goals (:func:`goal_batch_arrays`): ``(params, opt_state, NLL
    per move, the solves' status)``. ``mode`` is :meth:`NavigationConfig.goal_solve_mode`, ``decay``
    the weight decay; one compiled program per bucket shape, goal count and map count."""
    (_, (nll, status)), grads = jax.value_and_grad(_objective, has_aux=True)(params, static, arrays, settings, mode, decay)
    updates, opt_state = optimiser.update(grads, opt_state, params)
    return eqx.apply_updates(params, updates), opt_state, nll, status


@eqx.filter_jit
def _evaluate_batch(network, arrays, settings, mode):
    return _batch_log_likelihood(network, arrays, settings, mode)


class SolveTally(NamedTuple):
    """How a pass's solves ended: ``solves`` run, ``capped`` at ``max_iter`` before their tolerance."""

    solves: int
    capped: int


def _tally(status: LikelihoodStatus, active: np.ndarray, where: str) -> SolveTally:
    check_solution(np.asarray(status.converged)[active], np.asarray(status.diverged)[active], where)
    return SolveTally(int(active.sum()), int((~np.asarray(status.converged)[active]).sum()))


def negative_log_likelihood(
    network: Any, prepared: Sequence[PreparedMap], config: NavigationConfig, *, batch: int | None = None,
    tally: bool = False,
) -> tuple[float, int, bool] | tuple[float, int, SolveTally]:
    """``(NLL per move, moves, converged)`` of the paths of ``prepared`` under ``network`` (a cost
    network or :class:`ConstantCost`); with ``tally=True`` the last is the :class:`SolveTally`.
    Solves that diverge raise :class:`~deepirl.DivergedError`."""
    settings = config.solver_settings()
    dtype = float_dtype()
    size = batch or config.goals_per_step(count_goals(prepared))
    total, moves, solves, capped = 0.0, 0, 0, 0
    for refs in goal_batches(prepared, size, None):
        arrays = goal_batch_arrays(prepared, refs, size, dtype)
        ll, status = _evaluate_batch(network, arrays, settings, config.goal_solve_mode())
        counted = _tally(status, arrays["active"], "a held-out solve")
        solves, capped = solves + counted.solves, capped + counted.capped
        total += float(ll)
        moves += int(arrays["moves"])
    nll = -total / max(moves, 1)
    return (nll, moves, SolveTally(solves, capped)) if tally else (nll, moves, capped == 0)


class ConstantCost(eqx.Module):
    """The same cost on every cell: the yardstick a learned cost map is compared with."""

    cost: jax.Array

    def __call__(self, features: Any, valid: Any = None) -> jax.Array:
        features = jnp.asarray(features)
        return jnp.full(features.shape[:-1], self.cost, features.dtype)


def _search_sample(prepared: Sequence[PreparedMap], max_paths: int, seed: int) -> list[PreparedMap]:
    """Whole maps, in an order drawn from ``seed``, until they hold ``max_paths`` paths (all if fewer)."""
    order = np.random.default_rng(seed).permutation(len(prepared))
    chosen, paths = [], 0
    for index in order:
        if paths >= max_paths:
            break
        chosen.append(prepared[index])
        paths += sum(goal.paths for goal in prepared[index].goals)
    return chosen


def best_constant_cost(prepared: Sequence[PreparedMap], config: NavigationConfig, *, low: float = 0.05,
                       high: float = 100.0, evaluations: int = 16, max_paths: int = 128,
                       on_evaluation: Callable[[int, int, float | None], None] | None = None) -> tuple[float, float]:
    """``(c, NLL per move)``: the constant cost of least NLL on ``prepared``'s paths, and its NLL on all
    of them. Golden-section search over ``log c`` in ``[low, high]`` (the NLL of a constant cost is
    smooth in ``c``; 16 evaluations locate it to about 2 % of ``c``), on whole maps holding at least
    ``max_paths`` paths (drawn by ``config.seed``) — one constant is well determined by a hundred
    paths, and the search then costs a fraction of an epoch on large datasets. ``on_evaluation(k, n,
    best cost so far)`` is called after each evaluation (the progress line)."""
    sample = _search_sample(prepared, max_paths, config.seed)
    total = evaluations + (0 if len(sample) == len(prepared) else 1)
    done = {"count": 0, "best": (math.inf, None)}

    def nll(log_cost: float, maps: Sequence[PreparedMap] = sample) -> float:
        cost = ConstantCost(jnp.asarray(math.exp(log_cost), float_dtype()))
        try:
            value = negative_log_likelihood(cost, maps, config)[0]
        except DivergedError:  # discount 1 and a cost below the moves' entropy: no finite likelihood
            value = math.inf
        done["count"] += 1
        if value < done["best"][0]:
            done["best"] = (value, math.exp(log_cost))
        if on_evaluation is not None:
            on_evaluation(done["count"], total, done["best"][1])
        return value

    ratio = (math.sqrt(5) - 1) / 2
    a, b = math.log(low), math.log(high)
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = nll(c), nll(d)
    for _ in range(evaluations - 2):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = nll(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = nll(d)
    best = c if fc <= fd else d
    return math.exp(best), (min(fc, fd) if len(sample) == len(prepared) else nll(best, prepared))


# --- the fit -----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NavigationResult:
    """What :func:`fit_navigation` returns: the network of the best held-out epoch and its record.

    ``returned_nll`` is the returned network's NLL per move on the held-out paths (on the training
    paths when there are none), ``constant_nll`` the best constant cost's on the same paths, and
    ``beats_constant`` whether the first is below the second: a fit that is not is flagged
    (:class:`~deepirl.NotBetterThanConstantWarning`), since a user would do better with no learning.
    """

    network: CostNetwork
    config: NavigationConfig
    history: list[dict[str, float]]  #: per epoch: train_nll, val_nll (per move), seconds, solves, capped
    best_epoch: int  #: 1-based; the returned network's epoch (0: no epoch beat the untrained network, returned)
    stopped_early: bool
    converged: bool  #: every value and adjoint solve met its tolerance
    constant_cost: float  #: the best constant cost on the training paths
    constant_train_nll: float
    constant_val_nll: float | None
    train_moves: int
    val_moves: int
    seconds: float
    goals_per_step: int = 0
    steps_per_epoch: int = 0
    warmup_steps: int = 0
    returned_nll: float = math.nan
    constant_nll: float = math.nan
    judged_on: str = "held-out"  #: which paths returned_nll and constant_nll are measured on
    beats_constant: bool = True
    problems: tuple[str, ...] = ()  #: what went wrong, each with what to change (also warned)


def initial_network(train: list[PreparedMap], config: NavigationConfig, num_channels: int, cost: float) -> CostNetwork:
    """The untrained network: standardised with the training maps' statistics, the constant ``cost`` on
    every cell — its output layer's weights zero and its bias ``softplus^-1(cost)``.

    Why zero output weights: a fit then starts exactly at the yardstick it is compared with (the best
    constant cost), and the held-out NLL of epoch 0 is the constant's; the hidden layers keep their
    random initialisation, so the output layer's gradient is not zero and they train from the first
    steps on. Random output weights instead start from a random cost map around the constant, which
    on one real scene was worse than the constant and never recovered within the early stopping.
    """
    mean, std = channel_statistics([item.features for item in train], [item.valid for item in train])
    network = build_cost_network(config.model, num_channels, hidden=config.hidden, mean=mean, std=std,
                                 key=jax.random.key(config.seed), dtype=float_dtype())
    bias = math.log(math.expm1(cost))  # the inverse of softplus
    network = eqx.tree_at(lambda net: net.weights[-1], network, jnp.zeros_like(network.weights[-1]))
    return eqx.tree_at(lambda net: net.biases[-1], network, jnp.full_like(network.biases[-1], bias))


def make_optimiser(config: NavigationConfig, warmup_steps: int) -> optax.GradientTransformation:
    """``config.optimiser`` at ``config.learning_rate``, reached linearly over the first ``warmup_steps``
    steps (step k of the warmup uses ``lr (k + 1) / warmup_steps``).

    Why a warmup: Adam's first steps move every weight by about the learning rate whatever the
    gradient's scale, and from the best constant cost (where the fit starts) that first move alone
    sent a one-map dataset's training NLL from 1.13 to 4.6 nats per move.
    """
    return _optimiser(config.optimiser, config.learning_rate, warmup_steps)


@functools.lru_cache(maxsize=64)
def _optimiser(name: str, rate: float, warmup_steps: int) -> optax.GradientTransformation:
    # One object per setting: the compiled step takes the optimiser as a static argument, so a new
    # object (new closures) for every fit would compile the step again for every fit.
    schedule = rate if warmup_steps <= 1 else (lambda step: rate * jnp.minimum(1.0, (step + 1) / warmup_steps))
    return getattr(optax, name)(schedule)


def _step_shape(arrays: dict[str, np.ndarray]) -> tuple[int, ...]:
    """What the compiled step depends on: map slots, goals and the bucket's sides."""
    return (*arrays["features"].shape[:3], arrays["left"].shape[0])


def _capped_problem(history: Sequence[dict[str, Any]], config: NavigationConfig) -> str | None:
    capped = sum(record.get("capped", 0) + record.get("val_capped", 0) for record in history)
    if not capped:
        return None
    solves = sum(record.get("solves", 0) + record.get("val_solves", 0) for record in history)
    epochs = [record["epoch"] for record in history if record.get("capped", 0) + record.get("val_capped", 0)]
    where = f"epoch {epochs[0]}" if len(epochs) == 1 else f"{len(epochs)} epochs ({epochs[0]} to {epochs[-1]})"
    return (f"{capped} of {solves} goal-conditioned solves in {where} stopped at max_iter = {config.max_iter} sweeps "
            f"before meeting their tolerance, so their likelihoods and gradients are inexact: raise --max-iter "
            f"(max_iter), or lower --discount (discount = {config.discount}: far cells converge at rate discount)")


def _worse_problem(returned: float, constant: float, judged_on: str, history: Sequence[dict[str, Any]],
                   constant_train: float, capped: bool, best_epoch: int) -> str:
    causes = []
    if best_epoch == 0:
        causes.append("no trained epoch beat the untrained network on them, so that network — the constant cost "
                      "itself — is returned")
    peak = max(record["train_nll"] for record in history)
    if peak > constant_train + max(0.25, 0.25 * constant_train):
        causes.append(f"the training NLL rose to {peak:.3f} against the constant's {constant_train:.3f}: lower --lr "
                      "(learning_rate) or lengthen --warmup")
    if capped:
        causes.append("solves stopped at max_iter (above)")
    if len(causes) == int(best_epoch == 0):
        causes.append("too few paths for this network, or features that do not explain the paths: try --model "
                      "linear or a larger --weight-decay, more epochs or --patience, or --select")
    return (f"the returned cost network is not better than the best constant cost on the {judged_on} paths "
            f"(NLL per move {returned:.4f} against {constant:.4f}); " + "; ".join(causes))


def fit_navigation(
    train: Dataset,
    validation: Dataset | None = None,
    config: NavigationConfig = NavigationConfig(),
    *,
    progress: bool | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
) -> NavigationResult:
    """Learn a cost network from ``train``'s paths; ``validation``'s (held-out maps or paths) drive early
    stopping and the choice of the returned epoch. Without ``validation`` the last epoch is returned.

    A step takes :meth:`NavigationConfig.goals_per_step` goals drawn across the training maps, and an
    epoch is one pass over every goal (so over every path). Reproducible from ``config.seed``. Solves
    that hit ``max_iter`` issue one :class:`~deepirl.NotConvergedWarning` naming how many and what to
    change; diverging solves raise :class:`~deepirl.DivergedError`; a returned network that is not
    better than the best constant cost issues :class:`~deepirl.NotBetterThanConstantWarning`.
    With ``checkpoint_dir`` the fit saves its state after every epoch and, started again on the same
    data and settings, resumes from there (:mod:`deepirl.navigation.checkpoints`); the result is the
    one an uninterrupted fit gives.
    """
    if not isinstance(config, NavigationConfig):
        raise InputError(f"config must be a NavigationConfig, got {type(config).__name__}")
    if train.connectivity != config.connectivity:
        raise InputError(f"the training paths were checked under {train.connectivity}-connectivity, "
                         f"the config asks for {config.connectivity}")
    started = time.perf_counter()
    train_maps = prepare_maps(train, config.bucket)
    if not train_maps:
        raise InputError("the training data has no paths")
    val_maps = prepare_maps(validation, config.bucket) if validation is not None else []
    if validation is not None and validation.num_channels != train.num_channels:
        raise InputError(f"validation maps have {validation.num_channels} channels, training maps {train.num_channels}")
    if validation is not None and not val_maps:
        raise InputError("the validation data has no paths")

    bar = TrainingProgress(config.epochs, progress)
    goals_per_step = config.goals_per_step(count_goals(train_maps))
    steps_per_epoch = len(goal_batches(train_maps, goals_per_step, None))
    warmup = config.warmup_steps(steps_per_epoch)
    optimiser = make_optimiser(config, warmup)
    directory = None if checkpoint_dir is None else Path(checkpoint_dir)
    fingerprint = fit_fingerprint(train, validation, config)
    restored = None
    if directory is not None:  # the state's shapes do not depend on the starting cost: any serves as the template
        untrained = initial_network(train_maps, config, train.num_channels, 1.0)
        template = eqx.partition(untrained, trainable(untrained))[0]
        restored = read_fit_checkpoint(directory, (template, optimiser.init(template), template), fingerprint)
    if restored is not None and "constant_cost" in restored[1]:  # a resumed fit does not search again
        constant, constant_train = restored[1]["constant_cost"], restored[1]["constant_train_nll"]
    else:
        constant, constant_train = best_constant_cost(train_maps, config, on_evaluation=bar.constant_search)
    initial = constant if config.initial_cost is None else config.initial_cost
    network = initial_network(train_maps, config, train.num_channels, initial)
    params, static = eqx.partition(network, trainable(network))
    opt_state = optimiser.init(params)
    settings = config.solver_settings()
    dtype = float_dtype()
    rng = np.random.default_rng(config.seed)

    history: list[dict[str, Any]] = []
    converged, stopped_early, first_epoch = True, False, 1
    if restored is not None:
        (params, opt_state, best_params), record = restored
        history, converged, stopped_early = record["history"], record["converged"], record["stopped_early"]
        best = (math.inf if record["best_score"] is None else record["best_score"], record["best_epoch"], best_params)
        initial_val = record.get("initial_val_nll")
        rng.bit_generator.state = record["rng"]
        first_epoch = len(history) + 1
    elif val_maps:  # epoch 0, the untrained network (the constant cost): what every epoch must beat to be returned
        bar.compiling(0, "the held-out evaluation")
        initial_val, _, initial_tally = negative_log_likelihood(eqx.combine(params, static), val_maps, config, tally=True)
        converged &= initial_tally.capped == 0
        best = (initial_val, 0, params)
    else:
        initial_val, best = None, (math.inf, 0, params)
    compiled: set[tuple[int, ...]] = set()
    for epoch in range(first_epoch, config.epochs + 1):
        if stopped_early:
            break
        epoch_started = time.perf_counter()
        batches = goal_batches(train_maps, goals_per_step, rng)
        total, moves, solves, capped = 0.0, 0, 0, 0
        for step, refs in enumerate(batches, start=1):
            arrays = goal_batch_arrays(train_maps, refs, goals_per_step, dtype)
            shape = _step_shape(arrays)
            if shape not in compiled:
                compiled.add(shape)
                bar.compiling(epoch, f"the training step for {shape[1]}x{shape[2]} maps ({shape[0]} maps, {shape[3]} goals)")
            params, opt_state, nll, status = train_step(params, static, opt_state, arrays, optimiser, settings,
                                                         config.goal_solve_mode(), config.weight_decay)
            counted = _tally(status, arrays["active"], f"epoch {epoch}'s value solve")
            solves, capped = solves + counted.solves, capped + counted.capped
            total += float(nll) * float(arrays["moves"])
            moves += int(arrays["moves"])
            bar.step(epoch, step, len(batches), total / max(moves, 1), history[-1].get("val_nll") if history else None,
                     epoch_started)
        converged &= capped == 0
        current = eqx.combine(params, static)
        record: dict[str, Any] = {"epoch": epoch, "train_nll": total / max(moves, 1), "solves": solves, "capped": capped}
        if val_maps:
            val_nll, _, val_tally = negative_log_likelihood(current, val_maps, config, tally=True)
            converged &= val_tally.capped == 0
            record.update(val_nll=val_nll, val_solves=val_tally.solves, val_capped=val_tally.capped)
        record["seconds"] = time.perf_counter() - epoch_started
        history.append(record)
        score = record.get("val_nll", record["train_nll"]) if val_maps else -epoch  # no held-out data: the last epoch
        if score < best[0]:
            best = (score, epoch, params)
        elif config.patience and val_maps and epoch - best[1] >= config.patience:
            stopped_early = True
        bar.epoch(epoch, record["train_nll"], record.get("val_nll"), record["seconds"], best[1])
        if directory is not None:
            write_fit_checkpoint(directory, (params, opt_state, best[2]), {
                "fingerprint": fingerprint, "history": history, "converged": converged, "stopped_early": stopped_early,
                "best_score": best[0], "best_epoch": best[1], "rng": rng.bit_generator.state,
                "constant_cost": constant, "constant_train_nll": constant_train, "initial_val_nll": initial_val,
            })

    returned = eqx.combine(best[2], static)
    constant_model = ConstantCost(jnp.asarray(constant, dtype))
    constant_val = negative_log_likelihood(constant_model, val_maps, config)[0] if val_maps else None
    if val_maps:
        judged_on, constant_nll = "held-out", constant_val
        returned_nll = history[best[1] - 1]["val_nll"] if best[1] else initial_val
    else:  # the running mean of an epoch mixes parameters; the returned network is measured once, exactly
        judged_on, constant_nll = "training", constant_train
        returned_nll = negative_log_likelihood(returned, train_maps, config)[0]
    beats = returned_nll < constant_nll
    problems = [p for p in (_capped_problem(history, config),) if p]
    if not beats:
        problems.append(_worse_problem(returned_nll, constant_nll, judged_on, history, constant_train, not converged, best[1]))
    stop = (f"stopped after epoch {len(history)}: no better held-out NLL for {config.patience} epochs; "
            if stopped_early else "")
    bar.close(f"{stop}returning epoch {best[1]}: {judged_on} NLL/move {returned_nll:.4f} "
              f"(best constant cost {constant:.3g}: {constant_nll:.4f})")
    if not converged:
        warnings.warn(problems[0], NotConvergedWarning, stacklevel=2)
    if not beats:
        warnings.warn(problems[-1], NotBetterThanConstantWarning, stacklevel=2)
    return NavigationResult(
        network=returned, config=config, history=history, best_epoch=best[1],
        stopped_early=stopped_early, converged=converged, constant_cost=constant,
        constant_train_nll=constant_train, constant_val_nll=constant_val,
        train_moves=sum(item.moves for item in train_maps), val_moves=sum(item.moves for item in val_maps),
        seconds=time.perf_counter() - started, goals_per_step=goals_per_step, steps_per_epoch=steps_per_epoch,
        warmup_steps=warmup, returned_nll=returned_nll, constant_nll=constant_nll, judged_on=judged_on,
        beats_constant=beats, problems=tuple(problems),
    )
