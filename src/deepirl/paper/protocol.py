"""The benchmark protocol (SPEC §2.5–2.6): one run from world to scores, for ``deepirl train`` and the sweep.

A *run* r = 1, 2, … trains on the world of seed ``r − 1`` (:func:`run_seed`; :func:`run_of_seed` is
its inverse) with N demonstrations of the benchmark's expert drawn from ``demonstration_key(seed)``
(:func:`run_demonstrations`), fits a method through the registry (:func:`fit_run`) and scores the
learned reward on the training world and on the run's transfer worlds — new worlds of the same config
with seeds ``1000·r + t``, t = 1..4 (:func:`transfer_seeds`, :func:`evaluate_transfer`).
:func:`run_protocol` does all of it and returns one :class:`ProtocolResult`; ``deepirl train``
(:mod:`deepirl.cli.train`) writes it to files, a sweep cell (:mod:`deepirl.paper.reproduce.cells`) stores
it as its record. This module sits above the benchmarks, the methods and the metrics: the lower
layers (``sampling``, ``metrics``) import none of them.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .benchmarks.registry import build_world
from .benchmarks.world import GridWorld
from ..demos import Demonstrations
from ..errors import InputError
from ..methods import FitSummary, fit_method
from ..problem import Problem
from ..metrics import RewardScores, held_out_log_likelihood, score_reward
from ..sampling import DEFAULT_LENGTH, DEFAULT_RANDOM_ACTION_PROB, demonstration_key, expert_policy, sample_demonstrations

__all__ = [
    "TRANSFER_WORLDS",
    "TRANSFER_SEED_STRIDE",
    "run_seed",
    "run_of_seed",
    "transfer_seeds",
    "transfer_worlds",
    "evaluate_transfer",
    "sample_expert_demonstrations",
    "world_of_seed",
    "run_demonstrations",
    "fit_run",
    "ProtocolResult",
    "run_protocol",
]

#: Transfer worlds per run, and the seed stride between runs ([TK] ``runtransferseries``, SPEC §2.6).
TRANSFER_WORLDS = 4
TRANSFER_SEED_STRIDE = 1000


# --- runs and their seeds (SPEC §2.6) ---------------------------------------------------------------


def _check_run(run: int) -> None:
    if isinstance(run, bool) or not isinstance(run, int) or run < 1:
        raise InputError(f"run must be a positive integer (runs are numbered from 1, as in SPEC §2.6), got {run!r}")


def run_seed(run: int, *, base_seed: int = 0) -> int:
    """World seed of training run ``run`` = 1, 2, …: ``base_seed + run − 1`` ([TK] ``runtestseries``)."""
    _check_run(run)
    return base_seed + run - 1


def run_of_seed(seed: int, *, base_seed: int = 0) -> int:
    """The run whose training world has ``seed``: ``seed − base_seed + 1``, the inverse of :func:`run_seed`."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < base_seed:
        raise InputError(f"seed must be an integer of at least {base_seed}, got {seed!r}")
    return int(seed) - base_seed + 1


def transfer_seeds(run: int, *, base_seed: int = 0, count: int = TRANSFER_WORLDS) -> tuple[int, ...]:
    """Seeds of run ``run``'s transfer worlds: ``base_seed + 1000·run + t``, t = 1..count (SPEC §2.6).

    Disjoint from the training seeds and from other runs' transfer seeds while ``count < 1000``.
    """
    _check_run(run)
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count < TRANSFER_SEED_STRIDE:
        raise InputError(f"count must be an integer in 1..{TRANSFER_SEED_STRIDE - 1}, got {count!r}")
    return tuple(base_seed + TRANSFER_SEED_STRIDE * run + t for t in range(1, count + 1))


def transfer_worlds(config: Any, run: int, *, base_seed: int = 0, count: int = TRANSFER_WORLDS) -> list[GridWorld]:
    """New worlds with the training world's config (size, colours, dynamics …) and run ``run``'s transfer seeds."""
    return [build_world(config, seed=seed) for seed in transfer_seeds(run, base_seed=base_seed, count=count)]


def evaluate_transfer(
    reward_model: Callable[[jax.Array], jax.Array],
    config: Any,
    run: int,
    *,
    feature_kind: str | None = None,
    base_seed: int = 0,
    count: int = TRANSFER_WORLDS,
) -> list[RewardScores]:
    """Scores of a learned reward *model* on run ``run``'s transfer worlds (SPEC §2.6).

    ``reward_model`` maps a world's feature map ``[H, W, D]`` of ``feature_kind`` (default: the
    world's default kind) to its reward, ``[H, W]`` or ``[S]``; it sees nothing but the new world's
    features. Each world is scored against its own true reward; no demonstrations are involved.
    """
    scores = []
    for world in transfer_worlds(config, run, base_seed=base_seed, count=count):
        learned = reward_model(world.features(feature_kind))
        scores.append(score_reward(world.mdp, world.true_reward, learned))
    return scores


# --- the expert (SPEC §2.5) -------------------------------------------------------------------------


def sample_expert_demonstrations(
    world: GridWorld,
    num_trajectories: int,
    length: int = DEFAULT_LENGTH,
    *,
    key: Any,
    expert: str = "soft",
    random_action_prob: float = DEFAULT_RANDOM_ACTION_PROB,
) -> Demonstrations:
    """Demonstrations of a benchmark world's expert for its true reward (SPEC §2.5 protocol)."""
    policy = expert_policy(world.mdp, world.true_reward, expert=expert, random_action_prob=random_action_prob)
    return sample_demonstrations(world.mdp, policy, num_trajectories, length, key=key)


# --- one run ---------------------------------------------------------------------------------------


def world_of_seed(config: Any, seed: int) -> GridWorld:
    """The training world of ``seed``: the registered benchmark of ``config`` drawn from ``jax.random.key(seed)``."""
    return build_world(config, seed=seed)


def run_demonstrations(world: GridWorld, seed: int, num_demos: int, *, expert: str = "soft") -> Demonstrations:
    """The run's ``num_demos`` expert demonstrations of length 8, drawn from ``demonstration_key(seed)``."""
    return sample_expert_demonstrations(world, num_demos, key=demonstration_key(seed), expert=expert)


def fit_run(
    method: str,
    world: GridWorld,
    feature_kind: str,
    demos: Demonstrations,
    configs: dict[str, Any],
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
) -> tuple[Any, FitSummary]:
    """The fitted model and its summary: :func:`deepirl.methods.fit_method` on the world's problem."""
    problem = Problem(world.mdp, world.features(feature_kind), demos)
    return fit_method(method, problem, configs, checkpoint_dir=checkpoint_dir, progress=progress)


@dataclasses.dataclass(frozen=True)
class ProtocolResult:
    """Everything one protocol run produces; ``fit_seconds`` is the only field that depends on the machine."""

    world: GridWorld
    demos: Demonstrations
    model: Any
    fit_summary: FitSummary
    fit_seconds: float
    learned: jax.Array  #: the learned reward on the training world, ``[S]`` or ``[H, W]``
    train_scores: dict[str, float]  #: :meth:`RewardScores.as_dict` on the training world
    transfer_seeds: tuple[int, ...]
    transfer_scores: list[dict[str, float]]  #: one per transfer world, in seed order
    log_likelihood: float  #: of the training demonstrations under the learned reward's soft policy
    log_likelihood_mean: float  #: the same per (state, action) pair
    configs: dict[str, Any] | None = None  #: the configs the model was fitted with (after any selection)
    selection: Any = None  #: the :class:`deepirl.selection.SelectionResult` when candidates were given


def run_protocol(
    method: str,
    world: GridWorld,
    seed: int,
    feature_kind: str,
    num_demos: int,
    configs: dict[str, Any],
    *,
    expert: str = "soft",
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
    candidates: list[dict[str, Any]] | None = None,
    folds: int = 4,
    selection_progress: Any = None,
    selection_record: str | os.PathLike | None = None,
) -> ProtocolResult:
    """One run of the protocol on ``world`` (the world of ``seed``, :func:`world_of_seed`): its
    demonstrations, the fit, the scores on the training world and on the transfer worlds of
    ``run_of_seed(seed)``, the training log-likelihoods.

    ``candidates`` (override dicts of ``configs``, :mod:`deepirl.selection`): first choose among
    them by ``folds``-fold held-out log-likelihood of the demonstrations (seeded by ``seed``;
    ``selection_progress`` gets a line per candidate; the table is written to ``selection_record``
    when given, so an interrupted selection resumes), then fit the choice on all of them.
    """
    from ..saved import predict
    from ..selection import select_configs

    demos = run_demonstrations(world, seed, num_demos, expert=expert)
    fit_started = time.perf_counter()
    selection = None
    if candidates:
        problem = Problem(world.mdp, world.features(feature_kind), demos)
        selection = select_configs(method, problem, configs, candidates, folds=folds, seed=seed,
                                   progress=selection_progress, record_path=selection_record)
        configs = selection.configs
    model, summary = fit_run(method, world, feature_kind, demos, configs, checkpoint_dir=checkpoint_dir, progress=progress)
    fit_seconds = time.perf_counter() - fit_started
    learned = predict(model, world.features(feature_kind))
    train_scores = score_reward(world.mdp, world.true_reward, learned).as_dict()
    run = run_of_seed(seed)
    transfer = evaluate_transfer(lambda features: predict(model, features), world.config, run, feature_kind=feature_kind)
    # One soft value iteration for both: the mean is the sum over the pairs divided by their count,
    # exactly as held_out_log_likelihood(..., mean=True) divides it (the count is exact in float32).
    total = held_out_log_likelihood(world.mdp, learned, demos)
    return ProtocolResult(
        world=world,
        demos=demos,
        model=model,
        fit_summary=summary,
        fit_seconds=fit_seconds,
        learned=learned,
        train_scores=train_scores,
        transfer_seeds=transfer_seeds(run),
        transfer_scores=[score.as_dict() for score in transfer],
        log_likelihood=float(total),
        log_likelihood_mean=float(total / jnp.asarray(demos.num_pairs, total.dtype)),
        configs=dict(configs),
        selection=selection,
    )
