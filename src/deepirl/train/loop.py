"""The host loop of Algorithm 1: :func:`fit` one problem, :func:`fit_many` several of one shape at once.

Iterations run in jitted chunks (:func:`~deepirl.train.step.run_steps`), the rounds of the host loop
both trainers share (:mod:`deepirl.host_loop`): after each chunk the same code for both records the
history, stops a run that diverged, reports progress, checks early stopping and (``fit``) writes
checkpoints. Several random initialisations train side by side
under ``jax.vmap``, each once per input penalty warmup (:func:`~deepirl.train.step.members`), and the
best (highest final objective) is kept.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import DivergedError, InputError, NotConvergedWarning
from ..host_loop import run_rounds, stalled
from ..mdp import MDP
from ..problem import Problem
from ..progress import FitProgress
from ..rewards import RewardModel
from .run_checkpoints import model_fingerprint, read_run_checkpoint, run_fingerprint, write_run_checkpoint
from .configs import ModelConfig, OptimiserConfig, TrainConfig
from .step import RECORDED, StepData, StepSettings, TrainState, initial_keys, members, run_steps, start_run, step_settings

__all__ = ["FitResult", "fit", "fit_many"]


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A trained model and how it got there.

    ``model`` holds the best parameters seen (highest objective) of the best member (a restart
    with one of the warmups); ``history`` has per-iteration ``objective`` and ``log_likelihood`` of
    that member; ``stopped_early`` says
    whether early stopping ended the run before ``iterations``.
    """

    model: RewardModel
    objective: float
    log_likelihood: float
    iterations: int
    stopped_early: bool
    seconds: float
    history: dict[str, list[float]]
    all_objectives: tuple[float, ...]  # best objective of every member (restart r, warmup w at r·W + w)
    solver_converged: bool  # every soft VI / visitation solve met its tolerance
    unconverged_iterations: int = 0  # iterations whose solves stopped at max_iter
    resumed_from: int = 0  # iterations restored from a checkpoint (0: a fresh run)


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

    Args:
        problem: the :class:`~deepirl.Problem` (MDP, features, demonstrations) to learn from.
        model: a :class:`ModelConfig`, or a builder ``(features, *, key) -> eqx.Module`` whose module maps
            ``problem.features`` to rewards ``[S]`` (or ``features.shape[:-1]``).
        optimiser: the optimiser and the weight-decay prior.
        config: iterations, objective, early stopping, restarts, solver tolerances, chunk and seed.
        checkpoint_dir: the directory to save the run's state in and resume it from; None: no checkpoints.
        progress: True shows progress on stderr, False hides it, None shows it on a terminal only.

    Returns:
        The :class:`FitResult`: ``model`` (the winning member's best parameters), ``objective`` (its highest
        ``L_D`` per ``config.objective`` plus ``L_θ``), ``log_likelihood`` (``L_D`` summed over the pairs, at
        the recorded iteration of highest objective), ``iterations`` (the length of ``history``, restored included),
        ``stopped_early``, ``seconds`` (this call's training loop), ``history`` (the winner's per-iteration
        ``objective``, ``log_likelihood`` and ``sweeps`` lists), ``all_objectives`` (every member's best),
        ``solver_converged``, ``unconverged_iterations`` and ``resumed_from``.

    Raises:
        InputError: a builder that returns no callable Equinox module with trainable arrays, or one whose
            rewards have the wrong shape; ``layer_decay`` not matching the model; a ``checkpoint_dir`` holding
            a damaged checkpoint or another run's (other settings or data).
        DivergedError: the solves diverged.
    """
    build = model.build if isinstance(model, ModelConfig) else model
    state, data = start_run(problem, build, optimiser, config, config.seed)
    batched = members(optimiser, config) > 1

    directory = None if checkpoint_dir is None else Path(checkpoint_dir)
    history: dict[str, list] = {name: [] for name in RECORDED}
    checkpoint = None
    if directory is not None:
        template = build(problem.features, key=initial_keys(config.seed, config.restarts)[0])
        fingerprint = run_fingerprint(problem, model_fingerprint(model, template), optimiser, config)
        restored = read_run_checkpoint(directory, state, fingerprint)
        if restored is not None:
            state, history = restored
        checkpoint = functools.partial(write_run_checkpoint, directory, fingerprint=fingerprint)
    resumed_from = len(history["objective"])

    # fit_many's host loop, on one problem without the world axis: fit_many's compiled step on a batch
    # of one world rounds differently and runs slower, so fit keeps its own program.
    state, stopped_early, seconds = _train(
        state, data, step_settings(optimiser, config), config, [history], [_DivergenceLimits.of(problem.mdp, config)],
        worlds=False, batched=batched, progress=progress, checkpoint=checkpoint,
    )
    result = _result(data.frozen, state, history, batched, bool(stopped_early[0]), seconds)
    result = dataclasses.replace(result, resumed_from=resumed_from)
    _warn_unconverged(result, config, "fit")
    return result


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
    starts = [start_run(problem, build, optimiser, config, seed) for problem, seed in zip(problems, seeds)]
    state = _stack([s for s, _ in starts], "initial state")
    data = _stack([d for _, d in starts], "data")
    count = len(problems)
    histories = [{name: [] for name in RECORDED} for _ in range(count)]
    limits = [_DivergenceLimits.of(problem.mdp, config) for problem in problems]
    batched = members(optimiser, config) > 1
    state, stopped_early, seconds = _train(
        state, data, step_settings(optimiser, config), config, histories, limits,
        worlds=True, batched=batched, progress=progress, where=lambda w: f"fit_many, problem {w}",
    )
    seconds /= count
    pick = lambda tree, w: jax.tree.map(lambda x: x[w], tree)  # noqa: E731
    results = [
        _result(pick(data.frozen, w), pick(state, w), histories[w], batched, bool(stopped_early[w]), seconds)
        for w in range(count)
    ]
    for w, result in enumerate(results):
        _warn_unconverged(result, config, f"fit_many, problem {w}")
    return results


# --- the rounds: chunks of iterations -------------------------------------------------------------------


def _train(
    state: TrainState,
    data: StepData,
    settings: StepSettings,
    config: TrainConfig,
    histories: list[dict[str, list]],
    limits: list[_DivergenceLimits],
    *,
    worlds: bool,
    batched: bool,
    progress: bool | None,
    checkpoint: Callable[[TrainState, dict[str, list]], None] | None = None,
    where: Callable[[int], str] | None = None,
) -> tuple[TrainState, np.ndarray, float]:
    """Chunks of steps until every problem has run its iterations or stopped early (the host loop,
    :func:`~deepirl.host_loop.run_rounds`, with :class:`_Chunks` as its rounds).

    Returns the final state, ``stopped_early [W]`` and the seconds it took.

    ``worlds``: state and data have a leading axis of ``len(histories)`` problems (fit_many); else one
    problem without it (fit); ``batched``: the state has a members axis inside (restarts and warmups).
    Each problem's history grows by the iterations it ran, up to
    ``config.iterations`` (a history restored from a checkpoint counts); a problem that stopped keeps
    its state while the others go on. A solve that ran away raises :class:`DivergedError`, prefixed
    with ``where(problem)`` when given. ``checkpoint(state, history)`` (one problem only) is called
    every ``config.checkpoint_every`` iterations and at the end.
    """
    assert worlds or len(histories) == 1, "without a world axis the loop runs one problem"
    assert checkpoint is None or len(histories) == 1, "checkpoints are written for one problem"
    chunks = _Chunks(state, data, settings, config, histories, limits, worlds=worlds, batched=batched,
                     bar=FitProgress(len(histories) * config.iterations, progress), checkpoint=checkpoint, where=where)
    start = time.perf_counter()
    run_rounds(chunks, save_every=None if checkpoint is None else config.checkpoint_every)
    chunks.bar.close()
    return chunks.state, chunks.stopped_early, time.perf_counter() - start


class _Chunks:
    """DeepIRL's rounds (:class:`~deepirl.host_loop.Rounds`): one jitted chunk of ``config.chunk``
    iterations of every active problem, its records appended to their histories, then their checks."""

    def __init__(self, state, data, settings, config, histories, limits, *, worlds, batched, bar, checkpoint, where):
        self.state, self.data, self.settings, self.config = state, data, settings, config
        self.histories, self.limits, self.worlds, self.batched = histories, limits, worlds, batched
        self.bar, self.checkpoint, self.where = bar, checkpoint, where
        self.chunk = min(config.chunk, config.iterations)
        self.active = np.asarray([len(h["objective"]) < config.iterations for h in histories])
        self.stopped_early = np.zeros(len(histories), bool)

    def finished(self) -> bool:
        return not self.active.any()

    def run_round(self) -> int:
        histories = self.histories
        mask = jnp.asarray(self.active) if self.worlds else None
        # Active problems have all run every chunk so far (a checkpoint resumes one problem), so they
        # share the iteration count the chunk starts at.
        lengths = {len(histories[w]["objective"]) for w in np.flatnonzero(self.active)}
        assert len(lengths) == 1, "the active problems of one loop have run the same iterations"
        first = lengths.pop()
        self.state, records = run_steps(self.state, self.data, mask, self.settings, self.chunk, self.batched,
                                        self.worlds, jnp.asarray(first, jnp.int32))
        host = {name: np.asarray(getattr(records, name)) for name in RECORDED}  # [chunk, (W), (R)]
        done = 0
        for w in np.flatnonzero(self.active):
            done += self._record(w, host)
        self.bar.update(
            sum(len(h["objective"]) for h in histories),
            float(np.mean([np.max(h["objective"][-1]) for h in histories])),
            float(np.mean([np.max(h["log_likelihood"][-1]) for h in histories])),
        )
        return done

    def _record(self, w: int, host: dict[str, np.ndarray]) -> int:
        """Append problem ``w``'s iterations of the chunk to its history, check them, and decide whether it
        goes on; returns how many iterations it recorded."""
        history, config = self.histories[w], self.config
        take = min(self.chunk, config.iterations - len(history["objective"]))
        first = len(history["objective"])
        for name in RECORDED:
            history[name].extend((host[name][:take, w] if self.worlds else host[name][:take]).tolist())
        try:
            _check_divergence(history, first, self.limits[w])
        except DivergedError as error:
            if self.where is None:
                raise
            raise DivergedError(f"{self.where(w)}: {error}") from None
        if len(history["objective"]) >= config.iterations:
            self.active[w] = False
        elif config.patience and stalled(history["objective"], config.patience, config.min_improvement):
            self.active[w], self.stopped_early[w] = False, True
        return take

    def save(self) -> None:
        self.checkpoint(self.state, self.histories[0])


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
