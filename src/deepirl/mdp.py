"""Markov decision processes: the interface every MDP kind implements, and the sparse tabular MDP
(the stencil grid MDP is :mod:`deepirl.grid`).

Conventions (docs/conventions.md is the one place that fixes them):

* states are integers ``0..S-1``; a grid state is ``s = row * width + col`` (row-major);
* arrays are indexed ``[state, action, ...]``;
* grid actions, in this order: ``STAY, DOWN (row + 1), RIGHT (col + 1), UP (row - 1), LEFT (col - 1)``;
* rewards are functions of the state, ``r[s]``;
* a *terminal* state is absorbing with value 0: its own reward is never collected and visitation
  mass that reaches it leaves the MDP.

Both MDP kinds expose the two linear operators the solvers need, each written per action so the grid
can evaluate them as elementwise stencils over shifted arrays (much faster than gathers on CPU):

* ``backup(v)``  -> ``A`` arrays ``[S]``: ``sum_s' P(s'|s, a) v(s')`` for each action ``a``;
* ``push(w)``    -> ``[S]``: ``sum_{s, a} P(s'|s, a) w_a(s)`` for per-action weights ``w_a [S]``.

``push`` is the transpose of ``backup``; visitation and demonstration statistics are built from it.
``policy_push(policy)`` is ``push`` of the mass a policy moves, as a function of the state masses
with what does not depend on them computed once (for the visitation's loop).
"""

from __future__ import annotations

import abc
import functools
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError

__all__ = ["MDP", "is_concrete", "logsumexp_arrays", "TabularMDP", "float_dtype", "mdp_fields", "check_mdp_fields", "ROW_SUM_TOL"]

#: Tolerance on transition rows summing to one.
ROW_SUM_TOL = 1e-6


def float_dtype() -> Any:
    """The default floating dtype: float32, or float64 when ``jax_enable_x64`` is on."""
    return jnp.result_type(float)


def is_concrete(*arrays: Any) -> bool:
    """True when no argument is a JAX tracer, i.e. values can be inspected and validated."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(arrays))


def _uniform_start(num_states: int) -> jax.Array:
    return jnp.full((num_states,), 1.0 / num_states, dtype=float_dtype())


def _validate_discount(discount: np.ndarray, allow_one: bool) -> None:
    d = float(discount)
    if not np.isfinite(d) or d < 0.0 or d > 1.0 or (d == 1.0 and not allow_one):
        bound = "[0, 1]" if allow_one else "[0, 1)"
        raise InputError(
            f"discount must lie in {bound}, got {d}"
            + ("" if allow_one else " (a discount of 1 needs terminal states)")
        )


def _validate_start(start: np.ndarray, num_states: int) -> None:
    if start.shape != (num_states,):
        raise InputError(f"start must have shape ({num_states},), got {start.shape}")
    if not np.all(np.isfinite(start)):
        raise InputError(f"start holds a non-finite value at state {int(np.argmin(np.isfinite(start)))}")
    if np.any(start < 0):
        raise InputError(f"start is negative at state {int(np.argmax(start < 0))}")
    if abs(start.sum() - 1.0) > ROW_SUM_TOL:
        raise InputError(f"start must sum to 1, sums to {start.sum():.9g}")


def _validate_terminal(terminal: np.ndarray, num_states: int) -> None:
    if terminal.shape != (num_states,):
        raise InputError(f"terminal must have shape ({num_states},), got {terminal.shape}")


def mdp_fields(num_states: int, discount: Any, start: Any, terminal: Any):
    """The fields every MDP has, as arrays: (discount, start, terminal), with their defaults."""
    discount = jnp.asarray(discount, float_dtype())
    start = _uniform_start(num_states) if start is None else jnp.asarray(start, float_dtype())
    terminal = jnp.zeros((num_states,), bool) if terminal is None else jnp.asarray(terminal, dtype=bool)
    return discount, start, terminal


def check_mdp_fields(mdp: "MDP") -> None:
    """Check the fields every MDP has (terminal states, discount, start distribution), naming what is wrong."""
    terminal = np.asarray(mdp.terminal)
    _validate_terminal(terminal, mdp.num_states)
    _validate_discount(np.asarray(mdp.discount), allow_one=bool(terminal.any()))
    _validate_start(np.asarray(mdp.start, dtype=np.float64), mdp.num_states)


def logsumexp_arrays(terms: Sequence[jax.Array]) -> jax.Array:
    """Elementwise ``log Σ_i exp(terms[i])`` over a tuple of equal-shape arrays, stable by max-shift."""
    m = functools.reduce(jnp.maximum, terms)
    safe_m = jnp.where(jnp.isfinite(m), m, 0.0)  # all -inf stays -inf, without NaN
    total = functools.reduce(jnp.add, [jnp.exp(t - safe_m) for t in terms])
    return safe_m + jnp.log(total)


class MDP(eqx.Module):
    """A finite MDP with state rewards; the interface shared by all MDP kinds.

    Subclasses hold their transition structure as pytree leaves and sizes as static fields, so many
    MDPs of one shape can be batched with ``jax.vmap``.
    """

    discount: jax.Array
    start: jax.Array
    terminal: jax.Array

    @property
    @abc.abstractmethod
    def num_states(self) -> int: ...

    @property
    @abc.abstractmethod
    def num_actions(self) -> int: ...

    @abc.abstractmethod
    def backup(self, v: jax.Array) -> tuple[jax.Array, ...]:
        """Expected next value per action: ``A`` arrays ``[S]``, ``sum_s' P(s'|s,a) v(s')``."""

    @abc.abstractmethod
    def push(self, weights: Sequence[jax.Array]) -> jax.Array:
        """Mass moved one step: ``[S]``, ``sum_{s,a} P(s'|s,a) weights[a][s]`` (transpose of backup)."""

    @abc.abstractmethod
    def to_tabular(self) -> "TabularMDP":
        """The same MDP as a sparse :class:`TabularMDP` (successor lists)."""

    def to_dense(self) -> np.ndarray:
        """Dense transition array ``P[s, a, s']`` as NumPy; for tests and small problems only."""
        return self.to_tabular().to_dense()

    def transitions(self, states: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Successors and probabilities ``[..., K]`` of the pairs ``(states, actions)`` (same shapes).

        The rows of :meth:`to_tabular` for just these pairs; subclasses compute them without
        building the whole table (a sampler needs a few rows of a million-state grid). Traceable.
        """
        tabular = self.to_tabular()
        return tabular.successors[states, actions], tabular.probs[states, actions]

    def soft_backup(self, reward: jax.Array, v: jax.Array, discount: jax.Array) -> jax.Array:
        """One soft Bellman backup ``V'(s) = log Σ_a exp(r(s) + γ Σ_s' P(s'|s,a) V(s'))`` ``[S]``.

        Subclasses may override it with a faster exact formula; terminal states are the caller's.
        """
        return logsumexp_arrays([reward + discount * ev for ev in self.backup(v)])

    def push_state_action(self, weights: jax.Array) -> jax.Array:
        """``push`` for weights given as one ``[S, A]`` array."""
        return self.push(tuple(weights[:, a] for a in range(self.num_actions)))

    def policy_push(self, policy: jax.Array) -> Callable[[jax.Array], jax.Array]:
        """``d -> Σ_{s,a} P(·|s,a) π(a|s) d(s)`` ``[S]``: the mass ``policy [S, A]`` moves in one step.

        Whatever does not depend on ``d`` is computed here, once, so that a loop applying the
        returned function (the visitation's sweeps) pays only for the work that does. This general
        form is :meth:`push` of the per-action masses ``π(a|·) d``; subclasses may override it with
        a faster exact one.
        """
        columns = tuple(policy[:, a] for a in range(self.num_actions))
        return lambda d: self.push([p * d for p in columns])


class TabularMDP(MDP):
    """An MDP with sparse transitions: successor indices and probabilities ``[S, A, K]``.

    ``P(s' | s, a) = sum_k probs[s, a, k] * [successors[s, a, k] == s']``. Entries with probability 0
    are padding. Build with :meth:`from_dense` or :meth:`from_transitions`.

    Args:
        successors: successor states ``[S, A, K]``, integers (stored as int32) in ``0..S-1`` where the
            probability is positive (a padding entry's successor is not checked).
        probs: their probabilities ``[S, A, K]`` (the float dtype), finite, ``>= 0``, each ``(s, a)`` row
            summing to 1 within 1e-6.
        discount: γ in ``[0, 1)``; 1 is allowed only with terminal states.
        start: the start distribution ``[S]`` (non-negative, summing to 1 within 1e-6); None: uniform.
        terminal: which states are terminal, booleans ``[S]``; None: none.

    Raises:
        InputError: ``successors`` and ``probs`` are not both ``[S, A, K]``, or (when concrete) ``S`` or ``A``
            is 0 or an entry above is out of range.
    """

    successors: jax.Array
    probs: jax.Array

    def __init__(
        self,
        successors: Any,
        probs: Any,
        *,
        discount: float,
        start: Any | None = None,
        terminal: Any | None = None,
    ):
        successors = jnp.asarray(successors, dtype=jnp.int32)
        probs = jnp.asarray(probs, dtype=float_dtype())
        if successors.ndim != 3 or successors.shape != probs.shape:
            raise InputError(
                "successors and probs must both have shape [S, A, K]; got "
                f"{tuple(successors.shape)} and {tuple(probs.shape)}"
            )
        num_states = successors.shape[0]
        self.successors = successors
        self.probs = probs
        self.discount, self.start, self.terminal = mdp_fields(num_states, discount, start, terminal)
        if is_concrete(self.successors, self.probs, self.discount, self.start, self.terminal):
            self._validate()

    def _validate(self) -> None:
        succ = np.asarray(self.successors)
        probs = np.asarray(self.probs, dtype=np.float64)
        num_states, num_actions, _ = succ.shape
        if num_states == 0 or num_actions == 0:
            raise InputError(f"an MDP needs at least one state and one action, got S={num_states}, A={num_actions}")
        bad = ~np.isfinite(probs) | (probs < 0)
        if bad.any():
            s, a, k = np.argwhere(bad)[0]
            raise InputError(f"transition probability P(.|s={s}, a={a}) entry {k} is {probs[s, a, k]}: must be finite and >= 0")
        bad = ((succ < 0) | (succ >= num_states)) & (probs > 0)
        if bad.any():
            s, a, k = np.argwhere(bad)[0]
            raise InputError(f"successor of (s={s}, a={a}) is state {succ[s, a, k]}, outside 0..{num_states - 1}")
        row_sums = probs.sum(axis=2)
        bad = np.abs(row_sums - 1.0) > ROW_SUM_TOL
        if bad.any():
            s, a = np.argwhere(bad)[0]
            raise InputError(f"transition row (s={s}, a={a}) sums to {row_sums[s, a]:.6g}, not 1")
        check_mdp_fields(self)

    @classmethod
    def from_dense(
        cls,
        transitions: Any,
        *,
        discount: float,
        start: Any | None = None,
        terminal: Any | None = None,
    ) -> "TabularMDP":
        """Build from a dense ``P[s, a, s']``; keeps, per ``(s, a)``, only successors with ``P > 0``."""
        p = np.asarray(transitions, dtype=np.float64)
        if p.ndim != 3 or p.shape[0] != p.shape[2]:
            raise InputError(f"dense transitions must have shape [S, A, S], got {p.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            s, a, s2 = np.argwhere(~np.isfinite(p) | (p < 0))[0]
            raise InputError(f"transition P(s'={s2} | s={s}, a={a}) is {p[s, a, s2]}: must be finite and >= 0")
        num_successors = max(1, int((p > 0).sum(axis=2).max()))
        # Sort each row by descending probability so the non-zero entries come first.
        order = np.argsort(-p, axis=2, kind="stable")[:, :, :num_successors]
        probs = np.take_along_axis(p, order, axis=2)
        successors = np.where(probs > 0, order, 0)
        return cls(successors, probs, discount=discount, start=start, terminal=terminal)

    @classmethod
    def from_transitions(
        cls,
        transitions: Sequence[tuple[int, int, int, float]],
        *,
        num_states: int,
        num_actions: int,
        discount: float,
        start: Any | None = None,
        terminal: Any | None = None,
    ) -> "TabularMDP":
        """Build from ``(s, a, s', p)`` tuples; repeated ``(s, a, s')`` entries add up."""
        rows: dict[tuple[int, int], dict[int, float]] = {}
        for i, entry in enumerate(transitions):
            if len(entry) != 4:
                raise InputError(f"transition {i} must be (s, a, s', p), got {entry!r}")
            s, a, s2, p = entry
            for name, value, size in (("s", s, num_states), ("a", a, num_actions), ("s'", s2, num_states)):
                if not 0 <= int(value) < size:
                    raise InputError(f"transition {i}: {name} = {value} is outside 0..{size - 1}")
            row = rows.setdefault((int(s), int(a)), {})
            row[int(s2)] = row.get(int(s2), 0.0) + float(p)
        missing = [(s, a) for s in range(num_states) for a in range(num_actions) if (s, a) not in rows]
        if missing:
            s, a = missing[0]
            raise InputError(f"no transitions given for (s={s}, a={a}) ({len(missing)} state-action pairs lack them)")
        k = max(len(row) for row in rows.values())
        successors = np.zeros((num_states, num_actions, k), np.int32)
        probs = np.zeros((num_states, num_actions, k), np.float64)
        for (s, a), row in rows.items():
            for j, (s2, p) in enumerate(sorted(row.items())):
                successors[s, a, j], probs[s, a, j] = s2, p
        return cls(successors, probs, discount=discount, start=start, terminal=terminal)

    @property
    def num_states(self) -> int:
        return self.successors.shape[0]

    @property
    def num_actions(self) -> int:
        return self.successors.shape[1]

    def backup(self, v: jax.Array) -> tuple[jax.Array, ...]:
        expected = jnp.sum(self.probs.astype(v.dtype) * v[self.successors], axis=2)
        return tuple(expected[:, a] for a in range(self.num_actions))

    def push(self, weights: Sequence[jax.Array]) -> jax.Array:
        w = jnp.stack(weights, axis=1)
        mass = self.probs.astype(w.dtype) * w[:, :, None]
        return jnp.zeros((self.num_states,), w.dtype).at[self.successors.ravel()].add(mass.ravel())

    def to_tabular(self) -> "TabularMDP":
        return self

    def to_dense(self) -> np.ndarray:
        num_states, num_actions, _ = self.successors.shape
        dense = np.zeros((num_states, num_actions, num_states))
        s_idx, a_idx = np.meshgrid(np.arange(num_states), np.arange(num_actions), indexing="ij")
        for k in range(self.successors.shape[2]):
            np.add.at(dense, (s_idx, a_idx, np.asarray(self.successors[:, :, k])), np.asarray(self.probs[:, :, k], np.float64))
        return dense
