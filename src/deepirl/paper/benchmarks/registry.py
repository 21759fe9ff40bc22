"""The benchmark registry: ``make("objectworld", seed=0, size=16)`` and friends.

A benchmark is a frozen config dataclass plus a builder ``build(config, *, key) -> GridWorld``.
Later code refers to benchmarks by name; users add their own with :func:`register` and check them
with :func:`deepirl.paper.benchmarks.contract.check_benchmark`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax

from .world import GridWorld, as_key
from ...errors import InputError

__all__ = ["BenchmarkEntry", "register", "registered", "get_benchmark", "world_config", "build_world", "make", "feature_depth"]


@dataclass(frozen=True)
class BenchmarkEntry:
    """A registered benchmark: its name, config dataclass type and builder."""

    name: str
    config_type: type
    build: Callable[..., GridWorld]
    description: str = ""

    def config(self, **overrides: Any) -> Any:
        """The default config with ``overrides`` applied; unknown names raise ``ValueError``."""
        options = [f.name for f in dataclasses.fields(self.config_type)]
        unknown = [name for name in overrides if name not in options]
        if unknown:
            raise InputError(f"{self.name} has no option {unknown[0]!r}; options: {', '.join(options)}")
        return self.config_type(**overrides)


_REGISTRY: dict[str, BenchmarkEntry] = {}


def register(
    name: str,
    config_type: type,
    build: Callable[..., GridWorld],
    *,
    description: str = "",
    replace: bool = False,
) -> BenchmarkEntry:
    """Register a benchmark under ``name``; ``build(config, *, key)`` must return a :class:`GridWorld`."""
    if not isinstance(name, str) or not name:
        raise InputError(f"a benchmark name must be a non-empty string, got {name!r}")
    if not dataclasses.is_dataclass(config_type) or not config_type.__dataclass_params__.frozen:
        raise InputError(f"config_type of {name!r} must be a frozen dataclass, got {config_type!r}")
    if name in _REGISTRY and not replace:
        raise InputError(f"a benchmark named {name!r} is already registered (pass replace=True to override it)")
    entry = BenchmarkEntry(name, config_type, build, description)
    _REGISTRY[name] = entry
    return entry


def registered() -> tuple[str, ...]:
    """Names of all registered benchmarks, in registration order."""
    return tuple(_REGISTRY)


def get_benchmark(name: str) -> BenchmarkEntry:
    if name not in _REGISTRY:
        raise InputError(f"unknown benchmark {name!r}; registered: {', '.join(_REGISTRY) or 'none'}")
    return _REGISTRY[name]


def world_config(name: str, **overrides: Any) -> Any:
    """The config of benchmark ``name`` with ``overrides``, e.g. ``world_config("objectworld", colours=4)``."""
    return get_benchmark(name).config(**overrides)


def _entry_for_config(config: Any) -> BenchmarkEntry:
    for entry in _REGISTRY.values():
        if type(config) is entry.config_type:
            return entry
    raise InputError(f"no registered benchmark takes a config of type {type(config).__name__}")


def build_world(config: Any, *, key: Any = None, seed: int | None = None) -> GridWorld:
    """The world of a registered benchmark's ``config``, drawn with ``key`` or from ``seed``."""
    return _entry_for_config(config).build(config, key=as_key(key=key, seed=seed))


def make(name: str, *, key: Any = None, seed: int | None = None, **overrides: Any) -> GridWorld:
    """Build benchmark ``name`` with config ``overrides`` from ``key`` or ``seed`` (exactly one).

    ``make("objectworld", seed=3, colours=4)`` is ``make_objectworld(ObjectworldConfig(colours=4),
    key=jax.random.key(3))``.

    Args:
        name: a registered benchmark: ``"objectworld"``, ``"binaryworld"`` or one added by :func:`register`.
        key: a JAX PRNG key to draw the world with.
        seed: a non-negative integer; the key is then ``jax.random.key(seed)``.
        **overrides: fields of the benchmark's config dataclass (e.g. ``size``, ``colours``); the rest default.

    Returns:
        The benchmark's :class:`GridWorld`: ``mdp`` (a grid MDP), ``reward_map [H, W]``, ``true_reward [S]``
        and ``features(kind) [H, W, D]``.

    Raises:
        InputError: an unknown name or config field, not exactly one of ``key`` and ``seed``, a bad key or
            seed, or a value the config refuses.
    """
    entry = get_benchmark(name)
    return entry.build(entry.config(**overrides), key=as_key(key=key, seed=seed))


def feature_depth(config: Any, kind: str) -> int:
    """D, the depth of the ``kind`` features of ``config``'s worlds (every world of a config has the
    same): found by tracing a world's construction (``jax.eval_shape``), which computes nothing, and
    remembered per builder, config and kind (a sweep asks once per cell)."""
    build = _entry_for_config(config).build
    try:
        hash(config)
    except TypeError:  # a user's config with a list field: traced every time
        return _traced_depth(build, config, kind)
    return _cached_depth(build, config, kind)


def _traced_depth(build: Callable[..., GridWorld], config: Any, kind: str) -> int:
    shape = jax.eval_shape(lambda key: build(config, key=key).features(kind), jax.random.key(0)).shape
    return int(shape[-1])


_cached_depth = functools.lru_cache(maxsize=256)(_traced_depth)
