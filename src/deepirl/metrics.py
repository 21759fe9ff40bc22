"""Scoring a learned reward against the truth (SPEC §5), and the protocol's aggregation (SPEC §2.6).

The transfer worlds of a run live with the rest of the protocol, in :mod:`deepirl.paper.protocol`.

Two *test models* (SPEC §5): ``standard`` — greedy policies from hard value iteration, ties to the
lowest action (``stay``), the model of every published EVD plot; ``soft`` — the soft-optimal
(MaxEnt) policies of soft value iteration. Either way the policy optimal for the learned reward is
evaluated exactly (policy evaluation to 1e-10) under the *true* reward, from a uniform start.

Rewards may be given as ``[S]`` or, on a grid, as ``[H, W]`` maps (row-major).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .demos import Demonstrations
from .errors import InputError
from .mdp import MDP
from .grid import GridMDP
from .planning import policy_evaluation, soft_value_iteration, value_iteration

__all__ = [
    "TEST_MODELS",
    "RewardScores",
    "optimal_policy",
    "policy_value",
    "expected_value_difference",
    "misprediction_rate",
    "reward_correlation",
    "held_out_log_likelihood",
    "score_reward",
    "protocol_summary",
]

TEST_MODELS = ("standard", "soft")


def _state_reward(mdp: MDP, reward: Any, name: str) -> jax.Array:
    """``reward`` as ``[S]``; a grid also accepts an ``[H, W]`` (or ``[H, W, 1]``) map."""
    reward = jnp.asarray(reward)
    if isinstance(mdp, GridMDP) and reward.shape in ((mdp.height, mdp.width), (mdp.height, mdp.width, 1)):
        return reward.reshape(-1)
    if reward.shape != (mdp.num_states,):
        grid = f" or ({mdp.height}, {mdp.width})" if isinstance(mdp, GridMDP) else ""
        raise InputError(f"{name} must have shape ({mdp.num_states},){grid}, got {tuple(reward.shape)}")
    return reward


def _check_model(model: str) -> None:
    if model not in TEST_MODELS:
        raise InputError(f"unknown test model {model!r}; models: {', '.join(TEST_MODELS)}")


def optimal_policy(mdp: MDP, reward: Any, *, model: str = "standard") -> jax.Array:
    """The test model's optimal policy ``[S, A]`` for ``reward``: greedy one-hot, or soft."""
    _check_model(model)
    reward = _state_reward(mdp, reward, "reward")
    if model == "standard":
        return value_iteration(mdp, reward).policy
    return soft_value_iteration(mdp, reward).policy


def policy_value(mdp: MDP, reward: Any, policy: jax.Array) -> jax.Array:
    """Expected discounted return of ``policy`` under ``reward`` from a uniform start: ``mean_s V^π(s)``."""
    return jnp.mean(policy_evaluation(mdp, _state_reward(mdp, reward, "reward"), policy))


def _value_difference(mdp, true_reward, optimal, learned) -> jax.Array:
    return policy_value(mdp, true_reward, optimal) - policy_value(mdp, true_reward, learned)


def expected_value_difference(mdp: MDP, true_reward: Any, learned_reward: Any, *, model: str = "standard") -> jax.Array:
    """EVD (SPEC §5.1): ``(1/|S|) Σ_s [V^{π*}(s) − V^{π̂}(s)]`` under the true reward.

    ``π*`` and ``π̂`` are the test model's optimal policies for the true and the learned reward.
    ``model="standard"`` (greedy policies) is the published metric; ``"soft"`` the toolkit's
    linear-MDP variant. A learned reward equal to the true one scores exactly 0.

    Args:
        mdp: the MDP both rewards are for; its ``start`` is not used (the mean is over all states).
        true_reward: the true reward ``[S]`` (on a grid also a map ``[H, W]`` or ``[H, W, 1]``), finite.
        learned_reward: the learned reward, in the same layouts; only its optimal policy matters.
        model: ``"standard"`` (greedy policies of value iteration) or ``"soft"`` (soft value iteration's).

    Returns:
        A scalar JAX array: the mean over states of the two policies' value difference, both evaluated
        exactly (policy evaluation to 1e-10, relative) under ``true_reward``; terminal states count as 0.

    Raises:
        InputError: a reward of another shape or (when concrete) not finite, or an unknown ``model``.
    """
    true_reward = _state_reward(mdp, true_reward, "true_reward")
    optimal = optimal_policy(mdp, true_reward, model=model)
    learned = optimal_policy(mdp, _state_reward(mdp, learned_reward, "learned_reward"), model=model)
    return _value_difference(mdp, true_reward, optimal, learned)


def _misprediction(optimal: jax.Array, learned: jax.Array) -> jax.Array:
    """(1/|S|) Σ_s (1 − Σ_a π*π̂) minus the same for π* against itself (0 for one-hot policies)."""
    disagreement = 1.0 - jnp.sum(optimal * learned, axis=1)
    baseline = 1.0 - jnp.sum(optimal * optimal, axis=1)
    return jnp.mean(disagreement - baseline)


def misprediction_rate(mdp: MDP, true_reward: Any, learned_reward: Any, *, model: str = "standard") -> jax.Array:
    """Misprediction (SPEC §5.2): the fraction of states whose greedy actions differ (standard), or
    its soft analogue ``(1/|S|) Σ_s (1 − Σ_a π*(a|s) π̂(a|s))`` less the same for ``π*`` vs itself."""
    optimal = optimal_policy(mdp, true_reward, model=model)
    learned = optimal_policy(mdp, learned_reward, model=model)
    return _misprediction(optimal, learned)


def reward_correlation(true_reward: Any, learned_reward: Any) -> jax.Array:
    """Pearson correlation of two rewards over states (any matching shapes); NaN if either is constant.

    Insensitive to the shift and positive scale that MaxEnt IRL cannot identify.
    """
    x = jnp.ravel(jnp.asarray(true_reward))
    y = jnp.ravel(jnp.asarray(learned_reward))
    if x.shape != y.shape:
        raise InputError(f"rewards must have the same number of states, got {x.shape[0]} and {y.shape[0]}")
    x = x - jnp.mean(x)
    y = y - jnp.mean(y)
    norm = jnp.sqrt(jnp.sum(x * x) * jnp.sum(y * y))
    return jnp.where(norm > 0, jnp.sum(x * y) / jnp.where(norm > 0, norm, 1.0), jnp.nan)


def held_out_log_likelihood(mdp: MDP, learned_reward: Any, demos: Demonstrations, *, mean: bool = False) -> jax.Array:
    """``Σ_{i,t} log π̂(a_it | s_it)`` of (held-out) demonstrations under the learned reward's soft policy.

    ``π̂`` is the soft-optimal policy (SPEC §4.1), the MaxEnt model of the demonstrator; with
    ``mean=True`` the sum is divided by the number of (state, action) pairs.
    """
    demos.validate(mdp)
    log_policy = soft_value_iteration(mdp, _state_reward(mdp, learned_reward, "learned_reward")).log_policy
    pairs = demos.state_action_counts(mdp.num_states, mdp.num_actions, log_policy.dtype)
    # A pair the policy gives probability 0 makes the likelihood -inf; a zero count contributes 0.
    total = jnp.sum(jnp.where(pairs > 0, pairs * log_policy, 0.0))
    return total / jnp.sum(pairs) if mean else total


class RewardScores(eqx.Module):
    """All scores of one learned reward (SPEC §5): EVD and misprediction per test model, correlation."""

    evd: jax.Array
    evd_soft: jax.Array
    misprediction: jax.Array
    misprediction_soft: jax.Array
    correlation: jax.Array

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in ("evd", "evd_soft", "misprediction", "misprediction_soft", "correlation")}


def score_reward(mdp: MDP, true_reward: Any, learned_reward: Any) -> RewardScores:
    """Every score of :class:`RewardScores`, solving each test model once per reward."""
    true_reward = _state_reward(mdp, true_reward, "true_reward")
    learned_reward = _state_reward(mdp, learned_reward, "learned_reward")
    policies = {
        model: (optimal_policy(mdp, true_reward, model=model), optimal_policy(mdp, learned_reward, model=model))
        for model in TEST_MODELS
    }
    return RewardScores(
        evd=_value_difference(mdp, true_reward, *policies["standard"]),
        evd_soft=_value_difference(mdp, true_reward, *policies["soft"]),
        misprediction=_misprediction(*policies["standard"]),
        misprediction_soft=_misprediction(*policies["soft"]),
        correlation=reward_correlation(true_reward, learned_reward),
    )


# --- the protocol's aggregation (SPEC §2.6) -------------------------------------------------------


def protocol_summary(training_evd: Any, transfer_evd: Any) -> dict[str, float]:
    """Mean and standard error as the published plots aggregate them (SPEC §2.6).

    ``training_evd``: one value per run; ``transfer_evd``: one value per (run, transfer world) pair.
    Training s.e. is ``std (n − 1) / √runs``; transfer s.e. is ``√(mean squared deviation) / √pairs``.
    """
    training = np.asarray(training_evd, dtype=np.float64).ravel()
    transfer = np.asarray(transfer_evd, dtype=np.float64).ravel()
    if training.size < 2 or transfer.size < 1:
        raise InputError(f"need at least 2 runs and 1 transfer pair, got {training.size} and {transfer.size}")
    return {
        "training_mean": float(training.mean()),
        "training_se": float(training.std(ddof=1) / np.sqrt(training.size)),
        "transfer_mean": float(transfer.mean()),
        "transfer_se": float(transfer.std(ddof=0) / np.sqrt(transfer.size)),
    }
