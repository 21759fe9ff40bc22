"""Sampling demonstrations from a policy, and the benchmarks' expert (SPEC §2.5).

Each trajectory starts in a state drawn from the MDP's start distribution (uniform on the
benchmarks); each step records ``(s_t, a_t)`` with ``a_t ~ π(·|s_t)`` — the *intended* action —
then draws ``s_{t+1} ~ P(·|s_t, a_t)``. The state after the last action is not recorded. All
trajectories advance together, one vectorised draw per step, from one explicit key.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .benchmarks.world import GridWorld, check_key
from .demos import Demonstrations
from .mdp import MDP, GridMDP
from .planning import _check_policy, soft_value_iteration, value_iteration

__all__ = [
    "sample_demonstrations",
    "expert_policy",
    "sample_expert_demonstrations",
    "demonstration_key",
    "DEFAULT_LENGTH",
    "DEFAULT_RANDOM_ACTION_PROB",
    "EXPERTS",
]

#: Trajectory length T = 8 ([GP11] "example paths of length 8"; [TK] ``training_sample_lengths``).
DEFAULT_LENGTH = 8
#: The paper's wording of the expert, "including 30% of random actions" ([DIRL] §4.1).
DEFAULT_RANDOM_ACTION_PROB = 0.3
#: Expert kinds: ``soft`` — the soft-optimal (MaxEnt) policy of the true reward, the toolkit's
#: protocol and the default; ``noisy_greedy`` — the greedy optimal policy taking a uniformly random
#: action with probability ``random_action_prob`` (a literal reading of [DIRL]).
EXPERTS = ("soft", "noisy_greedy")
#: ``fold_in`` index of the demonstration stream of a seed (its world uses the seed's key itself).
DEMONSTRATION_STREAM = 1


def demonstration_key(seed: int) -> jax.Array:
    """The key of a run's demonstrations: ``fold_in(jax.random.key(seed), DEMONSTRATION_STREAM)``.

    The toolkit draws the demonstrations right after building the world, continuing one seeded
    stream (SPEC §2.5). Here the world of ``seed`` is built from ``jax.random.key(seed)``
    (``make(name, seed=seed)``) and its demonstrations from this key: one seed fixes both, and
    the demonstrations never reuse the world's random numbers.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return jax.random.fold_in(jax.random.key(int(seed)), DEMONSTRATION_STREAM)


def _successor_table(mdp: MDP) -> tuple[jax.Array, jax.Array]:
    """Successors and probabilities ``[S, A, K]`` of every ``(s, a)``; traceable for grids.

    A grid's probabilities are cast back to its ``determinism`` dtype: ``to_tabular`` stores them in
    the default float dtype, and the draws must not depend on the x64 mode (d and (1 − d) / 4 are
    exact in both). Successors take the default integer dtype, that of the sampled states.
    """
    tabular = mdp.to_tabular()
    successors = tabular.successors.astype(jnp.result_type(int))
    if isinstance(mdp, GridMDP):
        return successors, tabular.probs.astype(mdp.determinism.dtype)
    return successors, tabular.probs


def _log(p: jax.Array) -> jax.Array:
    """``log p`` as float32 logits, ``log 0 = -inf`` (never sampled), without warnings.

    float32 whatever the x64 mode: the draws then depend on the key alone, not on the mode.
    """
    p = p.astype(jnp.float32)
    return jnp.where(p > 0, jnp.log(jnp.where(p > 0, p, 1.0)), -jnp.inf)


@functools.partial(jax.jit, static_argnames=("num_trajectories", "length"))
def _sample(mdp, policy, start, key, num_trajectories, length):
    successors, probs = _successor_table(mdp)
    log_policy = _log(policy)
    log_probs = _log(probs)
    start_key, steps_key = jax.random.split(key)
    first = jax.random.categorical(start_key, _log(start), shape=(num_trajectories,))

    def step(states, step_key):
        action_key, move_key = jax.random.split(step_key)
        actions = jax.random.categorical(action_key, log_policy[states])
        k = jax.random.categorical(move_key, log_probs[states, actions])
        return successors[states, actions, k], (states, actions)

    _, (states, actions) = jax.lax.scan(step, first, jax.random.split(steps_key, length))
    states, actions = states.T, actions.T  # [T, N] -> [N, T]
    # A terminal state takes no action: a trajectory ends on reaching one.
    mask = jnp.cumprod(~mdp.terminal[states], axis=1).astype(bool)
    return states.astype(jnp.int32), actions.astype(jnp.int32), mask


def sample_demonstrations(
    mdp: MDP,
    policy: jax.Array,
    num_trajectories: int,
    length: int = DEFAULT_LENGTH,
    *,
    key: Any,
    start: jax.Array | None = None,
) -> Demonstrations:
    """``num_trajectories`` trajectories of ``length`` steps from ``policy [S, A]`` (probabilities).

    Starts are drawn from ``start [S]`` (default ``mdp.start``, uniform on the benchmarks).
    Actions are the intended ones; next states follow the MDP's transitions. Same key, same
    demonstrations. Steps from a terminal state on are masked out.
    """
    check_key(key)
    for name, value in (("num_trajectories", num_trajectories), ("length", length)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    policy = jnp.asarray(policy)
    _check_policy(mdp, policy)
    start = mdp.start if start is None else jnp.asarray(start)
    if start.shape != (mdp.num_states,):
        raise ValueError(f"start must have shape ({mdp.num_states},) = [S], got {tuple(start.shape)}")
    states, actions, mask = _sample(mdp, policy, start, key, int(num_trajectories), int(length))
    return Demonstrations(states, actions, mask)


def expert_policy(
    mdp: MDP,
    reward: jax.Array,
    *,
    expert: str = "soft",
    random_action_prob: float = DEFAULT_RANDOM_ACTION_PROB,
) -> jax.Array:
    """The demonstrator's policy ``[S, A]`` for ``reward [S]`` (see :data:`EXPERTS`).

    ``soft``: ``π(a|s) = exp(Q(s, a) − V(s))`` from soft value iteration at temperature 1 (SPEC §2.5),
    so the reward's magnitude sets how optimal the expert is. ``noisy_greedy``:
    ``(1 − ε) · greedy + ε · uniform`` with ``ε = random_action_prob`` (greedy ties to the lowest
    action); ``random_action_prob`` is ignored by the soft expert.
    """
    if expert == "soft":
        return soft_value_iteration(mdp, reward).policy
    if expert == "noisy_greedy":
        if not 0.0 <= float(random_action_prob) <= 1.0:
            raise ValueError(f"random_action_prob must lie in [0, 1], got {random_action_prob}")
        greedy = value_iteration(mdp, reward).policy
        return (1.0 - random_action_prob) * greedy + random_action_prob / mdp.num_actions
    raise ValueError(f"unknown expert {expert!r}; experts: {', '.join(EXPERTS)}")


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
