"""Sampling demonstrations from a policy, and the expert's policy (SPEC §2.5).

The benchmarks' expert demonstrations (``sample_expert_demonstrations``) are part of the protocol,
:mod:`deepirl.paper.protocol`, which builds them from this module's parts.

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

from .validation import check_key
from .demos import Demonstrations
from .errors import InputError
from .mdp import MDP
from .grid import GridMDP
from .planning import soft_value_iteration, value_iteration
from .planning.common import check_policy

__all__ = [
    "sample_demonstrations",
    "expert_policy",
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
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    return jax.random.fold_in(jax.random.key(int(seed)), DEMONSTRATION_STREAM)


def _transitions(mdp: MDP, states: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Successors and probabilities ``[N, K]`` of the pairs being sampled (:meth:`MDP.transitions`).

    A grid's probabilities are cast back to its ``determinism`` dtype: the MDP gives them in the
    default float dtype, and the draws must not depend on the x64 mode (d and (1 − d) / 4 are
    exact in both). Successors take the dtype of the sampled states.
    """
    successors, probs = mdp.transitions(states, actions)
    if isinstance(mdp, GridMDP):
        probs = probs.astype(mdp.determinism.dtype)
    return successors.astype(states.dtype), probs


def _log(p: jax.Array) -> jax.Array:
    """``log p`` as float32 logits, ``log 0 = -inf`` (never sampled), without warnings.

    float32 whatever the x64 mode: the draws then depend on the key alone, not on the mode.
    """
    p = p.astype(jnp.float32)
    return jnp.where(p > 0, jnp.log(jnp.where(p > 0, p, 1.0)), -jnp.inf)


#: Start states are drawn by Gumbel-max (``jax.random.categorical``) while ``N · S`` is at most this;
#: above it, by inverse CDF (see :func:`_draw_starts`).
GUMBEL_MAX_DRAWS = 2**24


def _draw_starts(key: jax.Array, start: jax.Array, num_trajectories: int) -> jax.Array:
    """``num_trajectories`` states drawn from the distribution ``start [S]``.

    Gumbel-max draws one noise value per (trajectory, state): 64 trajectories on a million-state
    map would hold 64 M of them (about 1 GB with its temporaries). Up to :data:`GUMBEL_MAX_DRAWS`
    it is used — every benchmark world, so their demonstrations stay as they are — and above it one
    uniform per trajectory is looked up in the cumulative distribution (exact up to float32
    rounding of the cumulative sums; a state of probability 0 is never drawn).
    """
    if num_trajectories * start.shape[0] <= GUMBEL_MAX_DRAWS:
        return jax.random.categorical(key, _log(start), shape=(num_trajectories,))
    return _inverse_cdf_draws(key, start, num_trajectories)


def _inverse_cdf_draws(key: jax.Array, start: jax.Array, num_trajectories: int) -> jax.Array:
    """``num_trajectories`` states from ``start [S]``: one uniform each, looked up in the CDF."""
    num_states = start.shape[0]
    weights = start.astype(jnp.float32)
    cumulative = jnp.cumsum(weights)
    uniform = jax.random.uniform(key, (num_trajectories,), jnp.float32)
    drawn = jnp.searchsorted(cumulative, uniform * cumulative[-1], side="right")
    # Rounding can put u·total at the very top: take the last state that has any probability.
    last_possible = num_states - 1 - jnp.argmax(weights[::-1] > 0)
    return jnp.minimum(drawn, last_possible).astype(jnp.result_type(int))


@functools.partial(jax.jit, static_argnames=("num_trajectories", "length"))
def _sample(mdp, policy, start, key, num_trajectories, length):
    start_key, steps_key = jax.random.split(key)
    first = _draw_starts(start_key, start, num_trajectories)

    def step(states, step_key):
        action_key, move_key = jax.random.split(step_key)
        # Only the rows of the states being visited: a million-state map needs no [S, A, K] table.
        actions = jax.random.categorical(action_key, _log(policy[states]))
        successors, probs = _transitions(mdp, states, actions)
        k = jax.random.categorical(move_key, _log(probs))
        return jnp.take_along_axis(successors, k[:, None], axis=1)[:, 0], (states, actions)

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

    Args:
        mdp: the MDP whose transitions the trajectories follow.
        policy: ``π(a|s)`` ``[S, A]``, finite, non-negative, rows summing to 1 (within 1e-5).
        num_trajectories: N, a positive integer.
        length: T, the number of (state, action) steps recorded per trajectory, a positive integer.
        key: a JAX PRNG key (``jax.random.key(0)``, or a raw ``uint32[2]`` key), not an integer seed.
        start: the start distribution ``[S]``; None: ``mdp.start``. Only its shape is checked.

    Returns:
        :class:`~deepirl.Demonstrations` with ``states`` / ``actions`` int32 ``[N, T]`` and ``mask [N, T]``,
        False from a trajectory's first terminal state on (True everywhere without terminal states).

    Raises:
        InputError: ``key`` is not a PRNG key, ``num_trajectories`` or ``length`` is not a positive integer,
            ``policy`` is not a policy ``[S, A]``, or ``start`` is not ``[S]``.
    """
    check_key(key)
    for name, value in (("num_trajectories", num_trajectories), ("length", length)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise InputError(f"{name} must be a positive integer, got {value!r}")
    policy = jnp.asarray(policy)
    check_policy(mdp, policy)
    start = mdp.start if start is None else jnp.asarray(start)
    if start.shape != (mdp.num_states,):
        raise InputError(f"start must have shape ({mdp.num_states},) = [S], got {tuple(start.shape)}")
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
            raise InputError(f"random_action_prob must lie in [0, 1], got {random_action_prob}")
        greedy = value_iteration(mdp, reward).policy
        return (1.0 - random_action_prob) * greedy + random_action_prob / mdp.num_actions
    raise InputError(f"unknown expert {expert!r}; experts: {', '.join(EXPERTS)}")

