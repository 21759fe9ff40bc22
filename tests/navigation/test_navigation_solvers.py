"""The goal-conditioned solves' speed-ups give the same answers: the wandering values (a start for
every goal of a map) against a dense reference, solves started from them against cold ones, and the
batched likelihood of a step with either start."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from deepirl.errors import InputError
from deepirl.navigation import paths as W
from deepirl.navigation import path_likelihood as L
from deepirl.planning.goal import grid_policy as P
from deepirl.planning.goal import grid_values as V
from deepirl.navigation.config import NavigationConfig, starts_from_wandering
from deepirl.planning.goal.grid_moves import moves


def ref_wander(reward, valid, connectivity, discount, tol=1e-12):
    """W(s) = r(s) + log sum_a exp(discount W(next)), by explicit loops (no goal)."""
    h, w = reward.shape
    deltas = moves(connectivity)
    has_move = np.zeros((h, w), bool)
    for i in range(h):
        for j in range(w):
            has_move[i, j] = valid[i, j] and any(
                0 <= i + dr < h and 0 <= j + dc < w and valid[i + dr, j + dc] for dr, dc in deltas)
    v = np.where(has_move, 0.0, -np.inf)
    for _ in range(100_000):
        new = np.full((h, w), -np.inf)
        for i in range(h):
            for j in range(w):
                if not has_move[i, j]:
                    continue
                terms = [discount * v[i + dr, j + dc] for dr, dc in deltas
                         if 0 <= i + dr < h and 0 <= j + dc < w and has_move[i + dr, j + dc]]
                m = max(terms)
                new[i, j] = reward[i, j] + m + math.log(sum(math.exp(t - m) for t in terms))
        done = np.all(np.abs(new[has_move] - v[has_move]) <= tol)
        v = new
        if done:
            return v
    raise AssertionError("reference did not converge")


def _walled(rng, shape):
    valid = rng.random(shape) >= 0.15
    valid[:, shape[1] - 3] = False  # the last two columns cannot reach a goal left of the wall
    valid[0, 0] = True
    valid[0, 1] = valid[1, 0] = valid[1, 1] = False  # an isolated cell: no move, no value
    return valid


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("solver", ["jacobi", "fast-sweeping"])
def test_wander_values_match_dense_reference(x64, connectivity, solver):
    rng = np.random.default_rng(connectivity)
    # The map shape and solve settings of the start-from-wandering test at discount 0.9: one compiled
    # wandering solve per connectivity and solver for both tests.
    shape = (12, 16)
    valid = _walled(rng, shape)
    reward = -rng.uniform(0.5, 3.0, shape)
    sol = V.wander_values(reward, valid, connectivity=connectivity, discount=0.9, tol=1e-11, max_iter=50_000, solver=solver)
    ref = ref_wander(reward, valid, connectivity, 0.9)
    assert bool(sol.converged)
    np.testing.assert_array_equal(np.isfinite(np.asarray(sol.values)), np.isfinite(ref))
    fin = np.isfinite(ref)
    np.testing.assert_allclose(np.asarray(sol.values)[fin], ref[fin], rtol=0, atol=1e-8)


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("discount", [0.9, 0.99])
@pytest.mark.parametrize("solver", ["jacobi", "fast-sweeping"])
def test_start_from_wandering_gives_the_cold_values_likelihood_and_gradient(x64, connectivity, discount, solver):
    """Started from the map's wandering values, a solve reaches the cold solve's values (cells that
    cannot reach the goal stay -inf), likelihood and gradient."""
    rng = np.random.default_rng(int(discount * 100) + connectivity)
    for _ in range(3):
        shape = (12, 16)
        valid = _walled(rng, shape)
        reward = -jnp.asarray(rng.uniform(0.5, 5.0, shape))
        cells = [(int(rng.integers(2, 12)), int(rng.integers(2, 12)))]
        while len(cells) < 8:
            dr, dc = moves(connectivity)[int(rng.integers(connectivity))]
            nxt = (cells[-1][0] + dr, cells[-1][1] + dc)
            if 0 <= nxt[0] < 12 and 2 <= nxt[1] < 12 and nxt not in cells:
                cells.append(nxt)
        cells = np.array(cells)
        valid[cells[:, 0], cells[:, 1]] = True  # the path's cells join up: they reach the goal
        valid_j = jnp.asarray(valid)
        left, entered = W.path_counts(cells, shape, connectivity=connectivity)
        goal = jnp.asarray(cells[-1])
        settings = dict(connectivity=connectivity, discount=discount, tol=1e-11, max_iter=50_000, solver=solver)
        start = V.wander_values(reward, valid_j, **settings).values
        out = {}
        for name, begin in (("cold", None), ("wander", start)):
            values = V.goal_values(reward, valid_j, goal, start=begin, **settings)

            def ll(r, begin=begin):
                return L.goal_log_likelihood_and_status(r, valid_j, goal, left, entered, start=begin,
                                                        visitation_tol=1e-11, **settings)

            (value, status), grad = jax.value_and_grad(ll, has_aux=True)(reward)
            assert bool(values.converged) and bool(status.converged)
            out[name] = (np.asarray(values.values), float(value), np.asarray(grad))
        (v_c, ll_c, g_c), (v_w, ll_w, g_w) = out["cold"], out["wander"]
        np.testing.assert_array_equal(np.isfinite(v_w), np.isfinite(v_c))
        assert not np.isfinite(v_w[:, shape[1] - 2:]).any() and not np.isfinite(v_w[0, 0])
        fin = np.isfinite(v_c)
        np.testing.assert_allclose(v_w[fin], v_c[fin], rtol=0, atol=1e-7)
        assert abs(ll_w - ll_c) / (len(cells) - 1) <= 1e-7
        assert np.abs(g_w - g_c).sum() <= 1e-6 * np.abs(g_c).sum()


def test_start_from_wandering_saves_sweeps_beyond_the_horizon():
    """A corridor six times the discount's horizon: cold, its far end converges at the discount's rate
    from -inf; started from the wandering values it is nearly right from the start, and the solve
    takes about half the sweeps (those the cells near the goal need)."""
    reward = -np.full((3, 600), 3.0)
    valid = np.zeros((3, 600), bool)
    valid[1] = True
    goal = np.array([1, 0])
    settings = dict(discount=0.99, tol=1e-5, max_iter=20_000, solver="fast-sweeping")
    cold = V.goal_values(reward, valid, goal, **settings)
    warm = V.goal_values(reward, valid, goal, start=V.wander_values(reward, valid, **settings).values, **settings)
    assert bool(cold.converged) and bool(warm.converged)
    assert int(warm.sweeps) * 1.8 <= int(cold.sweeps)
    # both within the stopping rule's bound of the fixed point: (tol + 8 ulps) gamma / (1 - gamma)
    largest = float(np.max(np.abs(np.asarray(cold.values)[valid])))
    bound = (1e-5 + 8 * np.finfo(np.float32).eps * largest) * 0.99 / 0.01
    np.testing.assert_allclose(np.asarray(warm.values), np.asarray(cold.values), rtol=0, atol=2 * bound)


def test_wandering_needs_a_discount_below_one():
    reward, valid = -np.full((4, 4), 3.0), np.ones((4, 4), bool)
    with pytest.raises(InputError, match="discount below 1"):
        V.wander_values(reward, valid, discount=1.0)
    with pytest.raises(InputError, match="discount below 1"):
        V.goal_values(reward, valid, np.array([0, 0]), discount=1.0, start=np.zeros((4, 4)))
    with pytest.raises(InputError, match="start must have the reward's shape"):
        V.goal_values(reward, valid, np.array([0, 0]), discount=0.9, start=np.zeros((3, 4)))


def test_solve_start_setting_and_its_auto_rule():
    with pytest.raises(InputError, match="solve_start must be one of"):
        NavigationConfig(solve_start="warm")
    with pytest.raises(InputError, match="solver must be one of"):
        NavigationConfig(solver="newton")
    auto = NavigationConfig(discount=0.99)
    assert not auto.starts_from_wandering(100) and auto.starts_from_wandering(101)
    assert not NavigationConfig(discount=1.0, solve_start="wander").starts_from_wandering(500)
    assert NavigationConfig(solve_start="wander").starts_from_wandering(8)
    assert not starts_from_wandering(NavigationConfig(solve_start="cold").solver_settings(), 1000)


def test_a_step_gives_the_same_likelihood_from_either_start():
    from deepirl.navigation.batches import prepare_maps
    from deepirl.navigation.data import dataset_from_arrays
    from deepirl.navigation.likelihood import negative_log_likelihood
    from deepirl.navigation.fit import initial_network
    from deepirl.planning.goal.grid_moves import moves as move_set

    # 5 maps of one goal in one step: 6 map slots, one of them padding, whose wandering solve is
    # skipped (the goals solved one after another, the CPU's default). Random features and a random
    # walk per map (no town generation: its planner and sampler would compile programs this test does
    # not check); the likelihood's solves see 20x24 maps as before.
    rng = np.random.default_rng(1)
    maps, paths = {}, {}
    for i in range(5):
        maps[f"m{i}"] = rng.random((20, 24, 3)).astype(np.float32)
        cells = [(int(rng.integers(20)), int(rng.integers(24)))]
        while len(cells) < 10:
            dr, dc = move_set(8)[int(rng.integers(8))]
            nxt = (cells[-1][0] + dr, cells[-1][1] + dc)
            if 0 <= nxt[0] < 20 and 0 <= nxt[1] < 24 and nxt not in cells:
                cells.append(nxt)
        paths[f"m{i}-0"] = (f"m{i}", cells)
    data = dataset_from_arrays(maps, paths)
    results = {}
    for start, solves in (("cold", "map"), ("wander", "map")):
        config = NavigationConfig(solve_start=start, tol=1e-5, goal_solves=solves)
        prepared = prepare_maps(data, config.bucket)
        network = initial_network(prepared, config, data.num_channels, 4.0)
        results[start, solves] = negative_log_likelihood(network, prepared, config, tally=True)
    cold, moves, tally = results["cold", "map"]
    assert len(prepared) == 5 and tally.capped == 0
    for nll, other_moves, other_tally in results.values():
        assert other_moves == moves and other_tally.capped == 0
        assert abs(nll - cold) <= 1e-5
