"""Training a cost network on demonstrated paths: the paper's Algorithm 1 on the goal-conditioned model.

A step takes a batch of goals drawn across the training maps (:mod:`deepirl.navigation.batches`) and
minimises their NLL per move plus weight decay (:mod:`deepirl.navigation.likelihood`); an epoch is one
pass over every goal, so over every training path, and the round of the host loop both trainers
share (:mod:`deepirl.host_loop`: its checkpoint cadence, its early-stopping rule). Maps of different
sizes are padded into buckets, so the compiled step is reused for every batch of a bucket shape.

Model selection uses the demonstrations only: held-out maps or paths (``Dataset.hold_out``, or a
separate validation dataset) drive early stopping after ``patience`` epochs without a better NLL per
move, and the parameters of the best epoch are returned. The fit starts at the best constant cost
(epoch 0) and is returned only where it beats it; a result that does not is flagged.
"""

from __future__ import annotations

import functools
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

from ..errors import InputError, NotBetterThanConstantWarning, NotConvergedWarning
from ..host_loop import run_rounds, stalled
from ..mdp import float_dtype
from .batches import PreparedMap, count_goals, goal_batch_arrays, goal_batches, prepare_maps
from .fit_checkpoints import fit_fingerprint, read_fit_checkpoint, write_fit_checkpoint
from .config import NavigationConfig
from .data import Dataset
from .devices import goal_mesh, mesh_size, place_step, replicate, step_goals, unreplicate
from .likelihood import ConstantCost, best_constant_cost, negative_log_likelihood, tally_solves, train_step
from .network import CostNetwork, build_cost_network, trainable
from .network_inputs import channel_statistics
from .training_progress import TrainingProgress

__all__ = ["NavigationResult", "fit_navigation", "initial_network", "make_optimiser"]


@dataclass(frozen=True)
class NavigationResult:
    """What :func:`fit_navigation` returns: the network of the best held-out epoch and its record.

    ``returned_nll`` is the returned network's NLL per move on the held-out paths (on the training
    paths when there are none), ``constant_nll`` the best constant cost's on the same paths, and
    ``beats_constant`` whether the first is below the second: a fit that is not is flagged
    (:class:`~deepirl.NotBetterThanConstantWarning`), since a user would do better with no learning.

    Attributes:
        network: the returned :class:`CostNetwork` (costs ``[H, W]`` >= 0 of features ``[H, W, C]``).
        config: the :class:`NavigationConfig` the fit ran with.
        stopped_early: whether ``patience`` epochs without a better held-out NLL ended the fit.
        constant_train_nll, constant_val_nll: the best constant cost's NLL per move on the training
            and the held-out paths (None without held-out paths).
        train_moves, val_moves: the moves of the training and the held-out paths (0 without them).
        seconds: the fit's wall-clock time.
        goals_per_step, steps_per_epoch, warmup_steps: the batch size, steps an epoch and warmup the
            fit used, defaults resolved.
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
    network = eqx.tree_at(lambda net: net.weights[-1], network, jnp.zeros_like(network.weights[-1]))
    return with_starting_cost(network, cost)


def with_starting_cost(network: CostNetwork, cost: float) -> CostNetwork:
    """``network`` with its output bias set so that it predicts ``cost`` where its output weights are zero."""
    bias = math.log(math.expm1(cost))  # the inverse of softplus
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
    """What to say when solves stopped at ``max_iter``; ``history`` may start with epoch 0's record."""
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
    peak = max(record["train_nll"] for record in history)
    if peak > constant_train + max(0.25, 0.25 * constant_train):
        causes.append(f"the training NLL rose to {peak:.3f} against the constant's {constant_train:.3f}: lower --lr "
                      "(learning_rate) or lengthen --warmup")
    if capped:
        causes.append("solves stopped at max_iter (above)")
    if not causes:
        causes.append("too few paths for this network, or features that do not explain the paths: try --model "
                      "linear or a larger --weight-decay, more epochs or --patience, or --select")
    if best_epoch == 0:
        causes.insert(0, "no trained epoch beat the untrained network on them, so that network — the constant cost "
                         "itself — is returned")
    return (f"the returned cost network is not better than the best constant cost on the {judged_on} paths "
            f"(NLL per move {returned:.4f} against {constant:.4f}); " + "; ".join(causes))


def fit_navigation(
    train: Dataset,
    validation: Dataset | None = None,
    config: NavigationConfig = NavigationConfig(),
    *,
    progress: bool | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
    devices: int | str | None = None,
) -> NavigationResult:
    """Learn a cost network from ``train``'s paths; ``validation``'s (held-out maps or paths) drive early
    stopping and the choice of the returned epoch. Without ``validation`` the last epoch is returned.

    A step takes :meth:`NavigationConfig.goals_per_step` goals drawn across the training maps, and an
    epoch is one pass over every goal (so over every path). Reproducible from ``config.seed``. Solves
    that hit ``max_iter`` issue one :class:`~deepirl.NotConvergedWarning` naming how many and what to
    change; diverging solves raise :class:`~deepirl.DivergedError`; a returned network that is not
    better than the best constant cost issues :class:`~deepirl.NotBetterThanConstantWarning`.
    With ``checkpoint_dir`` the fit saves its state after every epoch and, started again on the same
    data and settings, resumes from there (:mod:`deepirl.navigation.fit_checkpoints`); the result is the
    one an uninterrupted fit gives.

    ``devices``: how many local JAX devices a step's goals are split over (None or 1: one, the
    single-device program; 0 or ``"all"``: every local device; more than there are is an
    :class:`~deepirl.InputError`). Hardware, not model: the trained network is the same up to the
    order of floating-point sums (:mod:`deepirl.navigation.devices`), so it is no config field.

    Args:
        train: the training :class:`Dataset`; its ``connectivity`` must be ``config.connectivity``.
        validation: the held-out :class:`Dataset` (same channels, with paths), or None.
        config: the settings.
        progress: True shows progress on stderr, False hides it, None shows it on a terminal only.
        checkpoint_dir: the directory to save and resume the fit's state in, or None (no checkpoints).
        devices: as above.

    Returns:
        The :class:`NavigationResult`.
    """
    if not isinstance(config, NavigationConfig):
        raise InputError(f"config must be a NavigationConfig, got {type(config).__name__}")
    if train.connectivity != config.connectivity:
        raise InputError(f"the training paths were checked under {train.connectivity}-connectivity, "
                         f"the config asks for {config.connectivity}")
    started = time.perf_counter()
    mesh = goal_mesh(devices)  # checked before any work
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
    untrained = initial_network(train_maps, config, train.num_channels, 1.0)  # its starting cost is set below
    restored = None
    if directory is not None:  # the state's shapes do not depend on the starting cost: it serves as the template
        template = eqx.partition(untrained, trainable(untrained))[0]
        restored = read_fit_checkpoint(directory, (template, optimiser.init(template), template), fingerprint)
    if restored is not None and "constant_cost" in restored[1]:  # a resumed fit does not search again
        constant, constant_train = restored[1]["constant_cost"], restored[1]["constant_train_nll"]
    else:
        constant, constant_train = best_constant_cost(train_maps, config, on_evaluation=bar.constant_search, mesh=mesh)
    initial = constant if config.initial_cost is None else config.initial_cost
    network = with_starting_cost(untrained, initial)
    params, static = eqx.partition(network, trainable(network))
    opt_state = optimiser.init(params)
    params, opt_state = replicate((params, opt_state), mesh)
    dtype = float_dtype()
    save_to = None if directory is None else (directory, fingerprint, constant, constant_train)
    epochs = _Epochs(config, train_maps, val_maps, static, optimiser, goals_per_step, mesh, bar, save_to)
    if restored is not None:
        (params, opt_state, best_params), record = restored
        epochs.restore(*replicate((params, opt_state, best_params), mesh), record)
    elif val_maps:  # epoch 0, the untrained network (the constant cost): what every epoch must beat to be returned
        bar.compiling(0, "the held-out evaluation")
        initial_val, _, initial_tally = negative_log_likelihood(eqx.combine(params, static), val_maps, config, tally=True,
                                                                mesh=mesh)
        epochs.start(params, opt_state, initial_val, initial_tally)
    else:
        epochs.start(params, opt_state, None, (0, 0))
    run_rounds(epochs, save_every=None if directory is None else 1)
    history, best, converged, stopped_early = epochs.history, epochs.best, epochs.converged, epochs.stopped_early
    initial_val, initial_tally = epochs.initial_val, epochs.initial_tally

    returned = eqx.combine(unreplicate(best[2], mesh), static)
    constant_model = ConstantCost(jnp.asarray(constant, dtype))
    if val_maps and config.initial_cost is None and initial_val is not None:
        constant_val = initial_val  # epoch 0 is the constant cost (zero output weights): no second pass
    else:
        constant_val = negative_log_likelihood(constant_model, val_maps, config, mesh=mesh)[0] if val_maps else None
    if val_maps:
        judged_on, constant_nll = "held-out", constant_val
        returned_nll = history[best[1] - 1]["val_nll"] if best[1] else initial_val
    else:  # the running mean of an epoch mixes parameters; the returned network is measured once, exactly
        judged_on, constant_nll = "training", constant_train
        returned_nll = negative_log_likelihood(returned, train_maps, config, mesh=mesh)[0]
    beats = returned_nll < constant_nll
    epoch_zero = {"epoch": 0, "val_solves": initial_tally[0], "val_capped": initial_tally[1]}
    problems = [p for p in (_capped_problem([epoch_zero, *history], config),) if p]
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


class _Epochs:
    """The own-data fit's rounds (:class:`~deepirl.host_loop.Rounds`): an epoch of steps over every goal
    of the training maps, then the held-out NLL, the best epoch so far and the early-stopping rule.

    :meth:`start` (a new fit: epoch 0's held-out NLL and tally, or None and zeros without held-out
    maps) or :meth:`restore` (a checkpoint's state and record) sets where the epochs begin.
    ``save_to``: ``(directory, fingerprint, constant cost, its training NLL)`` of the checkpoint, or None.
    """

    def __init__(self, config: NavigationConfig, train_maps: list[PreparedMap], val_maps: list[PreparedMap],
                 static: Any, optimiser: optax.GradientTransformation, goals_per_step: int, mesh: Any,
                 bar: TrainingProgress, save_to: tuple[Path, str, float, float] | None):
        self.config, self.train_maps, self.val_maps, self.static = config, train_maps, val_maps, static
        self.optimiser, self.goals_per_step, self.mesh, self.bar, self.save_to = optimiser, goals_per_step, mesh, bar, save_to
        self.settings, self.dtype = config.solver_settings(), float_dtype()
        self.rng = np.random.default_rng(config.seed)
        self.history: list[dict[str, Any]] = []
        self.converged, self.stopped_early, self.next_epoch = True, False, 1
        self.compiled: set[tuple[int, ...]] = set()

    def start(self, params: Any, opt_state: Any, initial_val: float | None, initial_tally: Sequence[int]) -> None:
        self.params, self.opt_state = params, opt_state
        self.initial_val, self.initial_tally = initial_val, initial_tally
        if initial_val is None:
            self.best = (math.inf, 0, params)
        else:
            self.converged &= initial_tally[1] == 0
            self.best = (initial_val, 0, params)
        # epoch 0's held-out NLL leads the scores the early stopping compares (lower is better)
        self.scores = [] if initial_val is None else [-initial_val]

    def restore(self, params: Any, opt_state: Any, best_params: Any, record: dict[str, Any]) -> None:
        self.params, self.opt_state = params, opt_state
        self.history, self.converged, self.stopped_early = record["history"], record["converged"], record["stopped_early"]
        self.best = (math.inf if record["best_score"] is None else record["best_score"], record["best_epoch"], best_params)
        self.initial_val, self.initial_tally = record.get("initial_val_nll"), record.get("initial_tally", [0, 0])
        self.rng.bit_generator.state = record["rng"]
        self.next_epoch = len(self.history) + 1
        self.scores = ([] if self.initial_val is None else [-self.initial_val]) + [
            -entry["val_nll"] for entry in self.history if "val_nll" in entry]

    def finished(self) -> bool:
        return self.stopped_early or self.next_epoch > self.config.epochs

    def run_round(self) -> int:
        config, epoch = self.config, self.next_epoch
        epoch_started = time.perf_counter()
        record = self._train_epoch(epoch, epoch_started)
        if self.val_maps:
            val_nll, _, val_tally = negative_log_likelihood(eqx.combine(self.params, self.static), self.val_maps, config,
                                                            tally=True, mesh=self.mesh)
            self.converged &= val_tally.capped == 0
            record.update(val_nll=val_nll, val_solves=val_tally.solves, val_capped=val_tally.capped)
        record["seconds"] = time.perf_counter() - epoch_started
        self.history.append(record)
        if self.val_maps:
            if record["val_nll"] < self.best[0]:
                self.best = (record["val_nll"], epoch, self.params)
            self.scores.append(-record["val_nll"])
            self.stopped_early = bool(config.patience) and stalled(self.scores, config.patience)
        else:  # no held-out data: the last epoch is returned
            self.best = (-epoch, epoch, self.params)
        self.bar.epoch(epoch, record["train_nll"], record.get("val_nll"), record["seconds"], self.best[1])
        self.next_epoch += 1
        return 1

    def _train_epoch(self, epoch: int, epoch_started: float) -> dict[str, Any]:
        """The steps of one epoch, over every training goal in a new random order; its record so far."""
        config, mesh = self.config, self.mesh
        batches = goal_batches(self.train_maps, self.goals_per_step, self.rng)
        total, moves, solves, capped = 0.0, 0, 0, 0
        for step, refs in enumerate(batches, start=1):
            arrays = goal_batch_arrays(self.train_maps, refs, step_goals(self.goals_per_step, mesh), self.dtype)
            shape = _step_shape(arrays)
            if shape not in self.compiled:
                self.compiled.add(shape)
                spread = f" on {mesh_size(mesh)} devices" if mesh is not None else ""
                self.bar.compiling(epoch, f"the training step for {shape[1]}x{shape[2]} maps ({shape[0]} maps, "
                                          f"{shape[3]} goals{spread})")
            self.params, self.opt_state, nll, status = train_step(
                self.params, self.static, self.opt_state, place_step(arrays, mesh), self.optimiser, self.settings,
                config.goal_solve_mode(), config.weight_decay, mesh)
            counted = tally_solves(status, arrays["active"], f"epoch {epoch}'s value solve")
            solves, capped = solves + counted.solves, capped + counted.capped
            total += float(nll) * float(arrays["moves"])
            moves += int(arrays["moves"])
            self.bar.step(epoch, step, len(batches), total / max(moves, 1),
                          self.history[-1].get("val_nll") if self.history else None, epoch_started)
        self.converged &= capped == 0
        return {"epoch": epoch, "train_nll": total / max(moves, 1), "solves": solves, "capped": capped}

    def save(self) -> None:
        directory, fingerprint, constant, constant_train = self.save_to
        write_fit_checkpoint(directory, (self.params, self.opt_state, self.best[2]), {
            "fingerprint": fingerprint, "history": self.history, "converged": self.converged,
            "stopped_early": self.stopped_early, "best_score": self.best[0], "best_epoch": self.best[1],
            "rng": self.rng.bit_generator.state, "constant_cost": constant, "constant_train_nll": constant_train,
            "initial_val_nll": self.initial_val, "initial_tally": list(self.initial_tally),
        })
