"""What every grid benchmark instance shares: an MDP, a true reward map and named feature maps.

A world is a frozen pytree (an Equinox module): its configuration and sizes are static, its arrays
are leaves, so ``jax.vmap`` over keys builds a batch of worlds of one shape in one compilation.
Reward and feature maps follow the library's grid convention: ``[H, W]`` and ``[H, W, D]``, which
reshape row-major to ``[S]`` and ``[S, D]`` (``s = row * width + col``).
"""

from __future__ import annotations

import abc
import numbers
from typing import Any, ClassVar

import equinox as eqx
import jax

from ...errors import InputError
from ...grid import GridMDP, grid_mdp
from ...validation import check_key

__all__ = ["GridWorld", "as_key"]


class GridWorld(eqx.Module):
    """A benchmark instance: ``mdp`` (a :class:`~deepirl.grid.GridMDP`), ``reward_map [H, W]`` and features.

    Subclasses name their feature kinds in ``feature_kinds`` and implement :meth:`_features`.
    """

    mdp: GridMDP
    reward_map: jax.Array

    feature_kinds: ClassVar[tuple[str, ...]] = ()
    default_feature_kind: ClassVar[str] = ""

    @property
    def height(self) -> int:
        return self.mdp.height

    @property
    def width(self) -> int:
        return self.mdp.width

    @property
    def true_reward(self) -> jax.Array:
        """The true state reward ``[S]`` (row-major flattening of ``reward_map``)."""
        return self.reward_map.reshape(-1)

    def features(self, kind: str | None = None) -> jax.Array:
        """Feature map ``[H, W, D]`` of one kind (default: ``default_feature_kind``)."""
        kind = self.default_feature_kind if kind is None else kind
        if kind not in self.feature_kinds:
            raise InputError(
                f"{type(self).__name__} has no feature kind {kind!r}; kinds: {', '.join(self.feature_kinds)}"
            )
        return self._features(kind)

    def feature_matrix(self, kind: str | None = None) -> jax.Array:
        """Features of one kind as ``[S, D]``, rows in state order."""
        maps = self.features(kind)
        return maps.reshape(self.height * self.width, maps.shape[-1])

    def all_features(self) -> dict[str, jax.Array]:
        """Every feature kind, ``{kind: [H, W, D]}``."""
        return {kind: self._features(kind) for kind in self.feature_kinds}

    @abc.abstractmethod
    def _features(self, kind: str) -> jax.Array:
        """The ``[H, W, D]`` map of a kind already known to be in ``feature_kinds``."""


def as_key(*, key: Any = None, seed: Any = None) -> Any:
    """The key from exactly one of ``key`` (a PRNG key) or ``seed`` (a non-negative integer)."""
    if (key is None) == (seed is None):
        raise InputError("give exactly one of key= (a JAX PRNG key) or seed= (an integer)")
    if key is not None:
        check_key(key)
        return key
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    return jax.random.key(int(seed))


# --- shared by the benchmark builders -------------------------------------------------------------


def square_grid(config: Any) -> GridMDP:
    """The ``size x size`` grid MDP with the config's ``determinism`` and ``discount``."""
    return grid_mdp(config.size, config.size, determinism=config.determinism, discount=config.discount)
