"""MDPs from seals' tabular models (``TabularModelPOMDP``, ``TabularModelMDP``): dense matrices read
exactly, a POMDP's observations as the features (the conventions: :mod:`deepirl.interop.imported`,
docs/interop.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputError
from .imported import ImportedMDP, build_mdp, check_rows_sum_to_one, checked_horizon, checked_start, env_name, state_reward

__all__ = ["mdp_from_seals"]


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
    check_rows_sum_to_one(transitions.sum(axis=2), name, "transition_matrix")
    num_states = transitions.shape[0]
    transition_reward = _seals_transition_reward(base.reward_matrix, transitions.shape, name)
    start = getattr(base, "initial_state_dist", None)
    if start is None:
        raise InputError(f"{name}: the model has no initial_state_dist; deepirl needs the start distribution")
    start = checked_start(start, num_states, name, "initial_state_dist")
    terminal = np.zeros(num_states, bool)

    observations = getattr(base, "observation_matrix", None)
    if observations is None:
        features = np.eye(num_states)
    else:
        features = np.asarray(observations, dtype=np.float64)
        if features.ndim != 2 or features.shape[0] != num_states:
            raise InputError(f"{name}: observation_matrix has shape {features.shape}, expected [S={num_states}, D]")

    horizon = checked_horizon(getattr(base, "horizon", None), name)
    why_none = f"its episodes end after horizon={horizon} steps" if horizon is not None else "nor a horizon"
    mdp = build_mdp(transitions, discount=discount, start=start, terminal=terminal, name=name, why_none=why_none)
    reward_matrix = np.asarray(base.reward_matrix, dtype=np.float64)
    reward = reward_matrix.copy() if reward_matrix.ndim == 1 else state_reward(transitions, transition_reward, terminal)
    return ImportedMDP(
        mdp=mdp, features=features, reward=reward, transition_reward=transition_reward, horizon=horizon, name=name
    )
