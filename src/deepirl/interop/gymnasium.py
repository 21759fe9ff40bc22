"""MDPs from Gymnasium toy-text environments and seals tabular models, as :class:`ImportedMDP`.

Both sources describe a finite MDP exactly — Gymnasium's toy-text environments (FrozenLake,
CliffWalking, Taxi) as a transition table ``env.unwrapped.P``, seals' ``TabularModelPOMDP`` /
``TabularModelMDP`` as dense matrices — so an import is a change of conventions, not an
approximation. The conventions that differ (docs/interop.md):

* **terminal states.** Gymnasium flags *transitions* ``terminated``; deepirl marks *states* terminal
  (absorbing, value 0, their reward never collected). A state is terminal when entering it ends the
  episode; its row in the table is replaced by self-loops, since no action is ever taken there.
  seals models have no terminal states: their episodes end after ``horizon`` steps.
* **rewards.** The sources reward a transition ``R(s, a, s')``; deepirl collects a state reward
  ``r(s)`` in ``s`` before acting. The two agree only when ``R(s, a, s')`` depends on ``s`` alone, so
  :attr:`ImportedMDP.reward` is set then and ``None`` otherwise; :attr:`ImportedMDP.transition_reward`
  always keeps the source's reward.

Gymnasium is imported inside the functions that need it, never by ``import deepirl``.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import InputError
from ..mdp import ROW_SUM_TOL, TabularMDP

__all__ = ["ImportedMDP", "mdp_from_gymnasium", "mdp_from_seals"]

#: Attributes a toy-text environment keeps its start distribution in (Gymnasium 0.26 to 1.x; gym's
#: older ``DiscreteEnv`` called it ``isd``).
START_ATTRIBUTES = ("initial_state_distrib", "isd")

#: Two rewards of one state closer than this (relative to their size) count as equal.
REWARD_TOL = 1e-9


@dataclasses.dataclass(frozen=True, eq=False)
class ImportedMDP:
    """An MDP imported from another library, with what deepirl's :class:`TabularMDP` cannot hold.

    Attributes:
        mdp: the dynamics, start distribution, terminal states and discount.
        features: ``[S, D]`` float64 state features: one-hot, or a seals POMDP's observation matrix.
        reward: ``[S]`` state reward ``r(s)`` in deepirl's convention (collected in ``s`` before
            acting; 0 at terminal states), for evaluating a learned reward; ``None`` when the
            source's reward is not a function of the state it is collected in.
        transition_reward: ``[S, A, S]`` expected reward of each transition ``s -a-> s'`` as the
            source defines it (0 where the transition is impossible and out of terminal states).
        horizon: the episode length limit, or ``None`` for none known.
        name: the source's id (``env.spec.id``) or class name, for messages and reports.
    """

    mdp: TabularMDP
    features: np.ndarray
    reward: np.ndarray | None
    transition_reward: np.ndarray
    horizon: int | None
    name: str


# --- shared helpers -------------------------------------------------------------------------------


def import_gymnasium(caller: str) -> Any:
    """The ``gymnasium`` module, or an :class:`InputError` saying how to install it."""
    try:
        import gymnasium
    except ImportError:
        raise InputError(f"{caller} needs Gymnasium: pip install 'deepirl[gym]'") from None
    return gymnasium


def discrete_size(gymnasium: Any, space: Any, what: str, name: str) -> int:
    """The number of elements of a ``Discrete`` space starting at 0; anything else is an error.

    Observations and actions become state and action indices as they are, so a space must be
    ``Discrete(n)`` with ``start=0``.
    """
    if not isinstance(space, gymnasium.spaces.Discrete):
        raise InputError(
            f"{name}: the {what} space is {space!r} of type {type(space).__name__}, not Discrete: deepirl "
            f"needs a tabular environment, whose {what}s are indices 0..n-1"
        )
    if int(space.start) != 0:
        raise InputError(
            f"{name}: the {what} space {space!r} starts at {int(space.start)}; deepirl needs {what}s "
            "numbered from 0"
        )
    return int(space.n)


def env_name(env: Any) -> str:
    """``env.spec.id`` when the environment was made from the registry, else its class name."""
    spec = getattr(env, "spec", None)
    if getattr(spec, "id", None):
        return str(spec.id)
    return type(getattr(env, "unwrapped", env)).__name__


def _checked_horizon(horizon: Any, name: str) -> int | None:
    if horizon is None:
        return None
    if isinstance(horizon, (bool, np.bool_)) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise InputError(f"{name}: horizon must be a positive number of steps or None, got {horizon!r}")
    return int(horizon)


def _state_reward(transitions: np.ndarray, transition_reward: np.ndarray, terminal: np.ndarray) -> np.ndarray | None:
    """``r(s)`` when every possible transition out of each non-terminal ``s`` pays the same reward.

    deepirl collects ``r(s)`` in ``s`` before acting, so ``R(s, a, s') = r(s)`` for all possible
    ``(a, s')`` is the one case where the returns agree step by step. A reward for *entering*
    ``s'`` (FrozenLake's goal) has no such form: ``E[R | s, a]`` depends on the action, and shifting
    it onto ``s'`` would put it on terminal states, whose reward deepirl never collects.
    """
    possible = transitions > 0
    reward = np.zeros(transitions.shape[0])
    for s in np.flatnonzero(~terminal):
        values = transition_reward[s][possible[s]]
        if np.any(np.abs(values - values[0]) > REWARD_TOL * max(1.0, abs(values[0]))):
            return None
        reward[s] = values[0]
    return reward


def _build_mdp(
    transitions: np.ndarray, *, discount: float, start: np.ndarray, terminal: np.ndarray, name: str, why_none: str
) -> TabularMDP:
    """The :class:`TabularMDP`, with the discount-1 refusal phrased for an imported environment."""
    if float(discount) == 1.0 and not terminal.any():
        raise InputError(
            f"{name}: a discount of 1 needs terminal states, and this MDP has none ({why_none}); deepirl's "
            "infinite-horizon solvers need a discount below 1 (e.g. discount=0.99); a finite horizon takes its own "
            "discount, which may be 1 (TrainConfig(horizon=..., horizon_discount=1.0))"
        )
    return TabularMDP.from_dense(transitions, discount=discount, start=start, terminal=terminal)


def _checked_start(start: Any, num_states: int, name: str, attribute: str) -> np.ndarray:
    try:
        start = np.asarray(start, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: {attribute} is not an array of probabilities, got {type(start).__name__}") from None
    if start.shape != (num_states,):
        raise InputError(f"{name}: {attribute} has shape {start.shape}, expected ({num_states},), one probability per state")
    if not np.all(np.isfinite(start)) or np.any(start < 0) or abs(start.sum() - 1.0) > ROW_SUM_TOL:
        raise InputError(f"{name}: {attribute} is not a probability distribution (non-negative, summing to 1): {start}")
    return start


def _check_rows_sum_to_one(row_sums: np.ndarray, name: str, table: str) -> None:
    bad = np.abs(row_sums - 1.0) > ROW_SUM_TOL
    if bad.any():
        s, a = (int(j) for j in np.argwhere(bad)[0])
        more = f" ({int(bad.sum())} state-action pairs in all)" if bad.sum() > 1 else ""
        raise InputError(
            f"{name}: the transition probabilities of (s={s}, a={a}) in {table} sum to {row_sums[s, a]:.9g}, "
            f"not 1{more}"
        )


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
            return _checked_start(start, num_states, name, attribute)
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
    _check_rows_sum_to_one(transitions.sum(axis=2), name, "the table P")
    reward_mass = np.zeros_like(transitions)
    np.add.at(reward_mass, index, entries.prob * entries.reward)
    transition_reward = np.divide(reward_mass, transitions, out=np.zeros_like(transitions), where=transitions > 0)

    terminal = _terminal_states(entries, start, name)
    transitions[terminal] = 0.0
    transitions[terminal, :, np.flatnonzero(terminal)] = 1.0  # per terminal state t: P[t, :, t] = 1
    transition_reward[terminal] = 0.0

    mdp = _build_mdp(
        transitions, discount=discount, start=start, terminal=terminal, name=name, why_none="no transition ends an episode"
    )
    spec_horizon = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    return ImportedMDP(
        mdp=mdp,
        features=np.eye(num_states),
        reward=_state_reward(transitions, transition_reward, terminal),
        transition_reward=transition_reward,
        horizon=_checked_horizon(horizon if horizon is not None else spec_horizon, name),
        name=name,
    )


# --- seals tabular models -------------------------------------------------------------------------


def _seals_model(env: Any) -> Any:
    """The seals model behind ``env`` (itself or ``env.unwrapped``), or an error saying what was expected."""
    for candidate in (env, getattr(env, "unwrapped", None)):
        if candidate is not None and getattr(candidate, "transition_matrix", None) is not None:
            return candidate
    hint = "; for a toy-text environment with a transition table P use mdp_from_gymnasium" if hasattr(
        getattr(env, "unwrapped", env), "P"
    ) else ""
    raise InputError(
        "mdp_from_seals expects a seals TabularModelPOMDP or TabularModelMDP (with transition_matrix [S, A, S], "
        f"reward_matrix and initial_state_dist) or a Gymnasium wrapper around one; got {type(env).__name__}, "
        f"which has no transition_matrix{hint}"
    )


def _seals_transition_reward(reward_matrix: Any, shape: tuple[int, int, int], name: str) -> np.ndarray:
    """seals' reward of shape ``[S]``, ``[S, A]`` or ``[S, A, S]`` broadcast to ``[S, A, S]``."""
    reward = np.asarray(reward_matrix, dtype=np.float64)
    if reward.ndim not in (1, 2, 3) or reward.shape != shape[: reward.ndim]:
        raise InputError(f"{name}: reward_matrix has shape {reward.shape}, expected {shape[:1]}, {shape[:2]} or {shape}")
    if not np.all(np.isfinite(reward)):
        raise InputError(f"{name}: reward_matrix holds a non-finite value")
    return np.broadcast_to(reward.reshape(reward.shape + (1,) * (3 - reward.ndim)), shape).copy()


def mdp_from_seals(env: Any, *, discount: float = 0.99) -> ImportedMDP:
    """The MDP of a seals ``TabularModelPOMDP`` or ``TabularModelMDP`` (or a wrapper around one).

    seals keeps the model as matrices: ``transition_matrix [S, A, S]``, ``reward_matrix`` of shape
    ``[S]``, ``[S, A]`` or ``[S, A, S]`` (a reward ``R(s, a, s')`` for the transition out of ``s``),
    ``initial_state_dist [S]`` and ``horizon``; a POMDP also has ``observation_matrix [S, D]``, the
    observation of each state, which becomes :attr:`ImportedMDP.features` (one-hot for an MDP).

    :attr:`ImportedMDP.reward` is ``reward_matrix`` when it is 1-D — seals then collects ``R(s)`` on
    leaving ``s``, exactly deepirl's ``r(s)`` — and when it is ``[S, A]`` or ``[S, A, S]`` but does
    not vary with ``a`` or ``s'``; otherwise ``None``. :attr:`ImportedMDP.transition_reward` is the
    reward broadcast to ``[S, A, S]``.

    seals models have **no terminal states**: an episode ends after ``horizon`` steps (reported by
    the environment as ``terminated``, though nothing is absorbing). deepirl's :class:`TabularMDP`
    is infinite-horizon and accepts a discount of 1 only with terminal states, so ``discount=1.0``
    is refused with a message that says so. The finite-horizon objective takes its own discount
    (``TrainConfig(horizon=H, horizon_discount=1.0)``, :func:`deepirl.mce.mce_log_likelihood`'s
    ``discount``), so imitation's default of 1 is used there, with :attr:`ImportedMDP.horizon`.
    """
    base = _seals_model(env)
    name = env_name(env)
    transitions = np.asarray(base.transition_matrix, dtype=np.float64)
    if transitions.ndim != 3 or transitions.shape[0] != transitions.shape[2]:
        raise InputError(f"{name}: transition_matrix has shape {transitions.shape}, expected [S, A, S]")
    if not np.all(np.isfinite(transitions)) or np.any(transitions < 0):
        s, a, s2 = (int(j) for j in np.argwhere(~np.isfinite(transitions) | (transitions < 0))[0])
        raise InputError(f"{name}: transition_matrix[{s}, {a}, {s2}] is {transitions[s, a, s2]}: must be finite and >= 0")
    _check_rows_sum_to_one(transitions.sum(axis=2), name, "transition_matrix")
    num_states = transitions.shape[0]
    transition_reward = _seals_transition_reward(base.reward_matrix, transitions.shape, name)
    start = getattr(base, "initial_state_dist", None)
    if start is None:
        raise InputError(f"{name}: the model has no initial_state_dist; deepirl needs the start distribution")
    start = _checked_start(start, num_states, name, "initial_state_dist")
    terminal = np.zeros(num_states, bool)

    observations = getattr(base, "observation_matrix", None)
    if observations is None:
        features = np.eye(num_states)
    else:
        features = np.asarray(observations, dtype=np.float64)
        if features.ndim != 2 or features.shape[0] != num_states:
            raise InputError(f"{name}: observation_matrix has shape {features.shape}, expected [S={num_states}, D]")

    horizon = _checked_horizon(getattr(base, "horizon", None), name)
    why_none = f"its episodes end after horizon={horizon} steps" if horizon is not None else "nor a horizon"
    mdp = _build_mdp(transitions, discount=discount, start=start, terminal=terminal, name=name, why_none=why_none)
    reward_matrix = np.asarray(base.reward_matrix, dtype=np.float64)
    reward = reward_matrix.copy() if reward_matrix.ndim == 1 else _state_reward(transitions, transition_reward, terminal)
    return ImportedMDP(
        mdp=mdp, features=features, reward=reward, transition_reward=transition_reward, horizon=horizon, name=name
    )
