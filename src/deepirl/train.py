"""Algorithm 1 of the paper: train a reward network by maximum-entropy deep IRL.

Each iteration is one jitted step over all states (full batch): reward forward pass → soft value
iteration → visitation → ``∂L_D/∂r = μ_D − E[μ]`` → back-propagation through the network → optimiser
update, ascending ``L_D + L_θ`` with the weight-decay prior ``L_θ = −λ ½ Σ w²``. Soft value
iteration and the visitation are warm-started from the previous iteration's solution.

Iterations run in jitted chunks (``lax.scan``); between chunks the Python loop reports progress,
checks early stopping and writes checkpoints. Several random initialisations train side by side
under ``jax.vmap`` and the best (highest final objective) is kept.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .benchmarks.world import check_int, check_real
from .demos import Demonstrations
from .errors import DivergedError, InputError, NotConvergedWarning
from .maxent import MaxEntStatistics, _solve, maxent_statistics
from .mdp import MDP, GridMDP, _is_concrete, float_dtype
from .planning import DEFAULT_MAX_ITER, VALUE_TOL, VISITATION_TOL
from .rewards import (
    FEATURE_TRANSFORMS,
    ConvReward,
    FeatureScaler,
    LinearReward,
    MLPReward,
    RewardModel,
    StandardisedReward,
    trainable_filter,
    weight_decay_penalty,
)

__all__ = [
    "Problem",
    "ModelConfig",
    "OptimiserConfig",
    "TrainConfig",
    "FitResult",
    "fit",
    "fit_many",
    "recommended_configs",
]


# --- the problem -----------------------------------------------------------------------------------


class Problem(eqx.Module):
    """What every IRL method learns from: an MDP, per-state features and demonstrations.

    ``features`` is ``[S, D]`` (one row per state, in state order) or a map ``[H, W, D]``. On a
    :class:`~deepirl.GridMDP` a map must have the grid's shape exactly, ``(height, width, D)``: a
    transposed ``[W, H, D]`` array is refused even though it has as many cells. On other MDPs a map
    is read row-major (``H * W = S``). Integer and boolean features are converted to the float dtype
    (:func:`deepirl.mdp.float_dtype`); non-finite features are refused, naming the first bad entry.
    """

    mdp: MDP
    features: jax.Array
    demos: Demonstrations

    def __init__(self, mdp: MDP, features: Any, demos: Demonstrations):
        features = _checked_features(mdp, features)
        demos.validate(mdp)
        self.mdp, self.features, self.demos = mdp, features, demos

    @property
    def feature_depth(self) -> int:
        return self.features.shape[-1]


def _checked_features(mdp: MDP, features: Any) -> jax.Array:
    """``features`` as a float array of a shape that fits ``mdp`` (see :class:`Problem`)."""
    if not isinstance(features, jax.Array):
        try:
            features = np.asarray(features)
        except (TypeError, ValueError) as error:  # ragged nested lists and the like
            raise InputError(f"features must be a rectangular array of real numbers: {error}") from None
    if not (np.issubdtype(features.dtype, np.floating) or np.issubdtype(features.dtype, np.integer)
            or features.dtype == np.bool_):
        raise InputError(f"features must be real numbers, got dtype {features.dtype}")
    features = jnp.asarray(features)
    if not jnp.issubdtype(features.dtype, jnp.floating):
        features = features.astype(float_dtype())
    if features.ndim not in (2, 3) or features.shape[-1] < 1:
        raise InputError(f"features must be [S, D] or [H, W, D] with D >= 1, got shape {tuple(features.shape)}")
    if features.ndim == 3 and isinstance(mdp, GridMDP) and features.shape[:2] != (mdp.height, mdp.width):
        hint = " (transposed? maps are [H, W, D])" if features.shape[:2] == (mdp.width, mdp.height) else ""
        raise InputError(
            f"features are a map of {features.shape[0]} x {features.shape[1]} cells but the grid is "
            f"{mdp.height} x {mdp.width} (height x width){hint}"
        )
    states = math.prod(features.shape[:-1])
    if states != mdp.num_states:
        raise InputError(f"features describe {states} states but the MDP has {mdp.num_states}")
    if _is_concrete(features):
        bad = ~np.isfinite(np.asarray(features))
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            where = f"cell (row {index[0]}, col {index[1]}), channel {index[2]}" if len(index) == 3 else (
                f"state {index[0]}, channel {index[1]}")
            raise InputError(f"features are {np.asarray(features)[index]} at {where}: features must be finite")
    return features


# --- configuration ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Which reward network to train.

    * ``kind``: ``"mlp"`` (the paper's width-one FCNN, SPEC §9), ``"linear"`` (θᵀf, no bias: linear
      MaxEnt as a network) or ``"conv"`` (the paper's §4.3 spatial network; needs ``[H, W, D]``).
    * ``hidden``: hidden widths — two layers (the paper); 64 each, the width the calibration
      prototype of issue 4 used (non-paper default, see docs/deepirl.md).
    * ``standardise``: standardise features with the training world's mean and std, stored in the
      model (issue 4's calibration: raw continuous distances gave 1.2–1.6× higher EVD).
    * ``feature_transform``: ``"identity"`` or ``"log1p"`` — ``log(1 + f)`` before standardising
      (needs ``standardise``), for distances: measured on continuous Objectworld it lowers the EVD
      (docs/deepirl.md).
    """

    kind: str = "mlp"
    hidden: tuple[int, ...] = (64, 64)
    standardise: bool = True
    feature_transform: str = "identity"

    def __post_init__(self):
        if self.kind not in ("mlp", "linear", "conv"):
            raise InputError(f"unknown model kind {self.kind!r}; kinds: mlp, linear, conv")
        if self.feature_transform not in FEATURE_TRANSFORMS:
            raise InputError(
                f"unknown feature_transform {self.feature_transform!r}; transforms: {', '.join(FEATURE_TRANSFORMS)}"
            )
        if self.feature_transform != "identity" and not self.standardise:
            raise InputError(f"feature_transform {self.feature_transform!r} is part of standardisation: needs standardise=True")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))

    def build(self, features: jax.Array, *, key: jax.Array) -> RewardModel:
        """A freshly initialised model for ``features`` (its depth, and its statistics if standardised)."""
        depth = features.shape[-1]
        if self.kind == "mlp":
            model = MLPReward(depth, self.hidden, key=key)
        elif self.kind == "linear":
            model = LinearReward(depth, key=key)
        else:
            model = ConvReward(depth, self.hidden, key=key)
        if self.standardise:
            model = StandardisedReward(FeatureScaler.fit(features, transform=self.feature_transform), model)
        return model


@dataclasses.dataclass(frozen=True)
class OptimiserConfig:
    """The optimiser and the weight-decay prior.

    * ``name``: an Optax optimiser factory taking ``learning_rate`` (``adagrad`` — the paper; also
      ``adam``, ``sgd``, ``rmsprop`` …).
    * ``learning_rate``: 0.1 (issue 4's calibration on continuous Objectworld and Binaryworld; raw
      discrete features wanted 0.01).
    * ``weight_decay``: λ of the prior ``L_θ = −λ ½ Σ w²`` over weights (not biases); 1e-2
      (calibration, N ≤ 64).
    """

    name: str = "adagrad"
    learning_rate: float = 0.1
    weight_decay: float = 1e-2

    def __post_init__(self):
        factory = getattr(optax, self.name, None)
        if not callable(factory):
            raise InputError(f"unknown optimiser {self.name!r}: not an optax optimiser")
        if not self.learning_rate > 0:
            raise InputError(f"learning_rate must be positive, got {self.learning_rate}")
        if not self.weight_decay >= 0:
            raise InputError(f"weight_decay must be >= 0, got {self.weight_decay}")

    def build(self) -> optax.GradientTransformation:
        return getattr(optax, self.name)(self.learning_rate)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """How long and how carefully to train.

    * ``iterations``: at most this many steps (1000; calibration: 1,000–2,000 beat a few hundred).
    * ``objective``: ``"mean"`` — the log-likelihood per demonstrated pair, so learning rates do not
      depend on N (the calibration prototype); ``"sum"`` — the paper's ``L_D``.
    * ``patience`` / ``min_improvement``: early stop when the objective has not risen by more than
      ``min_improvement`` (absolute, in objective units) for ``patience`` iterations; 0 disables.
    * ``restarts``: random initialisations trained side by side (vmap); the best final objective wins.
    * ``tol``: soft value iteration's tolerance, absolute in nats (SPEC §4.1: 1e-4);
      ``visitation_tol``: the visitation's, relative to its total mass (1e-5; docs/conventions.md,
      "Stopping rules"); ``max_iter``: the sweep cap of both.
    * ``chunk``: iterations per jitted call; progress, early stopping and checkpoints happen between.
    * ``checkpoint_every``: iterations between checkpoints when a checkpoint directory is given.
    * ``seed``: initialisation seed.
    """

    iterations: int = 1000
    objective: str = "mean"
    patience: int = 200
    min_improvement: float = 1e-5
    restarts: int = 1
    tol: float = VALUE_TOL
    visitation_tol: float = VISITATION_TOL
    max_iter: int = DEFAULT_MAX_ITER
    chunk: int = 50
    checkpoint_every: int = 200
    seed: int = 0

    def __post_init__(self):
        if self.objective not in ("mean", "sum"):
            raise InputError(f"objective must be 'mean' or 'sum', got {self.objective!r}")
        for name in ("iterations", "restarts", "chunk", "checkpoint_every", "max_iter"):
            object.__setattr__(self, name, check_int(name, getattr(self, name), 1))
        object.__setattr__(self, "patience", check_int("patience", self.patience, 0))
        object.__setattr__(self, "seed", check_int("seed", self.seed, 0))
        for name in ("tol", "visitation_tol"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), 0.0, np.inf, open_low=True))
        object.__setattr__(self, "min_improvement", check_real("min_improvement", self.min_improvement, 0.0, np.inf))


def recommended_configs(feature_kind: str, num_demonstrations: int) -> tuple[ModelConfig, OptimiserConfig, TrainConfig]:
    """The measured best settings for a benchmark feature kind (docs/deepirl.md has the tables).

    * Binary threshold indicators (Objectworld ``discrete``): raw (not standardised) features,
      AdaGrad lr 0.01 (at >= 0.05 the reward spikes, then collapses to a constant) for 2000
      iterations; weight decay 1e-3 from N = 128 on (measured 0.55 / 1.09 EVD at N = 128), 1e-2 below.
    * Distances (Objectworld ``continuous``): ``log1p`` then standardised, AdaGrad lr 0.1, 3000
      iterations, weight decay 3e-3 below N = 128 and 2e-3 from there (measured 1.47 / 2.35 EVD at
      N = 64 and 0.99 / 2.27 at N = 128, against 2.11 / 2.73 and 1.38 / 3.14 with the class defaults).
    * Everything else (Binaryworld ``neighbourhood``): the class defaults — standardised features,
      AdaGrad lr 0.1, weight decay 1e-2, 1000 iterations (Binaryworld N = 128: 0.92 / 1.22 EVD).
    """
    if int(num_demonstrations) < 1:
        raise InputError(f"num_demonstrations must be positive, got {num_demonstrations}")
    if feature_kind == "discrete":
        decay = 1e-3 if num_demonstrations >= 128 else 1e-2
        return (
            ModelConfig(standardise=False),
            OptimiserConfig(learning_rate=0.01, weight_decay=decay),
            TrainConfig(iterations=2000),
        )
    if feature_kind == "continuous":
        decay = 2e-3 if num_demonstrations >= 128 else 3e-3
        return ModelConfig(feature_transform="log1p"), OptimiserConfig(weight_decay=decay), TrainConfig(iterations=3000)
    return ModelConfig(), OptimiserConfig(), TrainConfig()


# --- the jitted step -------------------------------------------------------------------------------
#
# The step is a module-level function of (state, data, settings): everything that varies between
# runs of one shape — the MDP, the features, the demonstration statistics, the scaler statistics,
# the learning rate and weight decay — is an array argument, so a second fit of the same shape reuses
# the compiled program instead of tracing and compiling its loop again (~3 s on a 32×32 world).


class TrainState(eqx.Module):
    """Everything a run carries from one iteration to the next (one restart; vmapped for several)."""

    params: Any
    opt_state: Any
    v: jax.Array  # soft values of the last solve: the next warm start
    d: jax.Array  # visitation of the last solve: the next warm start
    best_params: Any
    best_objective: jax.Array


class StepData(eqx.Module):
    """The arrays a run's steps read and never change; one world's (stacked for several worlds)."""

    mdp: MDP
    features: jax.Array
    stats: MaxEntStatistics
    frozen: Any  # the model less its trainable arrays: structure and scaler statistics
    scale: jax.Array  # 1 / demonstrated pairs for the mean objective, 1 for the sum
    learning_rate: jax.Array
    weight_decay: jax.Array


class StepSettings(NamedTuple):
    """The static part of a step: a change here compiles a new program."""

    optimiser: str
    tol: float
    visitation_tol: float
    max_iter: int


class StepRecord(eqx.Module):
    objective: jax.Array  # L_D (mean or sum) + L_θ, before the update
    log_likelihood: jax.Array  # L_D summed over pairs
    converged: jax.Array
    sweeps: jax.Array  # soft VI + visitation sweeps
    value_scale: jax.Array  # max|V| of the solve: divergence shows here first
    reward_scale: jax.Array  # max|r|: what a convergent solve's values are bounded by


def _optimiser(settings: StepSettings, learning_rate: Any) -> optax.GradientTransformation:
    return getattr(optax, settings.optimiser)(learning_rate)


def train_step(state: TrainState, data: StepData, settings: StepSettings) -> tuple[TrainState, StepRecord]:
    """One iteration of Algorithm 1 for one restart on one world (pure; jit and vmap it)."""

    def rewards(params):
        return eqx.combine(params, data.frozen)(data.features).reshape(-1)

    def penalty(params):
        return weight_decay_penalty(eqx.combine(params, data.frozen))

    reward, pullback = jax.vjp(rewards, state.params)
    solved = _solve(
        data.mdp, reward, data.stats, state.v, state.d, settings.tol, settings.max_iter, settings.visitation_tol
    )
    (data_grad,) = pullback((solved.grad * data.scale).astype(reward.dtype))
    prior, prior_grad = jax.value_and_grad(penalty)(state.params)
    objective = solved.log_likelihood * data.scale - data.weight_decay * prior
    # Optax minimises: hand it the negative of the ascent direction of L_D + L_θ.
    descent = jax.tree.map(lambda g, p: -(g - data.weight_decay * p), data_grad, prior_grad)
    updates, opt_state = _optimiser(settings, data.learning_rate).update(descent, state.opt_state, state.params)
    improved = objective > state.best_objective
    best_params = jax.tree.map(lambda new, old: jnp.where(improved, new, old), state.params, state.best_params)
    new_state = TrainState(
        optax.apply_updates(state.params, updates),
        opt_state,
        solved.v,
        solved.visitation,
        best_params,
        jnp.maximum(objective, state.best_objective),
    )
    record = StepRecord(
        objective,
        solved.log_likelihood,
        solved.converged,
        solved.value_sweeps + solved.visitation_sweeps,
        jnp.max(jnp.abs(solved.v)),
        jnp.max(jnp.abs(reward)),
    )
    return new_state, record


@eqx.filter_jit
def run_steps(
    state: TrainState,
    data: StepData,
    active: jax.Array | None,
    settings: StepSettings,
    length: int,
    restarts: bool,
    worlds: bool,
) -> tuple[TrainState, StepRecord]:
    """``length`` steps in one compiled call: (state, records ``[length, (W), (R)]``).

    ``restarts``: the state has a leading restart axis (the data is shared); ``worlds``: state and
    data have a leading world axis outside it, and ``active [W]`` keeps the state of the worlds that
    have stopped (they are computed with the others, then their old state is put back).
    """
    step = functools.partial(train_step, settings=settings)
    if restarts:
        step = jax.vmap(step, in_axes=(0, None))
    if worlds:
        step = jax.vmap(step, in_axes=(0, 0))
    new_state, records = jax.lax.scan(lambda s, _: step(s, data), state, None, length=length)
    if worlds:
        keep = lambda new, old: jnp.where(active.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)  # noqa: E731
        new_state = jax.tree.map(keep, new_state, state)
    return new_state, records


def step_data(problem: Problem, frozen: Any, stats: MaxEntStatistics, optimiser: OptimiserConfig, cfg: TrainConfig) -> StepData:
    """The fixed arrays of a run of ``problem``."""
    dtype = stats.state_counts.dtype
    num_pairs = jnp.maximum(stats.pair_counts.sum(), 1.0)
    scale = 1.0 / num_pairs if cfg.objective == "mean" else jnp.ones((), dtype)
    return StepData(
        problem.mdp,
        problem.features,
        stats,
        frozen,
        jnp.asarray(scale, dtype),
        jnp.asarray(optimiser.learning_rate, dtype),
        jnp.asarray(optimiser.weight_decay, dtype),
    )


def step_settings(optimiser: OptimiserConfig, cfg: TrainConfig) -> StepSettings:
    return StepSettings(optimiser.name, float(cfg.tol), float(cfg.visitation_tol), int(cfg.max_iter))


# --- progress ----------------------------------------------------------------------------------------


class _Progress:
    """A one-line progress bar on a terminal; silent when stderr is not one (logs, CI)."""

    def __init__(self, total: int, enabled: bool | None):
        self.total = total
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.start = time.perf_counter()

    def update(self, done: int, objective: float, log_likelihood: float) -> None:
        if not self.enabled:
            return
        width = 24
        filled = int(width * done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        seconds = time.perf_counter() - self.start
        sys.stderr.write(
            f"\r[{bar}] {done}/{self.total}  log-likelihood {log_likelihood:.3f}  "
            f"objective {objective:.4f}  {seconds:.1f} s"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


# --- checkpoints ---------------------------------------------------------------------------------------


def _model_fingerprint(model: ModelConfig | Callable[..., RewardModel], template: RewardModel) -> str:
    """What identifies the model of a run, the same in every process.

    A :class:`ModelConfig` is its ``repr``. A custom builder's ``repr`` holds a memory address, so it
    is identified by what it built from the run's seed instead: the module's structure (class and
    field names, static values) and its initial parameters' bytes.
    """
    if isinstance(model, ModelConfig):
        return repr(model)
    digest = hashlib.sha256()
    for path, leaf in jax.tree_util.tree_flatten_with_path(template)[0]:
        digest.update(jax.tree_util.keystr(path).encode())
        if isinstance(leaf, (jax.Array, np.ndarray)):
            array = np.asarray(leaf)
            digest.update(f"{array.dtype}{array.shape}".encode())
            digest.update(array.tobytes())
        elif isinstance(leaf, (bool, int, float, str, type(None))):
            digest.update(repr(leaf).encode())
        else:  # a function or object: its name, never its address
            digest.update(f"{type(leaf).__module__}.{getattr(leaf, '__qualname__', type(leaf).__qualname__)}".encode())
    structure = jax.tree_util.tree_structure(template, is_leaf=lambda x: False)
    digest.update(type(template).__qualname__.encode())
    digest.update(str(structure.num_leaves).encode())
    return f"builder:{digest.hexdigest()}"


def _fingerprint(problem: Problem, model: str, opt: OptimiserConfig, cfg: TrainConfig) -> str:
    """Identifies a run: a checkpoint resumes only the run that wrote it (``model``: see above)."""
    parts = {
        "model": model,
        "optimiser": repr(opt),
        # Extending a run (more iterations) or checkpointing more often still resumes it.
        "train": {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("iterations", "checkpoint_every")},
        "features": hashlib.sha256(np.asarray(problem.features).tobytes()).hexdigest(),
        "states": hashlib.sha256(np.asarray(problem.demos.states).tobytes()).hexdigest(),
        "actions": hashlib.sha256(np.asarray(problem.demos.actions).tobytes()).hexdigest(),
        "mask": hashlib.sha256(np.asarray(problem.demos.mask).tobytes()).hexdigest(),
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _write_checkpoint(directory: Path, state: TrainState, history: dict, fingerprint: str) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    tmp_state = directory / "checkpoint.eqx.tmp"
    eqx.tree_serialise_leaves(tmp_state, state)
    tmp_meta = directory / "checkpoint.json.tmp"
    tmp_meta.write_text(json.dumps({"fingerprint": fingerprint, "history": history}))
    # State first, then the metadata that vouches for it: a crash in between leaves an old pair.
    os.replace(tmp_state, directory / "checkpoint.eqx")
    os.replace(tmp_meta, directory / "checkpoint.json")


def _read_checkpoint(directory: Path, like: TrainState, fingerprint: str) -> tuple[TrainState, dict] | None:
    meta_path, state_path = directory / "checkpoint.json", directory / "checkpoint.eqx"
    if not (meta_path.exists() and state_path.exists()):
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"checkpoint metadata {meta_path} is not valid JSON ({error}); remove the checkpoint") from None
    if not isinstance(meta, dict) or meta.get("fingerprint") != fingerprint:
        raise InputError(
            f"checkpoint in {directory} belongs to a different run (other data or configuration); "
            "remove it or choose another directory"
        )
    history = meta.get("history")
    if not isinstance(history, dict) or any(not isinstance(history.get(name), list) for name in _RECORDED):
        raise InputError(f"checkpoint in {directory} has no complete history (written by another version?); remove it")
    try:
        state = eqx.tree_deserialise_leaves(state_path, like)
    except Exception as error:  # truncated or foreign file: never resume from half a state
        raise InputError(f"checkpoint state {state_path} cannot be read ({type(error).__name__}: {error}); remove it") from None
    return state, history


# --- fit -------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A trained model and how it got there.

    ``model`` holds the best parameters seen (highest objective) of the best restart; ``history``
    has per-iteration ``objective`` and ``log_likelihood`` of that restart; ``stopped_early`` says
    whether early stopping ended the run before ``iterations``.
    """

    model: RewardModel
    objective: float
    log_likelihood: float
    iterations: int
    stopped_early: bool
    seconds: float
    history: dict[str, list[float]]
    all_objectives: tuple[float, ...]  # best objective of every restart
    solver_converged: bool  # every soft VI / visitation solve met its tolerance
    unconverged_iterations: int = 0  # iterations whose solves stopped at max_iter
    resumed_from: int = 0  # iterations restored from a checkpoint (0: a fresh run)


def _initial_state(models, optimiser, problem: Problem, stats: MaxEntStatistics, batched: bool):
    params, _ = eqx.partition(models, trainable_filter(models))
    opt_state = (jax.vmap(optimiser.init) if batched else optimiser.init)(params)
    shape = (len(jax.tree.leaves(params)[0]),) if batched else ()
    dtype = stats.state_counts.dtype
    v = jnp.zeros(shape + (problem.mdp.num_states,), dtype)
    d = jnp.broadcast_to(stats.state_counts, shape + stats.state_counts.shape)
    return TrainState(params, opt_state, v, d, params, jnp.full(shape, -jnp.inf, dtype))


def _check_model(model: Any, problem: Problem) -> None:
    """A model a custom builder returned must be an Equinox module mapping the features to rewards."""
    if not isinstance(model, eqx.Module) or not callable(model):
        raise InputError(f"the model builder returned {type(model).__name__}, not a callable equinox.Module")
    if not jax.tree.leaves(eqx.filter(model, trainable_filter(model))):
        raise InputError(f"the model {type(model).__name__} has no trainable floating-point arrays")
    shape = jax.eval_shape(model, problem.features).shape
    wanted = {(problem.mdp.num_states,), tuple(problem.features.shape[:-1])}
    if tuple(shape) not in wanted:
        raise InputError(
            f"the model {type(model).__name__} maps features of shape {tuple(problem.features.shape)} to "
            f"shape {tuple(shape)}; a reward model returns one reward per state, {' or '.join(map(str, sorted(wanted)))}"
        )


def _initial_keys(seed: int, restarts: int) -> jax.Array:
    """One initialisation key per restart; the first builds the template model."""
    return jax.random.split(jax.random.key(seed), restarts)


def _start(problem: Problem, build: Callable[..., RewardModel], optimiser: OptimiserConfig, config: TrainConfig, seed: int):
    """The initial state and the fixed data of one run of ``problem`` from ``seed``."""
    stats = maxent_statistics(problem.mdp, problem.demos)
    transform = optimiser.build()
    batched = config.restarts > 1
    keys = _initial_keys(seed, config.restarts)
    # The step is written for one model; restarts differ only in their parameters.
    template = build(problem.features, key=keys[0])
    _check_model(template, problem)
    _, frozen = eqx.partition(template, trainable_filter(template))
    models = eqx.filter_vmap(lambda k: build(problem.features, key=k))(keys) if batched else template
    state = _initial_state(models, transform, problem, stats, batched)
    return state, step_data(problem, frozen, stats, optimiser, config)


def fit(
    problem: Problem,
    model: ModelConfig | Callable[..., RewardModel] = ModelConfig(),
    optimiser: OptimiserConfig = OptimiserConfig(),
    config: TrainConfig = TrainConfig(),
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
) -> FitResult:
    """Train a reward model on ``problem`` by Algorithm 1; reproducible from ``config.seed``.

    ``model`` is a :class:`ModelConfig` or any callable ``(features, *, key) -> model`` returning an
    Equinox module that maps the features to rewards. With ``checkpoint_dir`` the run saves its state
    every ``config.checkpoint_every`` iterations and resumes from there when started again. Fits of
    the same shapes and settings share one compiled program (:func:`run_steps`). A custom builder's
    checkpoint is identified by the model it builds from the seed (structure and initial parameters),
    so it resumes in a new process too.

    Solves that stop at ``config.max_iter`` before meeting their tolerance make the result's
    ``solver_converged`` False and issue one :class:`~deepirl.NotConvergedWarning` at the end;
    solves that diverge (NaN, or values growing without bound) stop training with a
    :class:`~deepirl.DivergedError` naming the iteration and the likely cause.
    """
    build = model.build if isinstance(model, ModelConfig) else model
    state, data = _start(problem, build, optimiser, config, config.seed)
    settings = step_settings(optimiser, config)
    batched = config.restarts > 1
    chunk = min(config.chunk, config.iterations)

    directory = None if checkpoint_dir is None else Path(checkpoint_dir)
    history: dict[str, list] = {name: [] for name in _RECORDED}
    if directory is not None:
        template = build(problem.features, key=_initial_keys(config.seed, config.restarts)[0])
        fingerprint = _fingerprint(problem, _model_fingerprint(model, template), optimiser, config)
        restored = _read_checkpoint(directory, state, fingerprint)
        if restored is not None:
            state, history = restored
    resumed_from = len(history["objective"])
    limits = _DivergenceLimits.of(problem.mdp, config)

    bar = _Progress(config.iterations, progress)
    start = time.perf_counter()
    stopped_early = False
    since_checkpoint = 0
    while len(history["objective"]) < config.iterations:
        state, records = run_steps(state, data, None, settings, chunk, batched, False)
        take = min(chunk, config.iterations - len(history["objective"]))
        first = len(history["objective"])
        for name in _RECORDED:
            history[name].extend(np.asarray(getattr(records, name))[:take].tolist())
        _check_divergence(history, first, limits)
        since_checkpoint += take
        bar.update(
            len(history["objective"]),
            float(np.max(history["objective"][-1])),
            float(np.max(history["log_likelihood"][-1])),
        )
        if directory is not None and since_checkpoint >= config.checkpoint_every:
            _write_checkpoint(directory, state, history, fingerprint)
            since_checkpoint = 0
        if config.patience and _stalled(history["objective"], config.patience, config.min_improvement):
            stopped_early = len(history["objective"]) < config.iterations
            break
    bar.close()
    if directory is not None:
        _write_checkpoint(directory, state, history, fingerprint)
    result = _result(data.frozen, state, history, batched, stopped_early, time.perf_counter() - start)
    result = dataclasses.replace(result, resumed_from=resumed_from)
    _warn_unconverged(result, config, "fit")
    return result


# --- divergence and non-convergence ------------------------------------------------------------------------


class _DivergenceLimits(NamedTuple):
    """What a run's solves may reach before they count as diverged."""

    max_iter: int
    log_actions: float
    discount: float

    @classmethod
    def of(cls, mdp: MDP, config: TrainConfig) -> "_DivergenceLimits":
        return cls(int(config.max_iter), math.log(mdp.num_actions), float(np.max(np.asarray(mdp.discount))))


def _divergence_cause(limits: _DivergenceLimits) -> str:
    if limits.discount >= 1.0:
        return (
            "with discount = 1 the soft values are finite only when every path reaches a terminal state "
            f"and the costs outweigh the entropy (log A = {limits.log_actions:.2f} per step); use a discount "
            "below 1, or terminal states that every path reaches"
        )
    return "the rewards grew without bound: lower the learning rate or raise the weight decay"


def _check_divergence(history: dict[str, list], first: int, limits: _DivergenceLimits) -> None:
    """Raise :class:`DivergedError` at the first new iteration whose solve ran away.

    Diverged means: a non-finite objective, log-likelihood or value, or (discount 1) a solve that
    stopped at ``max_iter`` with values of at least half the largest magnitude ``max_iter`` sweeps
    could build, ``max_iter · (max|r| + log A)`` — the values grew by a fixed amount every sweep.
    A solve that merely had not converged yet is not divergence (that is a warning, at the end).
    """
    for t in range(first, len(history["objective"])):
        scalars = [np.asarray(history[name][t], np.float64) for name in ("objective", "log_likelihood", "value_scale")]
        unconverged = ~np.asarray(history["converged"][t], bool)
        # Below discount 1 soft value iteration is a contraction: its values cannot run away.
        runaway = unconverged & (limits.discount >= 1.0) & (
            scalars[2] >= 0.5 * limits.max_iter * (np.asarray(history["reward_scale"][t], np.float64) + limits.log_actions)
        )
        if not all(np.all(np.isfinite(x)) for x in scalars):
            what = "the objective or the soft values are not finite (NaN or infinite)"
        elif np.any(runaway):
            what = (f"the soft values grew without bound (max |V| = {float(np.max(scalars[2])):.3g} after "
                    f"{limits.max_iter} sweeps)")
        else:
            continue
        raise DivergedError(f"training diverged at iteration {t + 1}: {what}. Likely cause: {_divergence_cause(limits)}")


def _unconverged_count(history: dict[str, list]) -> int:
    return int(sum(not bool(np.all(flags)) for flags in history["converged"]))


def _warn_unconverged(result: "FitResult", config: TrainConfig, what: str) -> None:
    if result.solver_converged:
        return
    warnings.warn(
        f"{what}: the soft value iteration or visitation solves of {result.unconverged_iterations} of "
        f"{result.iterations} iterations stopped at max_iter = {config.max_iter} sweeps before meeting their "
        "tolerance, so those gradients are inexact; raise TrainConfig.max_iter, loosen tol / visitation_tol, "
        "or check the discount (with discount 1 every path must reach a terminal state)",
        NotConvergedWarning,
        stacklevel=3,
    )


def _stack(trees: list[Any], what: str) -> Any:
    """``trees`` stacked on a new leading axis; a ``ValueError`` names the first one that differs."""
    structure = jax.tree.structure(trees[0])
    shapes = [jnp.shape(leaf) for leaf in jax.tree.leaves(trees[0])]
    for index, tree in enumerate(trees[1:], start=1):
        if jax.tree.structure(tree) != structure or [jnp.shape(x) for x in jax.tree.leaves(tree)] != shapes:
            raise InputError(
                f"fit_many: problem {index}'s {what} differs in structure or shape from problem 0's; "
                "batched problems need one MDP kind and size and one feature depth"
            )
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


def fit_many(
    problems: list[Problem] | tuple[Problem, ...],
    model: ModelConfig | Callable[..., RewardModel] = ModelConfig(),
    optimiser: OptimiserConfig = OptimiserConfig(),
    config: TrainConfig = TrainConfig(),
    *,
    seeds: list[int] | tuple[int, ...] | None = None,
    progress: bool | None = None,
) -> list[FitResult]:
    """:func:`fit` on several problems of one shape at once, batched with ``vmap``; one result each.

    Problem ``i`` is initialised from ``seeds[i]`` (default: ``config.seed`` for all) and its result
    is :func:`fit`'s with that seed, up to float rounding: each problem keeps its own early stop
    (a stopped problem's state is frozen while the others go on). The problems share an MDP kind and
    size and a feature depth; their demonstrations may differ in number and length. Meant for
    accelerators, where one small world leaves the device idle; on the CPU it measured slower than
    fitting the problems one after another (docs/reproduce.md). No checkpoints: the batch is one
    short job. Each result's ``seconds`` is the batch's wall time divided by the number of problems.
    """
    problems = list(problems)
    if not problems:
        raise InputError("fit_many needs at least one problem")
    seeds = [config.seed] * len(problems) if seeds is None else [int(s) for s in seeds]
    if len(seeds) != len(problems):
        raise InputError(f"fit_many: {len(seeds)} seeds for {len(problems)} problems")
    build = model.build if isinstance(model, ModelConfig) else model
    starts = [_start(problem, build, optimiser, config, seed) for problem, seed in zip(problems, seeds)]
    state = _stack([s for s, _ in starts], "initial state")
    data = _stack([d for _, d in starts], "data")
    settings = step_settings(optimiser, config)
    batched = config.restarts > 1
    chunk = min(config.chunk, config.iterations)
    count = len(problems)
    histories = [{name: [] for name in _RECORDED} for _ in range(count)]
    active = np.ones(count, bool)
    stopped_early = np.zeros(count, bool)
    limits = [_DivergenceLimits.of(problem.mdp, config) for problem in problems]

    bar = _Progress(count * config.iterations, progress)
    start = time.perf_counter()
    while active.any():
        state, records = run_steps(state, data, jnp.asarray(active), settings, chunk, batched, True)
        host = {name: np.asarray(getattr(records, name)) for name in _RECORDED}  # [chunk, W, (R)]
        for w in np.flatnonzero(active):
            history = histories[w]
            take = min(chunk, config.iterations - len(history["objective"]))
            first = len(history["objective"])
            for name in _RECORDED:
                history[name].extend(host[name][:take, w].tolist())
            try:
                _check_divergence(history, first, limits[w])
            except DivergedError as error:
                raise DivergedError(f"fit_many, problem {w}: {error}") from None
            if len(history["objective"]) >= config.iterations:
                active[w] = False
            elif config.patience and _stalled(history["objective"], config.patience, config.min_improvement):
                active[w], stopped_early[w] = False, True
        bar.update(
            sum(len(h["objective"]) for h in histories),
            float(np.mean([np.max(h["objective"][-1]) for h in histories])),
            float(np.mean([np.max(h["log_likelihood"][-1]) for h in histories])),
        )
    bar.close()
    seconds = (time.perf_counter() - start) / count
    pick = lambda tree, w: jax.tree.map(lambda x: x[w], tree)  # noqa: E731
    results = [
        _result(pick(data.frozen, w), pick(state, w), histories[w], batched, bool(stopped_early[w]), seconds)
        for w in range(count)
    ]
    for w, result in enumerate(results):
        _warn_unconverged(result, config, f"fit_many, problem {w}")
    return results


_RECORDED = ("objective", "log_likelihood", "sweeps", "converged", "value_scale", "reward_scale")


def _stalled(objectives: list, patience: int, min_improvement: float) -> bool:
    """True when no restart's objective rose by more than ``min_improvement`` over ``patience`` steps."""
    if len(objectives) <= patience:
        return False
    values = np.asarray(objectives, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    before = values[:-patience].max(axis=0)
    recent = values[-patience:].max(axis=0)
    return bool(np.all(recent <= before + min_improvement))


def _result(static, state: TrainState, history: dict, batched: bool, stopped_early: bool, seconds: float) -> FitResult:
    objectives = np.atleast_1d(np.asarray(state.best_objective, dtype=np.float64))
    winner = int(np.argmax(objectives))
    best_params = jax.tree.map(lambda x: x[winner], state.best_params) if batched else state.best_params
    model = eqx.combine(best_params, static)

    def column(name):
        values = np.asarray(history[name])
        return (values[:, winner] if values.ndim == 2 else values).tolist()

    objective_history = column("objective")
    best_index = int(np.argmax(objective_history))
    return FitResult(
        model=model,
        objective=float(objectives[winner]),
        log_likelihood=float(column("log_likelihood")[best_index]),
        iterations=len(objective_history),
        stopped_early=stopped_early,
        seconds=seconds,
        history={"objective": objective_history, "log_likelihood": column("log_likelihood"), "sweeps": column("sweeps")},
        all_objectives=tuple(float(x) for x in objectives),
        solver_converged=bool(np.all(np.asarray(history["converged"]))),
        unconverged_iterations=_unconverged_count(history),
    )
