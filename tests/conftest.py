"""Shared fixtures: float64 mode and seeded random MDPs with their dense NumPy oracles; one
compilation cache for the whole test run."""

from __future__ import annotations

import os
import shutil
import tempfile

import jax
import numpy as np
import pytest

import deepirl

# (states, actions) of the random MDPs; few distinct shapes keep jit compilations few.
RANDOM_SHAPES = [(6, 2), (9, 4), (12, 3), (7, 5)]
SEEDS_PER_SHAPE = 15  # 4 x 15 = 60 random MDPs


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def random_dense_mdp(rng: np.random.Generator, num_states: int, num_actions: int, *, terminal: bool = False):
    """A dense random MDP: sparse-ish rows (some zeros), discount in [0.5, 0.95]."""
    p = rng.gamma(0.5, size=(num_states, num_actions, num_states))
    p *= rng.random(p.shape) < 0.6
    p[np.arange(num_states), :, rng.integers(num_states, size=num_states)] += 0.1  # no empty row
    p /= p.sum(axis=2, keepdims=True)
    discount = float(rng.uniform(0.5, 0.95))
    term = np.zeros(num_states, bool)
    if terminal:
        term[rng.choice(num_states, size=max(1, num_states // 4), replace=False)] = True
    return p, discount, term


def tabular_from_dense(p: np.ndarray, discount: float, terminal=None) -> deepirl.TabularMDP:
    """Every successor listed (K = S), so all MDPs of one shape share one compiled solver."""
    num_states, num_actions, _ = p.shape
    successors = np.broadcast_to(np.arange(num_states), p.shape)
    return deepirl.TabularMDP(successors, p, discount=discount, terminal=terminal)


def random_cases(terminal: bool = False):
    """Yields (rng, dense P, discount, terminal mask) for all random MDPs of the suite."""
    for shape_index, (num_states, num_actions) in enumerate(RANDOM_SHAPES):
        for seed in range(SEEDS_PER_SHAPE):
            rng = np.random.default_rng(1000 * shape_index + seed)
            p, discount, term = random_dense_mdp(rng, num_states, num_actions, terminal=terminal)
            yield rng, p, discount, term


#: The environment variable naming the run's compilation cache (JAX reads it when imported).
CACHE_VARIABLE = "JAX_COMPILATION_CACHE_DIR"


def pytest_configure(config):
    """One persistent compilation cache for the run, in a fresh temporary directory: the test workers
    and the command-line tests' subprocesses inherit its name, so a program one process compiled is
    loaded by the others instead of compiled again (compiling is most of a small fit's time). Fresh
    each run, so every run's time is that of a clean machine."""
    if CACHE_VARIABLE not in os.environ:  # the first process of the run: workers inherit the variable
        os.environ[CACHE_VARIABLE] = tempfile.mkdtemp(prefix="deepirl-tests-jax-cache-")
        config._deepirl_cache_owner = True
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
    jax.config.update("jax_compilation_cache_dir", os.environ[CACHE_VARIABLE])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


def pytest_unconfigure(config):
    if getattr(config, "_deepirl_cache_owner", False):
        shutil.rmtree(os.environ.pop(CACHE_VARIABLE), ignore_errors=True)


def _mapping_limit() -> int:
    """The kernel's limit on one process's memory mappings (vm.max_map_count; 65,530 by default)."""
    try:
        with open("/proc/sys/vm/max_map_count") as limit:
            return int(limit.read())
    except (OSError, ValueError):  # not Linux: the default
        return 65_530


#: Mappings above which the compiled programs are dropped between modules: half the limit, which
#: leaves room for several modules (one adds up to ~6,000). Each clear costs 3-5 s and the programs
#: later modules would have reused; at a quarter of the limit a run cleared five times.
MAPPINGS_BEFORE_CLEARING = _mapping_limit() // 2


def _mappings() -> int:
    try:
        with open("/proc/self/maps") as maps:
            return sum(1 for _ in maps)
    except OSError:  # not Linux: no such limit to watch
        return 0


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop JAX's compiled programs after a test module once the process holds many memory mappings.

    One process runs the whole suite, and every compiled CPU program keeps its own mappings; by the
    last modules their count reached the kernel's limit (vm.max_map_count, 65,530 here) and the
    process died with a segmentation fault (one module adds up to ~6,000). Clearing only past a
    threshold keeps the programs that later modules reuse.
    """
    yield
    if _mappings() > MAPPINGS_BEFORE_CLEARING:
        jax.clear_caches()
