"""The goal-conditioned likelihood of a step's goals, its optimiser step, and the best constant cost.

A step's arrays (:func:`deepirl.navigation.batches.goal_batch_arrays`) hold a batch of goals drawn
across maps and the distinct maps they lie on. The network's forward pass runs once per map
(``[M, H, W, C] -> [M, H, W]`` costs), the reward is ``r = -c``, and each goal gets one
goal-conditioned solve: the log-likelihood of the paths that end there depends on them only through
two count maps (:func:`deepirl.navigation.path_likelihood.goal_log_likelihood`). The objective is the
negative log-likelihood per move of the step plus the weight-decay prior ``lambda/2 |w|^2``; its
gradient with respect to the reward is ``-(left + w)`` (``mu_D - E[mu]`` for ``gamma = 1``),
back-propagated through the network by JAX. The best constant cost (one number fitted on the
training paths) is the yardstick every report stands beside.

With a ``mesh`` (:mod:`deepirl.navigation.devices`) a step's goals and maps are split over its devices
under ``jax.shard_map``: each device runs the network on its share of the maps, the costs are
all-gathered, each device solves its own goals, and the log-likelihood and its gradient are summed
across devices by an explicit ``psum``.
Without one (the default) the step is the single-device program it always was.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from ..errors import DivergedError
from ..mdp import float_dtype
from .batches import PreparedMap, count_goals, goal_batch_arrays, goal_batches
from .config import NavigationConfig, starts_from_wandering
from .devices import GOAL_AXIS, GOAL_KEYS, place_step, step_goals
from .minimise import brent_minimum
from ..penalties import weight_decay_penalty
from .network import CostNetwork
from ..planning.goal.grid_policy import LikelihoodStatus
from ..planning.goal.grid_values import check_solution, wander_values
from .path_likelihood import goal_log_likelihood_and_status

__all__ = ["train_step", "negative_log_likelihood", "SolveTally", "tally_solves", "ConstantCost", "best_constant_cost"]


def _skipped_goal(reward: jax.Array) -> tuple[jax.Array, LikelihoodStatus]:
    """What an inactive (padding) goal contributes: nothing, and a solve that needed no sweep."""
    return jnp.zeros((), reward.dtype), LikelihoodStatus(jnp.asarray(True), jnp.asarray(False), jnp.asarray(0, jnp.int32))


def _wander_starts(rewards: jax.Array, valid: jax.Array, used: jax.Array, settings: dict[str, Any],
                   mode: str) -> jax.Array:
    """Each map slot's goal-free values (``[M, H, W]``), the start of its goals' solves. Constants to
    the gradient: the solves reach the same values from any start. Under ``lax.map`` a slot no active
    goal uses (``used`` False: padding, or on several devices another device's map) is not solved
    and starts nothing (``-inf``: a cold start)."""
    keys = ("connectivity", "discount", "tol", "max_iter", "solver")

    def one(reward, valid):
        return wander_values(jax.lax.stop_gradient(reward), valid, **{key: settings[key] for key in keys}).values

    def one_if_used(args):
        reward, valid, is_used = args
        return jax.lax.cond(is_used, lambda: one(reward, valid), lambda: jnp.full(reward.shape, -jnp.inf, reward.dtype))

    if mode == "vmap":
        return jax.vmap(one)(rewards, valid)
    return jax.lax.map(one_if_used, (rewards, valid, used))


def _batch_log_likelihood(network: CostNetwork, arrays: dict[str, jax.Array], settings: dict[str, Any], mode: str):
    """Summed log-likelihood of a batch's goals and the solves' status: the network runs once per map
    slot, then one solve per goal, side by side under ``vmap`` or one after another under ``lax.map``
    (:attr:`NavigationConfig.goal_solves`), where an inactive padding goal costs no solve. With
    ``settings["solve_start"]`` resolved to wander (:func:`~deepirl.navigation.config.starts_from_wandering`)
    each map's goal-free values are solved once first and start every solve of its goals
    (:func:`~deepirl.planning.goal.grid_values.wander_values`)."""
    settings = dict(settings)
    wander = starts_from_wandering(settings, max(arrays["valid"].shape[1:]))
    del settings["solve_start"]
    rewards = -network(arrays["features"], arrays["valid"])
    goals = (arrays["goal_map"], arrays["goal_cell"], arrays["left"], arrays["entered"], arrays["active"])
    used = jnp.zeros(rewards.shape[0], bool).at[arrays["goal_map"]].max(arrays["active"])
    starts = _wander_starts(rewards, arrays["valid"], used, settings, mode) if wander else None

    def solve(m, g, left, entered, active):
        reward, valid = rewards[m], arrays["valid"][m]
        start = None if starts is None else starts[m]
        ll, status = goal_log_likelihood_and_status(reward, valid, g, left, entered, start=start, **settings)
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
    return nll + decay * weight_decay_penalty(network), (nll, status)


def _sharded_log_likelihood(params, static, arrays, settings, mode, mesh, gradient: bool):
    """``(summed log-likelihood, its gradient with respect to params or None, status)`` of a step whose
    goal rows and map slots are split over ``mesh`` (:func:`~deepirl.navigation.devices.place_step`).

    Each device runs the network on its share of the step's maps — the network is as costly as the
    solves on 64x64 maps, so running it on every map on every device ate the second device's gain —
    and the costs are all-gathered, since a device's goals may lie on any map (the gradient sends each
    map's cost cotangent back to the device that computed it). Each device then solves its own goals
    one after another (``mode``), and the log-likelihood and the gradient are ``psum``-ed: the
    single-device result up to the order of the sums. The status is gathered onto every device
    (replicated), so every process, on every host, can read it."""
    goals = {key: arrays[key] for key in GOAL_KEYS}

    def local(params, features, valid_local, valid, goals):
        def log_likelihood(p):
            costs = jax.lax.all_gather(eqx.combine(p, static)(features, valid_local), GOAL_AXIS, tiled=True)
            step = {"features": features, "valid": valid, **goals}
            return _batch_log_likelihood(lambda *_: costs, step, settings, mode)  # the costs, already computed

        if gradient:
            (ll, status), grads = jax.value_and_grad(log_likelihood, has_aux=True)(params)
            grads = jax.lax.psum(grads, GOAL_AXIS)
        else:
            (ll, status), grads = log_likelihood(params), None
        status = jax.tree_util.tree_map(lambda x: jax.lax.all_gather(x, GOAL_AXIS, tiled=True), status)
        return jax.lax.psum(ll, GOAL_AXIS), grads, status

    whole, split = PartitionSpec(), PartitionSpec(GOAL_AXIS)
    # check_vma off: the planner's custom VJP and lax.cond do not carry the varying-axis annotations;
    # every replicated output is an explicit psum or all_gather, so nothing relies on the check.
    run = jax.shard_map(local, mesh=mesh, in_specs=(whole, split, split, whole, split), out_specs=(whole, whole, whole),
                        check_vma=False)
    # valid twice: each device's own map slots for the network, every slot for the solves.
    return run(params, arrays["features"], arrays["valid"], arrays["valid"], goals)


def _sharded_step_gradient(params, static, arrays, settings, mode, mesh, decay):
    """``(NLL per move, its gradient plus the weight decay's, status)`` on ``mesh`` (:func:`_objective`'s
    value and gradient, the log-likelihood part summed over devices)."""
    ll, ll_grads, status = _sharded_log_likelihood(params, static, arrays, settings, mode, mesh, gradient=True)
    scale = 1.0 / jnp.maximum(arrays["moves"], 1.0)
    decay_grads = jax.grad(lambda p: decay * weight_decay_penalty(eqx.combine(p, static)))(params)
    grads = jax.tree_util.tree_map(lambda g, d: -g * scale + d, ll_grads, decay_grads)
    return -ll * scale, grads, status


@eqx.filter_jit
def train_step(params, static, opt_state, arrays, optimiser, settings, mode, decay, mesh=None):
    """One optimiser step on a batch of goals (:func:`goal_batch_arrays`): ``(params, opt_state, NLL
    per move, the solves' status)``. ``mode`` is :meth:`NavigationConfig.goal_solve_mode`, ``decay``
    the weight decay, ``mesh`` None (one device) or the mesh a step's goals are split over
    (:func:`~deepirl.navigation.devices.place_step`); one compiled program per bucket shape, goal count,
    map count and mesh."""
    if mesh is None:
        (_, (nll, status)), grads = jax.value_and_grad(_objective, has_aux=True)(params, static, arrays, settings, mode, decay)
    else:
        nll, grads, status = _sharded_step_gradient(params, static, arrays, settings, mode, mesh, decay)
    updates, opt_state = optimiser.update(grads, opt_state, params)
    return eqx.apply_updates(params, updates), opt_state, nll, status


@eqx.filter_jit
def _evaluate_batch(network, arrays, settings, mode, mesh=None):
    if mesh is None:
        return _batch_log_likelihood(network, arrays, settings, mode)
    params, static = eqx.partition(network, eqx.is_array)
    ll, _, status = _sharded_log_likelihood(params, static, arrays, settings, mode, mesh, gradient=False)
    return ll, status


class SolveTally(NamedTuple):
    """How a pass's solves ended: ``solves`` run, ``capped`` at ``max_iter`` before their tolerance."""

    solves: int
    capped: int


def tally_solves(status: LikelihoodStatus, active: np.ndarray, where: str) -> SolveTally:
    check_solution(np.asarray(status.converged)[active], np.asarray(status.diverged)[active], where)
    return SolveTally(int(active.sum()), int((~np.asarray(status.converged)[active]).sum()))


def negative_log_likelihood(
    network: Any, prepared: Sequence[PreparedMap], config: NavigationConfig, *, batch: int | None = None,
    tally: bool = False, mesh: Mesh | None = None,
) -> tuple[float, int, bool] | tuple[float, int, SolveTally]:
    """``(NLL per move, moves, converged)`` of the paths of ``prepared`` under ``network`` (a cost
    network or :class:`ConstantCost`); with ``tally=True`` the last is the :class:`SolveTally`.
    With ``mesh`` each batch's goals are split over its devices (:mod:`deepirl.navigation.devices`).
    Solves that diverge raise :class:`~deepirl.DivergedError`."""
    settings = config.solver_settings()
    dtype = float_dtype()
    size = batch or config.goals_per_step(count_goals(prepared))
    total, moves, solves, capped = 0.0, 0, 0, 0
    for refs in goal_batches(prepared, size, None):
        arrays = goal_batch_arrays(prepared, refs, step_goals(size, mesh), dtype)
        ll, status = _evaluate_batch(network, place_step(arrays, mesh), settings, config.goal_solve_mode(), mesh)
        counted = tally_solves(status, arrays["active"], "a held-out solve")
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


def _search_sample(prepared: Sequence[PreparedMap], max_paths: int, max_moves: int, seed: int) -> list[PreparedMap]:
    """Whole maps, in an order drawn from ``seed``, until they hold ``max_paths`` paths or ``max_moves``
    moves (all if fewer)."""
    order = np.random.default_rng(seed).permutation(len(prepared))
    chosen, paths, moves = [], 0, 0
    for index in order:
        if paths >= max_paths or moves >= max_moves:
            break
        chosen.append(prepared[index])
        paths += sum(goal.paths for goal in prepared[index].goals)
        moves += sum(goal.moves for goal in prepared[index].goals)
    return chosen


def best_constant_cost(prepared: Sequence[PreparedMap], config: NavigationConfig, *, low: float = 0.05,
                       high: float = 100.0, evaluations: int = 16, log_tol: float = 0.005,
                       search_tol: float = 1e-2, max_paths: int = 128, max_moves: int = 4096,
                       on_evaluation: Callable[[int, int, float | None], None] | None = None,
                       mesh: Mesh | None = None) -> tuple[float, float]:
    """``(c, NLL per move)``: the constant cost of least NLL on ``prepared``'s paths, and its NLL on all
    of them. Brent's method over ``log c`` in ``[low, high]`` (:func:`~deepirl.navigation.minimise.brent_minimum`:
    the NLL of a constant cost is smooth in ``c``, so parabolic steps locate it to ``log_tol`` — 0.5 %
    of ``c`` — in about 10 evaluations, at most ``evaluations``; the golden-section search before it
    took 16 to reach 0.4 %), on whole maps holding at least ``max_paths`` paths or ``max_moves``
    moves (drawn by ``config.seed``). One constant is well determined by a hundred paths of a few
    dozen moves — what pins it down is the moves, each a term of the log-likelihood — and the search
    then costs a fraction of an epoch on large datasets; on large maps, whose paths have hundreds of
    moves, the moves' bound keeps the sample to about ten paths (each of whose solves covers the
    whole map) instead of a hundred. ``on_evaluation(k, n, best cost so far)`` is called after
    each evaluation (the progress line; ``n`` is the most there can be, and the last call has ``k ==
    n``). ``mesh``: the devices each evaluation's goals are split over (:func:`negative_log_likelihood`).

    The candidates' value solves stop at ``search_tol`` (or ``config.tol`` if looser), the cost found
    is then evaluated once at ``config.tol``: at 256x256 a solve to 1e-2 takes half the time of one to
    1e-4, and moves the NLL per move by 1e-4 — by an amount that varies smoothly with ``c`` (3e-4 per
    unit of ``log c``), so the minimum moves by 0.03 % of ``c``, far below ``log_tol``."""
    sample = _search_sample(prepared, max_paths, max_moves, config.seed)
    searching = dataclasses.replace(config, tol=max(config.tol, search_tol))
    done = {"count": 0, "best": (math.inf, None), "total": evaluations + 1}

    def nll(log_cost: float, maps: Sequence[PreparedMap] = sample, settings: NavigationConfig = searching) -> float:
        cost = ConstantCost(jnp.asarray(math.exp(log_cost), float_dtype()))
        try:
            value = negative_log_likelihood(cost, maps, settings, mesh=mesh)[0]
        except DivergedError:  # discount 1 and a cost below the moves' entropy: no finite likelihood
            value = math.inf
        done["count"] += 1
        if value < done["best"][0]:
            done["best"] = (value, math.exp(log_cost))
        if on_evaluation is not None:
            on_evaluation(done["count"], done["total"], done["best"][1])
        return value

    best, _, count = brent_minimum(nll, math.log(low), math.log(high), xtol=log_tol, max_evaluations=evaluations)
    done["total"] = count + 1  # the progress line's total: the search's evaluations, and this one
    return math.exp(best), nll(best, prepared, config)


# --- the fit -----------------------------------------------------------------------------------------------
