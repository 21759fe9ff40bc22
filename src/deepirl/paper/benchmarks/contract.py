"""The benchmark contract: what every registered benchmark must satisfy, as a runnable battery.

A benchmark passes when its worlds are well formed (a grid MDP, a finite ``[H, W]`` reward and
finite ``[H, W, D]`` features of every kind), its MDP is row-stochastic with stencil operators
that agree with its tabular form, and its builder is a pure function of the key: the same key
gives the same world bit for bit, different keys give different worlds, and the builder can be
jitted and vmapped over keys. Check your own benchmark with::

    register("mine", MyConfig, make_mine)
    check_benchmark("mine")
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ...errors import InputError
from ...mdp import ROW_SUM_TOL
from ...grid import GridMDP
from .registry import BenchmarkEntry, get_benchmark
from .world import GridWorld

__all__ = ["ContractViolation", "CHECKS", "check_benchmark"]

# Operators evaluated in float32 agree with the float64 tabular reference to about this much.
_OPERATOR_RTOL = 1e-5


class ContractViolation(AssertionError):
    """A benchmark broke its contract; the message names the benchmark, the check and the defect."""


def _require(condition: Any, message: str) -> None:
    if not bool(condition):
        raise ContractViolation(message)


def _world_arrays(world: GridWorld) -> Any:
    """The world together with every feature map: what "the same world" has to reproduce."""
    return (world, world.all_features())


def _differences(a: Any, b: Any, *, exact: bool) -> list[str]:
    """Descriptions of the leaves where two pytrees differ (structure and static fields included)."""
    leaves_a, structure_a = jax.tree_util.tree_flatten_with_path(a)
    leaves_b, structure_b = jax.tree_util.tree_flatten_with_path(b)
    if structure_a != structure_b:
        return ["the pytree structures (or static fields) differ"]
    found = []
    for (path, x), (_, y) in zip(leaves_a, leaves_b):
        x, y = np.asarray(x), np.asarray(y)
        name = jax.tree_util.keystr(path)
        if x.shape != y.shape or x.dtype != y.dtype:
            found.append(f"{name}: {x.shape} {x.dtype} vs {y.shape} {y.dtype}")
        elif exact or not np.issubdtype(x.dtype, np.inexact):
            if not np.array_equal(x, y):
                found.append(f"{name}: {int(np.sum(x != y))} entries differ")
        elif not np.allclose(x, y, rtol=_OPERATOR_RTOL, atol=0.0):
            found.append(f"{name}: max difference {float(np.max(np.abs(x - y))):.3g}")
    return found


def check_well_formed(entry: BenchmarkEntry, config: Any, keys: Sequence[Any]) -> None:
    """A :class:`GridWorld` on a :class:`GridMDP`, finite ``[H, W]`` reward, finite ``[H, W, D]`` features."""
    world = entry.build(config, key=keys[0])
    _require(isinstance(world, GridWorld), f"build returned {type(world).__name__}, not a GridWorld")
    _require(isinstance(world.mdp, GridMDP), f"world.mdp is {type(world.mdp).__name__}, not a GridMDP")
    shape = (world.height, world.width)
    reward = np.asarray(world.reward_map)
    _require(reward.shape == shape, f"reward_map has shape {reward.shape}, expected {shape}")
    _require(np.issubdtype(reward.dtype, np.floating), f"reward_map has dtype {reward.dtype}, expected a float")
    _require(np.all(np.isfinite(reward)), "reward_map holds non-finite values")
    _require(len(world.feature_kinds) > 0, "the world names no feature kinds")
    _require(
        world.default_feature_kind in world.feature_kinds,
        f"default feature kind {world.default_feature_kind!r} is not one of {world.feature_kinds}",
    )
    for kind, maps in world.all_features().items():
        maps = np.asarray(maps)
        _require(maps.ndim == 3 and maps.shape[:2] == shape, f"features {kind!r} have shape {maps.shape}, expected {shape} + (D,)")
        _require(np.all(np.isfinite(maps)), f"features {kind!r} hold non-finite values")


def check_row_stochastic(entry: BenchmarkEntry, config: Any, keys: Sequence[Any]) -> None:
    """Transition rows are distributions; stencil ``backup``/``push`` match the tabular form and conserve mass."""
    mdp = entry.build(config, key=keys[0]).mdp
    tabular = mdp.to_tabular()
    probs = np.asarray(tabular.probs, np.float64)
    successors = np.asarray(tabular.successors)
    _require(np.all(probs >= 0), "a transition probability is negative")
    worst = np.max(np.abs(probs.sum(axis=2) - 1.0))
    _require(worst <= ROW_SUM_TOL, f"a transition row sums to 1 ± {worst:.3g}")
    _require(np.all((successors >= 0) & (successors < mdp.num_states)), "a successor index is out of range")

    rng = np.random.default_rng(0)
    values = rng.normal(size=mdp.num_states)
    expected = np.sum(probs * values[successors], axis=2)  # [S, A]
    stencil = np.stack([np.asarray(x, np.float64) for x in mdp.backup(jnp.asarray(values, jnp.float32))], axis=1)
    _require(
        np.allclose(stencil, expected, rtol=_OPERATOR_RTOL, atol=_OPERATOR_RTOL * np.abs(values).max()),
        "backup disagrees with the tabular transitions",
    )
    weights = rng.uniform(size=(mdp.num_states, mdp.num_actions))
    pushed = np.asarray(mdp.push_state_action(jnp.asarray(weights, jnp.float32)), np.float64)
    _require(np.isclose(pushed.sum(), weights.sum(), rtol=_OPERATOR_RTOL), "push does not conserve mass")
    # push is the transpose of backup: <push(w), v> = Σ_a <w_a, backup(v)_a>.
    _require(
        np.isclose(pushed @ values, np.sum(weights * expected), rtol=1e-4, atol=1e-4 * np.abs(weights * expected).sum()),
        "push is not the transpose of backup",
    )


def check_deterministic(entry: BenchmarkEntry, config: Any, keys: Sequence[Any]) -> None:
    """The same key gives the same world bit for bit; different keys give different worlds."""
    first = _world_arrays(entry.build(config, key=keys[0]))
    again = _world_arrays(entry.build(config, key=keys[0]))
    diffs = _differences(first, again, exact=True)
    _require(not diffs, "two builds with one key differ: " + "; ".join(diffs[:3]))
    others = [_world_arrays(entry.build(config, key=k)) for k in keys[1:]]
    _require(
        not others or any(_differences(first, other, exact=True) for other in others),
        f"{len(keys)} different keys all built the same world: the key is ignored",
    )


def check_jittable(entry: BenchmarkEntry, config: Any, keys: Sequence[Any]) -> None:
    """``jax.jit`` of the builder (config closed over) reproduces the eager world."""
    jitted = jax.jit(lambda key: _world_arrays(entry.build(config, key=key)))(keys[0])
    eager = _world_arrays(entry.build(config, key=keys[0]))
    diffs = _differences(jitted, eager, exact=False)
    _require(not diffs, "the jitted builder disagrees with the eager one: " + "; ".join(diffs[:3]))


def check_vmappable(entry: BenchmarkEntry, config: Any, keys: Sequence[Any]) -> None:
    """``jax.vmap`` of the builder over keys gives, slice by slice, the worlds built one at a time."""
    batched = jax.vmap(lambda key: _world_arrays(entry.build(config, key=key)))(jnp.stack(list(keys)))
    for i, key in enumerate(keys):
        single = _world_arrays(entry.build(config, key=key))
        diffs = _differences(jax.tree_util.tree_map(lambda x: x[i], batched), single, exact=False)
        _require(not diffs, f"slice {i} of the vmapped builder disagrees: " + "; ".join(diffs[:3]))


#: The battery, by name; each check takes ``(entry, config, keys)`` and raises ContractViolation.
CHECKS: dict[str, Callable[[BenchmarkEntry, Any, Sequence[Any]], None]] = {
    "well_formed": check_well_formed,
    "row_stochastic": check_row_stochastic,
    "deterministic": check_deterministic,
    "jittable": check_jittable,
    "vmappable": check_vmappable,
}


def check_benchmark(
    benchmark: str | BenchmarkEntry,
    *,
    config: Any = None,
    seeds: Sequence[int] = (0, 1, 2),
    checks: Sequence[str] | None = None,
) -> None:
    """Run the contract battery (all of :data:`CHECKS`, or the named ``checks``) on one benchmark.

    ``benchmark`` is a registered name or an unregistered :class:`BenchmarkEntry`; ``config``
    defaults to the benchmark's defaults; worlds are drawn from ``jax.random.key(seed)`` for each
    of ``seeds`` (at least two). Raises :class:`ContractViolation` on the first broken check.
    """
    entry = get_benchmark(benchmark) if isinstance(benchmark, str) else benchmark
    config = entry.config() if config is None else config
    if len(seeds) < 2:
        raise InputError(f"the contract needs at least two seeds, got {list(seeds)}")
    names = list(CHECKS) if checks is None else list(checks)
    unknown = [n for n in names if n not in CHECKS]
    if unknown:
        raise InputError(f"unknown contract check {unknown[0]!r}; checks: {', '.join(CHECKS)}")
    keys = [jax.random.key(int(s)) for s in seeds]
    for name in names:
        try:
            CHECKS[name](entry, config, keys)
        except ContractViolation as violation:
            raise ContractViolation(f"{entry.name}: {name}: {violation}") from None
