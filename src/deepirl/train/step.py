"""One iteration of Algorithm 1 as a pure function, its compiled chunks, and a run's first state.

Each iteration is one step over all states (full batch): reward forward pass → soft value
iteration → visitation → ``∂L_D/∂r = μ_D − E[μ]`` → back-propagation through the network → optimiser
update, ascending ``L_D + L_θ`` with the prior ``L_θ = −λ ½ Σ w² − ρ Σ_j ‖W₁[j]‖`` (weight decay and
the optional input-relevance group lasso). Soft value
iteration and the visitation are warm-started from the previous iteration's solution.

The step is a module-level function of (state, data, settings): everything that varies between
runs of one shape — the MDP, the features, the demonstration statistics, the scaler statistics,
the learning rate and weight decay — is an array argument, so a second fit of the same shape reuses
the compiled program instead of tracing and compiling its loop again (~3 s on a 32×32 world).
:func:`run_steps` runs a chunk of steps in one compiled call, for one problem or (``worlds``) a
stack of problems of one shape; :func:`start_run` builds a run's first state and fixed data.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import optax

from ..errors import InputError
from ..maxent import MaxEntStatistics, solve_maxent, maxent_statistics
from ..mce import MCEStatistics, mce_statistics, solve_mce
from ..mdp import MDP
from ..problem import Problem
from ..penalties import input_relevance_penalty, weight_decay_penalty
from ..rewards import RewardModel, trainable_filter
from .configs import OptimiserConfig, TrainConfig, build_optimiser

__all__ = [
    "TrainState",
    "StepData",
    "StepSettings",
    "StepRecord",
    "RECORDED",
    "train_step",
    "run_steps",
    "step_data",
    "step_settings",
    "initial_keys",
    "members",
    "initial_state",
    "check_model",
    "start_run",
]


class TrainState(eqx.Module):
    """Everything a run carries from one iteration to the next (one member; vmapped for several)."""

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
    stats: MaxEntStatistics | MCEStatistics  # the second for a finite horizon (TrainConfig.horizon)
    frozen: Any  # the model less its trainable arrays: structure and scaler statistics
    scale: jax.Array  # 1 / demonstrated pairs for the mean objective, 1 for the sum
    learning_rate: jax.Array
    weight_decay: jax.Array
    input_penalty: jax.Array
    layer_decay: jax.Array | None  # [L] multipliers of weight_decay per weight array; None: 1 each
    input_penalty_warmup: jax.Array  # iterations over which input_penalty ramps up from 0; 0: none; [M] per member


class StepSettings(NamedTuple):
    """The static part of a step: a change here compiles a new program."""

    optimiser: str
    tol: float
    visitation_tol: float
    max_iter: int
    horizon: int | None = None  # None: the discounted objective; H: the finite-horizon one


class _Solved(NamedTuple):
    """What a step needs from the objective's solve, whichever objective it is."""

    log_likelihood: jax.Array
    grad: jax.Array  # ∂L_D/∂r
    v: jax.Array  # the next warm start of the values (unused by the finite horizon's exact steps)
    d: jax.Array  # the next warm start of the visitation (likewise)
    sweeps: jax.Array
    converged: jax.Array


def _solve(data: StepData, reward: jax.Array, state: "TrainState", settings: StepSettings) -> _Solved:
    if settings.horizon is None:
        s = solve_maxent(data.mdp, reward, data.stats, state.v, state.d, settings.tol, settings.max_iter, settings.visitation_tol)
        return _Solved(s.log_likelihood, s.grad, s.v, s.visitation, s.value_sweeps + s.visitation_sweeps, s.converged)
    s = solve_mce(data.mdp, reward, data.stats)
    # H backups and H pushes, exact: nothing to converge.
    return _Solved(s.log_likelihood, s.grad, s.v, s.occupancy, jnp.asarray(2 * settings.horizon), jnp.asarray(True))


class StepRecord(eqx.Module):
    objective: jax.Array  # L_D (mean or sum) + L_θ, before the update
    log_likelihood: jax.Array  # L_D summed over pairs
    converged: jax.Array
    sweeps: jax.Array  # soft VI + visitation sweeps
    value_scale: jax.Array  # max|V| of the solve: divergence shows here first
    reward_scale: jax.Array  # max|r|: what a convergent solve's values are bounded by


RECORDED = ("objective", "log_likelihood", "sweeps", "converged", "value_scale", "reward_scale")
"""The :class:`StepRecord` fields a run keeps per iteration (its history; a checkpoint holds them)."""


def input_penalty_ramp(iteration: jax.Array, warmup: jax.Array) -> jax.Array:
    """The share ``min(1, t / K)`` of ρ that iteration ``t`` (0-based) trains with; 1 without a warmup (``K = 0``)."""
    warmup = jnp.asarray(warmup)
    ramp = jnp.asarray(iteration, warmup.dtype) / jnp.maximum(warmup, 1)
    return jnp.where(warmup > 0, jnp.minimum(ramp, 1), jnp.ones_like(ramp))


def train_step(
    state: TrainState, data: StepData, settings: StepSettings, iteration: jax.Array | int = 0,
) -> tuple[TrainState, StepRecord]:
    """One iteration of Algorithm 1 for one member on one world (pure; jit and vmap it).

    ``iteration`` (0-based, of the whole run) sets the input penalty's share during its warmup
    (:func:`input_penalty_ramp`); the objective recorded is the full prior's either way.
    """

    def rewards(params):
        return eqx.combine(params, data.frozen)(data.features).reshape(-1)

    def prior(params, input_share):  # L_θ = −(λ ½ Σ w² + ρ Σ_j ‖W₁[j]‖), returned negated
        model = eqx.combine(params, data.frozen)
        decay = data.weight_decay * weight_decay_penalty(model, data.layer_decay)
        relevance = data.input_penalty * input_relevance_penalty(model)
        # Trained with the warmup's share of ρ; the full prior is the objective's (returned as aux).
        return decay + input_share * relevance, decay + relevance

    reward, pullback = jax.vjp(rewards, state.params)
    solved = _solve(data, reward, state, settings)
    (data_grad,) = pullback((solved.grad * data.scale).astype(reward.dtype))
    share = input_penalty_ramp(iteration, data.input_penalty_warmup).astype(data.input_penalty.dtype)
    # Best parameters and early stopping compare the full prior's objective at every iteration.
    penalty_grad, penalty = jax.grad(prior, has_aux=True)(state.params, share)
    objective = solved.log_likelihood * data.scale - penalty
    # Optax minimises: hand it the negative of the ascent direction of L_D + L_θ.
    descent = jax.tree.map(lambda g, p: -(g - p), data_grad, penalty_grad)
    optimiser = build_optimiser(settings.optimiser, data.learning_rate)
    updates, opt_state = optimiser.update(descent, state.opt_state, state.params)
    improved = objective > state.best_objective
    best_params = jax.tree.map(lambda new, old: jnp.where(improved, new, old), state.params, state.best_params)
    new_state = TrainState(
        optax.apply_updates(state.params, updates),
        opt_state,
        solved.v,
        solved.d,
        best_params,
        jnp.maximum(objective, state.best_objective),
    )
    record = StepRecord(
        objective,
        solved.log_likelihood,
        solved.converged,
        solved.sweeps,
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
    batched: bool,
    worlds: bool,
    first: jax.Array | None = None,
) -> tuple[TrainState, StepRecord]:
    """``length`` steps in one compiled call: (state, records ``[length, (W), (R)]``); the first is the
    run's iteration ``first`` (0-based; the input penalty's warmup reads it).

    ``batched``: the state has a leading axis of members (:func:`members`; the data is shared but
    for each member's warmup); ``worlds``: state and data have a leading world axis outside it, and ``active [W]`` keeps the state of the worlds that
    have stopped (they are computed with the others, then their old state is put back).
    """
    def step(state, data, iteration):
        return train_step(state, data, settings, iteration)

    if batched:
        step = jax.vmap(step, in_axes=(0, _member_axes(), None))
    if worlds:
        step = jax.vmap(step, in_axes=(0, 0, None))
    # ``first`` is an array, so every chunk of a run shares one compiled program.
    iterations = jnp.asarray(0 if first is None else first, jnp.int32) + jnp.arange(length, dtype=jnp.int32)
    new_state, records = jax.lax.scan(lambda s, t: step(s, data, t), state, iterations)
    if worlds:
        keep = lambda new, old: jnp.where(active.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)  # noqa: E731
        new_state = jax.tree.map(keep, new_state, state)
    return new_state, records


def _member_axes() -> StepData:
    """``vmap``'s axes of the data over members: shared, but for each member's warmup."""
    shared = {field.name: None for field in dataclasses.fields(StepData)}
    return StepData(**{**shared, "input_penalty_warmup": 0})


def _demonstrated_pairs(stats: MaxEntStatistics | MCEStatistics) -> jax.Array:
    return stats.num_pairs if isinstance(stats, MCEStatistics) else stats.pair_counts.sum()


def _state_vector(stats: MaxEntStatistics | MCEStatistics) -> jax.Array:
    """The visitation's first warm start: the demonstrated counts (the target, for a finite horizon)."""
    return stats.target if isinstance(stats, MCEStatistics) else stats.state_counts


def statistics(problem: Problem, cfg: TrainConfig) -> MaxEntStatistics | MCEStatistics:
    """What the demonstrations contribute to the run's objective (discounted or finite-horizon)."""
    if cfg.horizon is None:
        return maxent_statistics(problem.mdp, problem.demos)
    return mce_statistics(problem.mdp, problem.demos, cfg.horizon, discount=cfg.horizon_discount, start=cfg.horizon_start)


def step_data(
    problem: Problem, frozen: Any, stats: MaxEntStatistics | MCEStatistics, optimiser: OptimiserConfig, cfg: TrainConfig,
    layer_scales: jax.Array | None = None,
) -> StepData:
    """The fixed arrays of a run of ``problem``; ``layer_scales`` from :meth:`OptimiserConfig.layer_scales`."""
    dtype = _state_vector(stats).dtype
    if members(optimiser, cfg) > 1:  # member r·W + w: restart r, warmup w
        warmup = jnp.tile(jnp.asarray(optimiser.warmups, dtype), cfg.restarts)
    else:
        warmup = jnp.asarray(optimiser.input_penalty_warmup, dtype)
    num_pairs = jnp.maximum(_demonstrated_pairs(stats), 1.0)
    scale = 1.0 / num_pairs if cfg.objective == "mean" else jnp.ones((), dtype)
    return StepData(
        problem.mdp,
        problem.features,
        stats,
        frozen,
        jnp.asarray(scale, dtype),
        jnp.asarray(optimiser.learning_rate, dtype),
        jnp.asarray(optimiser.weight_decay, dtype),
        jnp.asarray(optimiser.input_penalty, dtype),
        None if layer_scales is None else jnp.asarray(layer_scales, dtype),
        warmup,
    )


def step_settings(optimiser: OptimiserConfig, cfg: TrainConfig) -> StepSettings:
    return StepSettings(optimiser.name, float(cfg.tol), float(cfg.visitation_tol), int(cfg.max_iter), cfg.horizon)


# --- a run's first state and fixed data -----------------------------------------------------------


def initial_keys(seed: int, restarts: int) -> jax.Array:
    """One initialisation key per restart; the first builds the template model."""
    return jax.random.split(jax.random.key(seed), restarts)


def members(optimiser: OptimiserConfig, config: TrainConfig) -> int:
    """How many fits a run trains side by side: each restart once per warmup (``restarts · W``).

    Member ``r·W + w`` is restart ``r`` (its initialisation) trained with warmup ``w`` of
    :attr:`OptimiserConfig.warmups`; the highest objective among them wins.
    """
    return config.restarts * len(optimiser.warmups)


def initial_state(
    models: Any, optimiser: optax.GradientTransformation, problem: Problem, stats: MaxEntStatistics | MCEStatistics,
    batched: bool,
) -> TrainState:
    """The first state of a run of ``models`` (one, or a member axis of several when ``batched``)."""
    params, _ = eqx.partition(models, trainable_filter(models))
    opt_state = (jax.vmap(optimiser.init) if batched else optimiser.init)(params)
    shape = (len(jax.tree.leaves(params)[0]),) if batched else ()
    counts = _state_vector(stats)
    v = jnp.zeros(shape + (problem.mdp.num_states,), counts.dtype)
    d = jnp.broadcast_to(counts, shape + counts.shape)
    return TrainState(params, opt_state, v, d, params, jnp.full(shape, -jnp.inf, counts.dtype))


def check_model(model: Any, problem: Problem) -> None:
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


def start_run(
    problem: Problem, build: Callable[..., RewardModel], optimiser: OptimiserConfig, config: TrainConfig, seed: int
) -> tuple[TrainState, StepData]:
    """The initial state and the fixed data of one run of ``problem`` from ``seed``."""
    stats = statistics(problem, config)
    transform = optimiser.build()
    batched = members(optimiser, config) > 1
    keys = initial_keys(seed, config.restarts)
    # The step is written for one model; members differ only in their parameters (and warmups).
    template = build(problem.features, key=keys[0])
    check_model(template, problem)
    _, frozen = eqx.partition(template, trainable_filter(template))
    # Each restart's initialisation once per warmup, in member order (restart-major).
    member_keys = keys[jnp.repeat(jnp.arange(config.restarts), len(optimiser.warmups))]
    models = eqx.filter_vmap(lambda k: build(problem.features, key=k))(member_keys) if batched else template
    state = initial_state(models, transform, problem, stats, batched)
    return state, step_data(problem, frozen, stats, optimiser, config, optimiser.layer_scales(template))
