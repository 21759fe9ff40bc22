"""Demonstrations from imitation's trajectories and from rollouts of a Gymnasium environment.

imitation (the library of ``Trajectory``, ``TrajectoryWithRew`` and MCE IRL) is never imported:
anything with ``obs`` (length ``T + 1``) and ``acts`` (length ``T``) is a trajectory.

**The final observation.** An imitation trajectory ends with the observation reached by its last
action; no action is taken there. deepirl's demonstrations are ``(state, action)`` pairs, so that
observation is not a pair: a trajectory of ``T`` actions gives ``T`` pairs ``(obs[t], acts[t])``.
This is the convention of deepirl's occupancy ``μ_D`` (and the one that lets a trajectory end in a
terminal state); imitation's occupancy measures count the final state as well — use
:func:`final_states` to add it where that convention is wanted.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..demos import Demonstrations
from ..errors import InputError
from .imported import discrete_size, env_name, import_gymnasium

__all__ = ["demonstrations_from_trajectories", "final_states", "rollout_demonstrations"]

#: Tolerance on a policy's action probabilities summing to one.
PROBABILITY_TOL = 1e-6

#: A policy as a function: ``(state, t, rng) -> action``.
PolicyFunction = Callable[[int, int, np.random.Generator], Any]


# --- trajectories ---------------------------------------------------------------------------------


class _ObservationLookup:
    """Maps vector observations back to states by exact match with the rows of an observation matrix.

    A POMDP's observation is a deterministic function of the state (seals' ``observation_matrix``),
    so an observation names its state exactly — unless two states share a row, which is an error
    only when such an observation actually occurs.
    """

    def __init__(self, observation_matrix: Any):
        matrix = np.asarray(observation_matrix)
        if matrix.ndim != 2 or matrix.shape[0] == 0 or matrix.dtype.kind not in "biuf":
            raise InputError(
                f"observation_matrix must be a numeric [S, D] array (row s: the observation of state s), got shape "
                f"{matrix.shape} and dtype {matrix.dtype}"
            )
        self.num_features = matrix.shape[1]
        self._states: dict[bytes, list[int]] = {}
        for s, row in enumerate(self._keys(matrix)):
            self._states.setdefault(row, []).append(s)

    @staticmethod
    def _keys(rows: np.ndarray) -> list[bytes]:
        # float64 holds every float32 and small integer exactly; + 0.0 makes -0.0 and 0.0 one key.
        rows = np.ascontiguousarray(np.asarray(rows, dtype=np.float64) + 0.0)
        return [row.tobytes() for row in rows]

    def states(self, obs: np.ndarray, i: int) -> np.ndarray:
        if obs.ndim != 2 or obs.shape[1] != self.num_features or obs.dtype.kind not in "biuf":
            raise InputError(
                f"trajectory {i}: observations have shape {obs.shape} and dtype {obs.dtype}, expected "
                f"[T + 1, {self.num_features}] vectors like the rows of observation_matrix"
            )
        states = np.empty(obs.shape[0], np.int64)
        for t, key in enumerate(self._keys(obs)):
            matches = self._states.get(key, [])
            if len(matches) != 1:
                row = np.array2string(obs[t], precision=6, threshold=8)
                if not matches:
                    raise InputError(f"trajectory {i}, step {t}: observation {row} matches no row of observation_matrix")
                raise InputError(
                    f"trajectory {i}, step {t}: observation {row} is the observation of states {matches} (identical "
                    "rows of observation_matrix), so it does not say which state it is"
                )
            states[t] = matches[0]
        return states


def _state_indices(obs: np.ndarray, i: int) -> np.ndarray:
    """Integer observations as state indices, naming the first step that is not one."""
    if obs.ndim != 1:
        raise InputError(
            f"trajectory {i}: observations have shape {obs.shape}, not one state index per step; for vector "
            "observations pass observation_matrix= (row s: the observation of state s) to map them to states"
        )
    bad = np.ones(obs.shape, bool)
    if obs.dtype.kind in "iu":
        bad = obs < 0
    elif obs.dtype.kind == "f":
        finite = np.isfinite(obs)
        bad = ~finite | (obs < 0) | (np.where(finite, obs, 0) != np.round(np.where(finite, obs, 0)))
    if bad.any():
        t = int(np.argmax(bad))
        raise InputError(
            f"trajectory {i}, step {t}: observation {obs[t].item()!r} is not a state index (a non-negative integer)"
        )
    return obs.astype(np.int64)


def _observations_and_actions(trajectory: Any, i: int) -> tuple[np.ndarray, np.ndarray]:
    """``obs`` and ``acts`` of an imitation-like trajectory, with one more observation than actions."""
    if not (hasattr(trajectory, "obs") and hasattr(trajectory, "acts")):
        raise InputError(
            f"trajectory {i}: expected an imitation Trajectory (with obs and acts), got {type(trajectory).__name__}"
        )
    obs, acts = np.asarray(trajectory.obs), np.asarray(trajectory.acts)
    if obs.ndim == 0 or acts.ndim != 1:
        raise InputError(
            f"trajectory {i}: obs of shape {obs.shape} and acts of shape {acts.shape}; expected a sequence of "
            "observations and one discrete action per step"
        )
    if len(obs) != len(acts) + 1:
        raise InputError(
            f"trajectory {i} has {len(obs)} observations and {len(acts)} actions: an imitation trajectory has one "
            "more observation than actions (the final observation, reached by the last action)"
        )
    if len(acts) == 0:
        raise InputError(f"trajectory {i} is empty: it has no action, so no (state, action) pair")
    return obs, acts


def _trajectory_states(trajectories: Any, observation_matrix: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(states [T + 1], actions [T])`` of every trajectory, states mapped from observations."""
    if isinstance(trajectories, (str, bytes, Mapping)) or not isinstance(trajectories, (Sequence, np.ndarray)):
        raise InputError(f"trajectories must be a list of imitation Trajectory objects, got {type(trajectories).__name__}")
    if len(trajectories) == 0:
        raise InputError("no trajectories given: demonstrations must hold at least one (state, action) pair")
    lookup = None if observation_matrix is None else _ObservationLookup(observation_matrix)
    result = []
    for i, trajectory in enumerate(trajectories):
        obs, acts = _observations_and_actions(trajectory, i)
        states = _state_indices(obs, i) if lookup is None else lookup.states(obs, i)
        result.append((states, acts))
    return result


def demonstrations_from_trajectories(trajectories: Sequence[Any], *, observation_matrix: Any = None) -> Demonstrations:
    """Demonstrations from imitation ``Trajectory`` / ``TrajectoryWithRew`` objects (duck-typed).

    Each trajectory has ``obs`` of length ``T + 1`` and ``acts`` of length ``T``; it gives the ``T``
    pairs ``(obs[t], acts[t])``, ``t < T``. Its final observation, reached by the last action, has
    no action and is **not a pair** (see the module docstring; :func:`final_states` returns it): so a
    trajectory may end in a terminal state, and ``Demonstrations.validate`` accepts it. ``terminal``
    (imitation's flag that the episode ended rather than was cut) is not needed and not read.

    Observations are state indices (integers, or integer-valued numbers). With
    ``observation_matrix [S, D]`` they are instead vectors, each mapped to the state whose row it
    equals exactly. Trajectories may differ in length (padded, masked). Errors name the trajectory
    and the step: a non-integer observation, an observation that matches no row or the identical
    rows of several states, ``len(obs) != len(acts) + 1``, a trajectory without actions.
    """
    pairs = [(states[:-1], acts) for states, acts in _trajectory_states(trajectories, observation_matrix)]
    return Demonstrations.from_trajectories(pairs)


def final_states(trajectories: Sequence[Any], *, observation_matrix: Any = None) -> np.ndarray:
    """``[N]`` int64: the final observation of each trajectory as a state (the one that is no pair).

    For callers that need imitation's convention, where occupancy counts the state an episode ends
    in: add these to the counts of :func:`demonstrations_from_trajectories`. Checked and mapped like
    the other observations.
    """
    return np.asarray([states[-1] for states, _ in _trajectory_states(trajectories, observation_matrix)], np.int64)


# --- rollouts -------------------------------------------------------------------------------------


def _checked_count(value: Any, what: str, *, optional: bool = False) -> int | None:
    if optional and value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{what} must be a positive integer{' or None' if optional else ''}, got {value!r}")
    return int(value)


def _policy_table(policy: Any, num_states: int, num_actions: int) -> np.ndarray:
    """A policy array as ``[H, S, A]`` (a stationary ``[S, A]`` one as ``H = 1``), rows checked."""
    try:
        table = np.asarray(policy, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(
            "policy must be a callable (state, t, rng) -> action or an array of action probabilities, got "
            f"{type(policy).__name__}"
        ) from None
    if table.ndim not in (2, 3) or table.shape[-2:] != (num_states, num_actions):
        raise InputError(
            f"policy has shape {table.shape}, expected [S, A] = ({num_states}, {num_actions}) or [H, {num_states}, "
            f"{num_actions}] action probabilities"
        )
    table = table.reshape((-1, num_states, num_actions))
    bad = ~np.isfinite(table) | (table < 0)
    bad_rows = bad.any(axis=2) | (np.abs(table.sum(axis=2) - 1.0) > PROBABILITY_TOL)
    if bad_rows.any():
        t, s = (int(j) for j in np.argwhere(bad_rows)[0])
        at = f"t={t}, " if _is_time_indexed(policy) else ""
        raise InputError(
            f"policy({at}s={s}) is {np.array2string(table[t, s], precision=6)}: action probabilities must be finite, "
            "non-negative and sum to 1"
        )
    return table


def _is_time_indexed(policy: Any) -> bool:
    return np.ndim(policy) == 3


def _sampler(policy: Any, num_states: int, num_actions: int) -> tuple[PolicyFunction, int | None]:
    """The policy as a function ``(state, t, rng) -> action``, and its horizon when time-indexed."""
    if callable(policy):
        return policy, None
    table = _policy_table(policy, num_states, num_actions)
    cumulative = np.cumsum(table, axis=2)
    time_indexed = _is_time_indexed(policy)

    def sample(state: int, t: int, rng: np.random.Generator) -> int:
        cdf = cumulative[t if time_indexed else 0, state]
        # Inverse CDF: an action of probability 0 is never drawn.
        return min(int(np.searchsorted(cdf, rng.random() * cdf[-1], side="right")), num_actions - 1)

    return sample, table.shape[0] if time_indexed else None


def _observed_state(obs: Any, episode: int, t: int, num_states: int) -> int:
    value = np.asarray(obs)
    if value.ndim != 0 or value.dtype.kind not in "iu" or not 0 <= int(value) < num_states:
        raise InputError(
            f"episode {episode}, step {t}: the environment observed {obs!r}, not a state index in 0..{num_states - 1}"
        )
    return int(value)


def _checked_action(action: Any, episode: int, t: int, num_actions: int) -> int:
    value = np.asarray(action)
    integral = value.ndim == 0 and (
        value.dtype.kind in "iu" or (value.dtype.kind == "f" and np.isfinite(value) and value == np.round(value))
    )
    if not integral or not 0 <= int(value) < num_actions:
        raise InputError(
            f"episode {episode}, step {t}: the policy returned {action!r}, not an action in 0..{num_actions - 1}"
        )
    return int(value)


def rollout_demonstrations(
    env: Any, policy: Any, episodes: int, *, seed: int, max_steps: int | None = None
) -> Demonstrations:
    """Demonstrations sampled by running ``policy`` for ``episodes`` episodes of a Gymnasium ``env``.

    ``env`` has ``Discrete`` observations and actions (a toy-text environment; a seals POMDP through
    ``seals.base_envs.ExposePOMDPStateWrapper``). ``policy`` is a function
    ``(state, t, rng) -> action``, or action probabilities: ``[S, A]`` (stationary) or ``[H, S, A]``
    (row ``t`` for step ``t``; the episode is then cut after ``H`` steps, where the policy ends).

    An episode ends at ``terminated``, at ``truncated`` (e.g. the registered time limit) or after
    ``max_steps`` actions. Each step gives the pair (state, action); the observation after the last
    action is not a pair, as in :func:`demonstrations_from_trajectories`. Reproducible: the first
    episode resets with ``env.reset(seed=seed)``, the others with ``env.reset()`` (continuing the
    environment's generator), and actions are drawn from ``np.random.default_rng(seed)``, which a
    policy function receives as ``rng``. Without ``max_steps`` or a time limit an episode runs until
    the environment terminates it.
    """
    gymnasium = import_gymnasium("rollout_demonstrations")
    name = env_name(env)
    num_states = discrete_size(gymnasium, env.observation_space, "observation", name)
    num_actions = discrete_size(gymnasium, env.action_space, "action", name)
    episodes = _checked_count(episodes, "episodes")
    max_steps = _checked_count(max_steps, "max_steps", optional=True)
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed must be an integer, got {seed!r}")
    sample, policy_horizon = _sampler(policy, num_states, num_actions)
    limits = [n for n in (max_steps, policy_horizon) if n is not None]
    limit = min(limits) if limits else None

    rng = np.random.default_rng(seed)
    trajectories = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=int(seed)) if episode == 0 else env.reset()
        states: list[int] = []
        actions: list[int] = []
        while limit is None or len(actions) < limit:
            t = len(actions)
            state = _observed_state(obs, episode, t, num_states)
            action = _checked_action(sample(state, t, rng), episode, t, num_actions)
            states.append(state)
            actions.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        trajectories.append((states, actions))
    return Demonstrations.from_trajectories(trajectories)
