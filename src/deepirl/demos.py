"""Demonstrations: trajectories of (state, action) pairs, padded to a common length with a mask."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError
from .mdp import MDP, _is_concrete

__all__ = ["Demonstrations"]


class Demonstrations(eqx.Module):
    """``N`` trajectories of length up to ``T``: ``states [N, T]``, ``actions [N, T]``, ``mask [N, T]``.

    ``actions[i, t]`` is the action taken in ``states[i, t]``; ``mask[i, t]`` says whether the pair
    is part of trajectory ``i`` (padding is ``False``). Unequal lengths are given by ``mask`` or, in
    :meth:`from_lengths` / :meth:`from_trajectories`, by lengths. Construction checks shapes and
    signs; :meth:`validate` checks indices against an MDP.
    """

    states: jax.Array
    actions: jax.Array
    mask: jax.Array

    def __init__(self, states: Any, actions: Any, mask: Any | None = None):
        states = jnp.asarray(states)
        actions = jnp.asarray(actions)
        if states.ndim != 2:
            raise InputError(f"states must have shape [N, T], got {tuple(states.shape)}")
        if actions.shape != states.shape:
            raise InputError(f"actions must have the shape of states {tuple(states.shape)}, got {tuple(actions.shape)}")
        for name, x in (("states", states), ("actions", actions)):
            if not jnp.issubdtype(x.dtype, jnp.integer):
                raise InputError(f"{name} must be integers, got dtype {x.dtype}")
        mask = jnp.ones(states.shape, bool) if mask is None else jnp.asarray(mask)
        if mask.shape != states.shape:
            raise InputError(f"mask must have the shape of states {tuple(states.shape)}, got {tuple(mask.shape)}")
        if mask.dtype != bool:
            raise InputError(f"mask must be boolean, got dtype {mask.dtype}")
        self.states = states.astype(jnp.int32)
        self.actions = actions.astype(jnp.int32)
        self.mask = mask
        if _is_concrete(self.states, self.actions, self.mask):
            self._check_signs()

    def _check_signs(self) -> None:
        m = np.asarray(self.mask)
        for name, x in (("state", np.asarray(self.states)), ("action", np.asarray(self.actions))):
            bad = (x < 0) & m
            if bad.any():
                i, t = np.argwhere(bad)[0]
                raise InputError(f"trajectory {i}, step {t}: {name} {x[i, t]} is negative")

    @classmethod
    def from_lengths(cls, states: Any, actions: Any, lengths: Any) -> "Demonstrations":
        """Padded ``[N, T]`` arrays whose trajectory ``i`` is its first ``lengths[i]`` steps."""
        states = np.asarray(states)
        lengths = np.asarray(lengths)
        if states.ndim != 2 or lengths.shape != states.shape[:1]:
            raise InputError(f"lengths must have shape [N] = ({states.shape[0] if states.ndim else '?'},), got {lengths.shape}")
        if np.any(lengths < 0) or np.any(lengths > states.shape[1]):
            i = int(np.argmax((lengths < 0) | (lengths > states.shape[1])))
            raise InputError(f"trajectory {i} has length {lengths[i]}, outside 0..{states.shape[1]}")
        mask = np.arange(states.shape[1])[None, :] < lengths[:, None]
        return cls(states, actions, mask)

    @classmethod
    def from_trajectories(cls, trajectories: Sequence[tuple[Sequence[int], Sequence[int]]]) -> "Demonstrations":
        """From a list of ``(states, actions)`` pairs of equal-length sequences, one per trajectory."""
        if len(trajectories) == 0:
            raise InputError("no trajectories given: demonstrations must hold at least one (state, action) pair")
        lengths = []
        for i, traj in enumerate(trajectories):
            s, a = traj
            if len(s) != len(a):
                raise InputError(f"trajectory {i} has {len(s)} states but {len(a)} actions")
            lengths.append(len(s))
        width = max(lengths)
        states = np.zeros((len(trajectories), width), np.int32)
        actions = np.zeros((len(trajectories), width), np.int32)
        for i, (s, a) in enumerate(trajectories):
            states[i, : len(s)] = s
            actions[i, : len(a)] = a
        return cls.from_lengths(states, actions, np.asarray(lengths))

    @property
    def num_trajectories(self) -> int:
        return self.states.shape[0]

    @property
    def num_pairs(self) -> jax.Array:
        return jnp.sum(self.mask)

    def validate(self, mdp: MDP) -> None:
        """Raise ``ValueError`` unless every pair is in range for ``mdp`` and not in a terminal state.

        Also rejects demonstrations with no pairs at all. Skipped under tracing.
        """
        if not _is_concrete(self.states, self.actions, self.mask, mdp.terminal):
            return
        m = np.asarray(self.mask)
        if not m.any():
            raise InputError("demonstrations are empty: no (state, action) pair is marked in the mask")
        states, actions = np.asarray(self.states), np.asarray(self.actions)
        for name, x, size in (("state", states, mdp.num_states), ("action", actions, mdp.num_actions)):
            bad = (x >= size) & m
            if bad.any():
                i, t = np.argwhere(bad)[0]
                raise InputError(f"trajectory {i}, step {t}: {name} {x[i, t]} is outside 0..{size - 1}")
        terminal = np.asarray(mdp.terminal)
        bad = terminal[np.where(m, states, 0)] & m
        if bad.any():
            i, t = np.argwhere(bad)[0]
            raise InputError(f"trajectory {i}, step {t}: state {states[i, t]} is terminal, where no action is taken")

    def state_action_counts(self, num_states: int, num_actions: int, dtype: Any = None) -> jax.Array:
        """Empirical counts ``μ_D(s, a) [S, A]``: how often each pair occurs (undiscounted)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        flat = self.states * num_actions + self.actions
        counts = jnp.zeros((num_states * num_actions,), dtype).at[flat.ravel()].add(
            self.mask.ravel().astype(dtype), mode="drop"
        )
        return counts.reshape(num_states, num_actions)

    def state_counts(self, num_states: int, dtype: Any = None) -> jax.Array:
        """Empirical state counts ``μ_D(s) [S]`` (undiscounted)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        return jnp.zeros((num_states,), dtype).at[self.states.ravel()].add(
            self.mask.ravel().astype(dtype), mode="drop"
        )
