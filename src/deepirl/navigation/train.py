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

import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..errors import DivergedError, InputError, NotConvergedWarning
from ..mdp import float_dtype
from ..progress import StatusLine, duration, gauge, is_terminal
from ..validation import check_int, check_real, set_frozen
from .checkpoints import fit_fingerprint, read_fit_checkpoint, write_fit_checkpoint
from .data import Dataset
from .moves import check_connectivity
from .batches import PreparedMap, batch_arrays, batch_indices, prepare_maps
from .network import KINDS, CostNetwork, build_cost_network, channel_statistics, trainable, weight_decay
from .planner import VALUE_STOPS, check_solution, goal_log_likelihood_and_status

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
    * ``epochs``, ``batch`` (maps per step), ``optimiser`` (an optax name), ``learning_rate``,
      ``weight_decay`` (lambda of the prior ``lambda/2 |w|^2``, added to the NLL per move).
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
    batch: int = 8
    optimiser: str = "adam"
    learning_rate: float = 0.01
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
        for name, minimum in (("epochs", 1), ("batch", 1), ("patience", 0), ("bucket", 1), ("max_iter", 1), ("seed", 0)):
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


def _batch_log_likelihood(network: CostNetwork, arrays: dict[str, jax.Array], settings: dict[str, Any], mode: str):
    """Summed log-likelihood of a batch's paths and the solves' status (one solve per goal, side by
    side under ``vmap`` or one after another under ``lax.map``: :attr:`NavigationConfig.goal_solves`)."""
    reward = -network(arrays["features"], arrays["valid"])
    goals = (reward[arrays["goal_map"]], arrays["valid"][arrays["goal_map"]], arrays["goal_cell"],
             arrays["left"], arrays["entered"])

    def solve(r, v, g, left, entered):
        return goal_log_likelihood_and_status(r, v, g, left, entered, **settings)

    ll, status = jax.vmap(solve)(*goals) if mode == "vmap" else jax.lax.map(lambda args: solve(*args), goals)
    return jnp.sum(ll), status


def _objective(params, static, arrays, settings, mode, decay):
    network = eqx.combine(params, static)
    ll, status = _batch_log_likelihood(network, arrays, settings, mode)
    nll = -ll / jnp.maximum(arrays["moves"], 1.0)
    return nll + decay * weight_decay(network), (nll, status)


@eqx.filter_jit
def train_step(params, static, opt_state, arrays, optimiser, settings, mode, decay):
    """One optimiser step on a batch (:func:`batch_arrays`): ``(params, opt_state, NLL per move, the
    solves' status)``. ``mode`` is :meth:`NavigationConfig.goal_solve_mode`, ``decay`` the weight decay;
    one compiled program per bucket shape and goal count."""
    (_, (nll, status)), grads = jax.value_and_grad(_objective, has_aux=True)(params, static, arrays, settings, mode, decay)
    updates, opt_state = optimiser.update(grads, opt_state, params)
    return eqx.apply_updates(params, updates), opt_state, nll, status


@eqx.filter_jit
def _evaluate_batch(network, arrays, settings, mode):
    return _batch_log_likelihood(network, arrays, settings, mode)


def negative_log_likelihood(
    network: Any, prepared: Sequence[PreparedMap], config: NavigationConfig, *, batch: int | None = None,
) -> tuple[float, int, bool]:
    """``(NLL per move, moves, converged)`` of the paths of ``prepared`` under ``network`` (a cost
    network or :class:`ConstantCost`)."""
    settings = config.solver_settings()
    dtype = float_dtype()
    total, moves, converged = 0.0, 0, True
    for indices in batch_indices(prepared, batch or config.batch, None):
        arrays = batch_arrays(prepared, indices, batch or config.batch, dtype)
        ll, status = _evaluate_batch(network, arrays, settings, config.goal_solve_mode())
        converged &= check_solution(status.converged, status.diverged)
        total += float(ll)
        moves += int(arrays["moves"])
    return (-total / max(moves, 1), moves, converged)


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
                       high: float = 100.0, evaluations: int = 16, max_paths: int = 128) -> tuple[float, float]:
    """``(c, NLL per move)``: the constant cost of least NLL on ``prepared``'s paths, and its NLL on all
    of them. Golden-section search over ``log c`` in ``[low, high]`` (the NLL of a constant cost is
    smooth in ``c``; 16 evaluations locate it to about 2 % of ``c``), on whole maps holding at least
    ``max_paths`` paths (drawn by ``config.seed``) — one constant is well determined by a hundred
    paths, and the search then costs a fraction of an epoch on large datasets."""
    sample = _search_sample(prepared, max_paths, config.seed)

    def nll(log_cost: float, maps: Sequence[PreparedMap] = sample) -> float:
        cost = ConstantCost(jnp.asarray(math.exp(log_cost), float_dtype()))
        try:
            return negative_log_likelihood(cost, maps, config)[0]
        except DivergedError:  # discount 1 and a cost below the moves' entropy: no finite likelihood
            return math.inf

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
    """What :func:`fit_navigation` returns: the network of the best held-out epoch and its record."""

    network: CostNetwork
    config: NavigationConfig
    history: list[dict[str, float]]  #: per epoch: train_nll, val_nll (per move), seconds
    best_epoch: int  #: 1-based; the returned network's epoch
    stopped_early: bool
    converged: bool  #: every value and adjoint solve met its tolerance
    constant_cost: float  #: the best constant cost on the training paths
    constant_train_nll: float
    constant_val_nll: float | None
    train_moves: int
    val_moves: int
    seconds: float


class _EpochProgress:
    """The fit's bar: redrawn in place on a terminal; forced on (``enabled=True``) off a terminal, one
    flushed line per epoch; None shows it on a terminal only, as :class:`deepirl.progress.FitProgress`."""

    def __init__(self, total: int, enabled: bool | None):
        self.total, self.line, self.start = total, StatusLine(), time.perf_counter()
        self.enabled = is_terminal(self.line.stream) if enabled is None else enabled
        self.terminal = is_terminal(self.line.stream)

    def update(self, epoch: int, step: int, steps: int, train_nll: float, val_nll: float | None, *,
               final: bool = False) -> None:
        if not self.enabled:
            return
        seconds = time.perf_counter() - self.start
        held_out = "" if val_nll is None else f"  val NLL {val_nll:.4f}"
        text = (f"{gauge(epoch, self.total)} epoch {epoch}/{self.total} step {step}/{steps}  "
                f"train NLL {train_nll:.4f}{held_out}  {duration(seconds)}")
        if self.terminal:
            self.line.redraw(text)
        elif final:  # a log gets one line per epoch, with its held-out NLL
            self.line.print(text)

    def close(self) -> None:
        if self.enabled and self.terminal:
            self.line.end()


def initial_network(train: list[PreparedMap], config: NavigationConfig, num_channels: int, cost: float) -> CostNetwork:
    """The untrained network: standardised with the training maps' statistics, its output bias set so
    that the cost of a cell of average features is ``cost`` (softplus(b) = c)."""
    mean, std = channel_statistics([item.features for item in train], [item.valid for item in train])
    network = build_cost_network(config.model, num_channels, hidden=config.hidden, mean=mean, std=std,
                                 key=jax.random.key(config.seed), dtype=float_dtype())
    bias = math.log(math.expm1(cost))  # the inverse of softplus
    return eqx.tree_at(lambda net: net.biases[-1], network, jnp.full_like(network.biases[-1], bias))


def fit_navigation(
    train: Dataset,
    validation: Dataset | None = None,
    config: NavigationConfig = NavigationConfig(),
    *,
    progress: bool | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
) -> NavigationResult:
    """Learn a cost network from ``train``'s paths; ``validation``'s (whole maps held out) drive early
    stopping and the choice of the returned epoch. Without ``validation`` the last epoch is returned.

    Reproducible from ``config.seed``. Solves that hit ``max_iter`` issue one
    :class:`~deepirl.NotConvergedWarning`; diverging solves raise :class:`~deepirl.DivergedError`.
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

    constant, constant_train = best_constant_cost(train_maps, config)
    initial = constant if config.initial_cost is None else config.initial_cost
    network = initial_network(train_maps, config, train.num_channels, initial)
    params, static = eqx.partition(network, trainable(network))
    optimiser = getattr(optax, config.optimiser)(config.learning_rate)
    opt_state = optimiser.init(params)
    settings = config.solver_settings()
    dtype = float_dtype()
    rng = np.random.default_rng(config.seed)

    history: list[dict[str, float]] = []
    best = (math.inf, 0, params)
    converged, stopped_early, first_epoch = True, False, 1
    directory = None if checkpoint_dir is None else Path(checkpoint_dir)
    fingerprint = fit_fingerprint(train, validation, config)
    if directory is not None:
        restored = read_fit_checkpoint(directory, (params, opt_state, params), fingerprint)
        if restored is not None:
            (params, opt_state, best_params), record = restored
            history, converged, stopped_early = record["history"], record["converged"], record["stopped_early"]
            best = (math.inf if record["best_score"] is None else record["best_score"], record["best_epoch"], best_params)
            rng.bit_generator.state = record["rng"]
            first_epoch = len(history) + 1
    bar = _EpochProgress(config.epochs, progress)
    for epoch in range(first_epoch, config.epochs + 1):
        if stopped_early:
            break
        epoch_started = time.perf_counter()
        batches = batch_indices(train_maps, config.batch, rng)
        total, moves = 0.0, 0
        for step, indices in enumerate(batches, start=1):
            arrays = batch_arrays(train_maps, indices, config.batch, dtype)
            params, opt_state, nll, status = train_step(params, static, opt_state, arrays, optimiser, settings,
                                                         config.goal_solve_mode(), config.weight_decay)
            converged &= check_solution(status.converged, status.diverged, f"epoch {epoch}'s value solve")
            total += float(nll) * float(arrays["moves"])
            moves += int(arrays["moves"])
            bar.update(epoch, step, len(batches), total / max(moves, 1), history[-1]["val_nll"] if history and val_maps else None)
        current = eqx.combine(params, static)
        record = {"epoch": epoch, "train_nll": total / max(moves, 1)}
        if val_maps:
            val_nll, _, val_converged = negative_log_likelihood(current, val_maps, config)
            converged &= val_converged
            record["val_nll"] = val_nll
        record["seconds"] = time.perf_counter() - epoch_started
        history.append(record)
        bar.update(epoch, len(batches), len(batches), record["train_nll"], record.get("val_nll"), final=True)
        score = record.get("val_nll", record["train_nll"]) if val_maps else -epoch  # no held-out data: the last epoch
        if score < best[0]:
            best = (score, epoch, params)
        elif config.patience and val_maps and epoch - best[1] >= config.patience:
            stopped_early = True
        if directory is not None:
            write_fit_checkpoint(directory, (params, opt_state, best[2]), {
                "fingerprint": fingerprint, "history": history, "converged": converged, "stopped_early": stopped_early,
                "best_score": best[0], "best_epoch": best[1], "rng": rng.bit_generator.state,
            })
    bar.close()

    constant_val = (negative_log_likelihood(ConstantCost(jnp.asarray(constant, dtype)), val_maps, config)[0]
                    if val_maps else None)
    if not converged:
        warnings.warn(
            f"some goal-conditioned solves stopped at max_iter = {config.max_iter} sweeps before meeting their "
            "tolerance; raise --max-iter or lower --discount", NotConvergedWarning, stacklevel=2)
    return NavigationResult(
        network=eqx.combine(best[2], static), config=config, history=history, best_epoch=best[1],
        stopped_early=stopped_early, converged=converged, constant_cost=constant,
        constant_train_nll=constant_train, constant_val_nll=constant_val,
        train_moves=sum(item.moves for item in train_maps), val_moves=sum(item.moves for item in val_maps),
        seconds=time.perf_counter() - started,
    )
