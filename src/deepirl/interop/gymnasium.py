"""MDPs from Gymnasium toy-text environments (FrozenLake, CliffWalking, Taxi): the transition table
``env.unwrapped.P`` read exactly, its terminal transitions turned into terminal states (the
conventions: :mod:`deepirl.interop.imported`, docs/interop.md).

Gymnasium is imported inside the functions that need it, never by ``import deepirl``.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import InputError
from .imported import (
    ImportedMDP,
    build_mdp,
    check_rows_sum_to_one,
    checked_horizon,
    checked_start,
    discrete_size,
    env_name,
    import_gymnasium,
    state_reward,
)

__all__ = ["mdp_from_gymnasium"]

#: Attributes a toy-text environment keeps its start distribution in (Gymnasium 0.26 to 1.x; gym's
#: older ``DiscreteEnv`` called it ``isd``).
START_ATTRIBUTES = ("initial_state_distrib", "isd")


# --- Gymnasium toy-text tables --------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class _TableEntries:
    """The entries of a toy-text table ``P[s][a] = [(p, s', r, terminated), ...]`` as flat arrays."""

    state: np.ndarray
    action: np.ndarray
    next_state: np.ndarray
    prob: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray


def _is_index(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _read_table(table: Any, num_states: int, num_actions: int, name: str) -> _TableEntries:
    """Every entry of ``table``, checked: one row per ``(s, a)``, each entry a well-formed 4-tuple."""
    if not isinstance(table, Mapping) and not isinstance(table, (list, tuple)):
        raise InputError(f"{name}: the transition table P is a {type(table).__name__}, expected a dict s -> dict a -> list")
    columns: list[tuple[int, int, int, float, float, bool]] = []
    for s in range(num_states):
        try:
            row = table[s]
        except (KeyError, IndexError):
            raise InputError(
                f"{name}: the transition table P has no entry for state {s} (the observation space has {num_states} states)"
            ) from None
        for a in range(num_actions):
            try:
                entries = row[a]
            except (KeyError, IndexError, TypeError):
                raise InputError(f"{name}: the transition table P has no entry for (s={s}, a={a})") from None
            for k, entry in enumerate(entries):
                columns.append((s, a, *_checked_entry(entry, s, a, k, num_states, name)))
    if not columns:
        raise InputError(f"{name}: the transition table P holds no transitions")
    state, action, next_state, prob, reward, terminated = (np.asarray(c) for c in zip(*columns))
    return _TableEntries(
        state.astype(np.int64), action.astype(np.int64), next_state.astype(np.int64),
        prob.astype(np.float64), reward.astype(np.float64), terminated.astype(bool),
    )


def _checked_entry(entry: Any, s: int, a: int, k: int, num_states: int, name: str) -> tuple[int, float, float, bool]:
    where = f"{name}: P[{s}][{a}] entry {k}"
    if not isinstance(entry, (tuple, list)) or len(entry) != 4:
        raise InputError(f"{where} is {entry!r}, expected (probability, next_state, reward, terminated)")
    prob, next_state, reward, terminated = entry
    if not _is_index(next_state) or not 0 <= next_state < num_states:
        raise InputError(f"{where}: next state {next_state!r} is not a state index in 0..{num_states - 1}")
    try:
        prob, reward = float(prob), float(reward)
    except (TypeError, ValueError):
        raise InputError(f"{where}: probability {prob!r} and reward {reward!r} must be numbers") from None
    if not np.isfinite(prob) or prob < 0:
        raise InputError(f"{where}: probability {prob!r} must be finite and >= 0")
    if not np.isfinite(reward):
        raise InputError(f"{where}: reward {reward!r} is not finite")
    return int(next_state), prob, reward, bool(terminated)


def _terminal_states(entries: _TableEntries, start: np.ndarray, name: str) -> np.ndarray:
    """States whose entry ends the episode, from the transitions an episode can take.

    Gymnasium flags transitions; deepirl needs a state to end the episode however it is entered.
    Only transitions that can happen count — out of the start states and the non-terminal states
    reachable from them — because tables also list moves no episode makes: Taxi's table moves the
    taxi about with the passenger already delivered, flagged ``terminated=False``, although those
    states are reached only by the final drop-off. A state entered both ways is an error naming
    both sources. States no episode reaches are not terminal; their rows are kept as given.
    """
    num_states = start.shape[0]
    possible = entries.prob > 0
    order = np.argsort(entries.state[possible], kind="stable")
    indices = np.flatnonzero(possible)[order]
    bounds = np.searchsorted(entries.state[indices], np.arange(num_states + 1))
    entered = np.full(num_states, -1, np.int8)  # -1: not reached; 0: without terminating; 1: terminating
    source: list[tuple[int, int] | None] = [None] * num_states  # None: a start state
    queue = deque(int(s) for s in np.flatnonzero(start > 0))
    entered[list(queue)] = 0
    while queue:
        s = queue.popleft()
        for k in indices[bounds[s] : bounds[s + 1]]:
            s2, ends = int(entries.next_state[k]), int(entries.terminated[k])
            if entered[s2] < 0:
                entered[s2], source[s2] = ends, (s, int(entries.action[k]))
                if not ends:
                    queue.append(s2)
            elif entered[s2] != ends:
                here = f"from (s={s}, a={int(entries.action[k])})"
                there = "as a start state" if source[s2] is None else f"from (s={source[s2][0]}, a={source[s2][1]})"
                true_from, false_from = (here, there) if ends else (there, here)
                raise InputError(
                    f"{name}: state {s2} is entered with terminated=True ({true_from}) and with terminated=False "
                    f"({false_from}); deepirl's terminal states are states, so entering one must always end the "
                    "episode"
                )
    return entered == 1


def _start_distribution(env: Any, num_states: int, name: str) -> np.ndarray:
    for attribute in START_ATTRIBUTES:
        start = getattr(env, attribute, None)
        if start is not None:
            return checked_start(start, num_states, name, attribute)
    raise InputError(
        f"{name}: found no start distribution (looked for {' and '.join(START_ATTRIBUTES)} on env.unwrapped); "
        "deepirl needs the distribution over the states episodes begin in"
    )


def mdp_from_gymnasium(env: Any, *, discount: float = 0.99, horizon: int | None = None) -> ImportedMDP:
    """The MDP of a Gymnasium toy-text environment, read from its transition table ``env.unwrapped.P``.

    ``env`` is the environment or any wrapper around it (``gymnasium.make`` returns wrappers); the
    table maps ``s -> a -> [(p, s', r, terminated), ...]``. FrozenLake, CliffWalking and Taxi are
    the environments with such a table; repeated ``(s, a, s')`` entries add up (slippery FrozenLake
    lists the same next state several times at an edge).

    What is mapped how:

    * **terminal states**: a state is terminal when the transitions an episode can take into it are
      flagged ``terminated`` (:func:`_terminal_states`). Its row becomes self-loops, since deepirl
      takes no action there and never collects its reward. CliffWalking's goal, for instance, is
      terminal although its table row moves on.
    * **start**: ``env.unwrapped.initial_state_distrib``.
    * **reward**: deepirl collects ``r(s)`` in ``s`` before acting, so :attr:`ImportedMDP.reward` is
      set only when ``R(s, a, s')`` depends on ``s`` alone. A reward for *entering* a state
      (FrozenLake's goal, CliffWalking's cliff, Taxi's drop-off) is no state reward: it is ``None``
      for all three, and :attr:`ImportedMDP.transition_reward` holds ``E[R | s, a, s']``.
    * **features**: one-hot ``[S, S]``; **horizon**: ``horizon``, else the registered
      ``env.spec.max_episode_steps`` (FrozenLake-v1: 100, Taxi-v4: 200, CliffWalking-v1: none).

    A discount of 1 needs terminal states (all three have some). Taxi's ``fickle_passenger=True`` is
    refused: it changes the destination outside the table. Raises :class:`InputError` for an
    environment that is not tabular (spaces that are not ``Discrete``, no table ``P``), a table whose
    probabilities for some ``(s, a)`` do not sum to 1, and a state entered both with and without
    termination.
    """
    gymnasium = import_gymnasium("mdp_from_gymnasium")
    name = env_name(env)
    base = getattr(env, "unwrapped", env)
    num_states = discrete_size(gymnasium, getattr(base, "observation_space", None), "observation", name)
    num_actions = discrete_size(gymnasium, getattr(base, "action_space", None), "action", name)
    table = getattr(base, "P", None)
    if table is None:
        raise InputError(
            f"{name}: the environment ({type(base).__name__}) has no transition table P; mdp_from_gymnasium reads "
            "the table of Gymnasium's toy-text environments (FrozenLake, CliffWalking, Taxi)"
        )
    if getattr(base, "fickle_passenger", False):
        raise InputError(
            f"{name}: Taxi with fickle_passenger=True changes the destination inside step(), after the passenger's "
            "first move, so its table P is not its dynamics (and they depend on the history); import it without"
        )
    entries = _read_table(table, num_states, num_actions, name)
    start = _start_distribution(base, num_states, name)

    index = (entries.state, entries.action, entries.next_state)
    transitions = np.zeros((num_states, num_actions, num_states))
    np.add.at(transitions, index, entries.prob)
    check_rows_sum_to_one(transitions.sum(axis=2), name, "the table P")
    reward_mass = np.zeros_like(transitions)
    np.add.at(reward_mass, index, entries.prob * entries.reward)
    transition_reward = np.divide(reward_mass, transitions, out=np.zeros_like(transitions), where=transitions > 0)

    terminal = _terminal_states(entries, start, name)
    transitions[terminal] = 0.0
    transitions[terminal, :, np.flatnonzero(terminal)] = 1.0  # per terminal state t: P[t, :, t] = 1
    transition_reward[terminal] = 0.0

    mdp = build_mdp(
        transitions, discount=discount, start=start, terminal=terminal, name=name, why_none="no transition ends an episode"
    )
    spec_horizon = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    return ImportedMDP(
        mdp=mdp,
        features=np.eye(num_states),
        reward=state_reward(transitions, transition_reward, terminal),
        transition_reward=transition_reward,
        horizon=checked_horizon(horizon if horizon is not None else spec_horizon, name),
        name=name,
    )
