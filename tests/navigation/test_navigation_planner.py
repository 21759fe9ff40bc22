"""The goal-conditioned planner on grid maps (deepirl.planning.goal) and the paths' likelihood
(deepirl.navigation.path_likelihood): values against a dense NumPy reference, unreachable cells, the
likelihood and its custom gradient, the forecast against Monte-Carlo paths, vmap over padded maps,
divergence, paths and the modified Hausdorff distance."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from deepirl.errors import DivergedError, InputError
from deepirl.navigation import paths as W
from deepirl.navigation import path_likelihood as L
from deepirl.planning.goal import grid_policy as P
from deepirl.planning.goal import grid_values as V
from deepirl.planning.goal.grid_moves import moves

SHAPE = (6, 7)


# ----------------------------------------------------------------------------------------------
# dense references (explicit loops over cells and moves)


def ref_values(reward, valid, goal, connectivity, discount, tol=1e-12, max_iter=100_000):
    h, w = reward.shape
    v = np.full((h, w), -np.inf)
    v[goal] = 0.0
    for _ in range(max_iter):
        new = np.full((h, w), -np.inf)
        new[goal] = 0.0
        for i in range(h):
            for j in range(w):
                if not valid[i, j] or (i, j) == goal:
                    continue
                terms = []
                for dr, dc in moves(connectivity):
                    a, b = i + dr, j + dc
                    if 0 <= a < h and 0 <= b < w and valid[a, b] and np.isfinite(v[a, b]):
                        terms.append(discount * v[a, b])
                if terms:
                    m = max(terms)
                    new[i, j] = reward[i, j] + m + math.log(sum(math.exp(t - m) for t in terms))
        same = np.array_equal(np.isfinite(new), np.isfinite(v))
        both = np.isfinite(new) & np.isfinite(v)
        done = same and np.all(np.abs(new[both] - v[both]) <= tol)
        v = new
        if done:
            return v
    raise AssertionError("reference did not converge")


def ref_step_log_pi(reward, v, discount, a, b):
    """log pi of the move a -> b under values v."""
    return reward[a] + discount * v[b] - v[a]


def random_map(seed, shape=SHAPE, invalid_fraction=0.15, low=0.5, high=2.0):
    rng = np.random.default_rng(seed)
    valid = rng.random(shape) >= invalid_fraction
    cells = np.argwhere(valid)
    goal = tuple(int(x) for x in cells[rng.integers(len(cells))])
    cost = rng.uniform(low, high, size=shape)
    return -cost, valid, goal


# ----------------------------------------------------------------------------------------------
# (1) values and policy against the reference


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("discount", [0.9, 1.0])
def test_values_match_dense_reference(x64, connectivity, discount):
    # with discount 1 the costs exceed log K, so the path partition function is finite
    low = 0.5 if discount < 1 else math.log(connectivity) + 0.5
    for seed in range(3):
        reward, valid, goal = random_map(seed, low=low, high=low + 1.5)
        expected = ref_values(reward, valid, goal, connectivity, discount)
        sol = V.goal_values(reward, valid, np.array(goal), connectivity=connectivity, discount=discount, tol=1e-12)
        assert bool(sol.converged) and not bool(sol.diverged)
        got = np.asarray(sol.values)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(np.isfinite(got), np.isfinite(expected))
        fin = np.isfinite(expected)
        np.testing.assert_allclose(got[fin], expected[fin], rtol=0, atol=1e-9)
        assert np.all(got[~valid] == -np.inf)
        # the policy: reference per move, and a distribution in every finite non-goal cell
        lp = np.asarray(P.log_policy(reward, got, valid, connectivity=connectivity, discount=discount, goal=goal))
        h, w = reward.shape
        for k, (dr, dc) in enumerate(moves(connectivity)):
            for i in range(h):
                for j in range(w):
                    a, b = (i, j), (i + dr, j + dc)
                    ok = (
                        fin[a] and a != goal and 0 <= b[0] < h and 0 <= b[1] < w and valid[b] and np.isfinite(expected[b])
                    )
                    if ok:
                        assert abs(lp[k, i, j] - ref_step_log_pi(reward, expected, discount, a, b)) < 1e-9
                    else:
                        assert lp[k, i, j] == -np.inf
        rows = fin.copy()
        rows[goal] = False
        np.testing.assert_allclose(np.exp(lp).sum(axis=0)[rows], 1.0, atol=1e-12)


def test_float32_follows_reward_dtype():
    reward, valid, goal = random_map(7)
    sol = V.goal_values(reward.astype(np.float32), valid, np.array(goal))
    assert sol.values.dtype == jnp.float32 and bool(sol.converged)
    expected = ref_values(reward, valid, goal, 8, 0.99, tol=1e-10)
    fin = np.isfinite(expected)
    # float32 rounding in a fixed point of rate 0.99: about eps |V| / (1 - discount) ~ 1e-3 at |V| ~ 70
    np.testing.assert_allclose(np.asarray(sol.values)[fin], expected[fin], rtol=3e-5, atol=1e-4)


# ----------------------------------------------------------------------------------------------
# (2) unreachable cells


def test_walled_off_cells_stay_minus_inf():
    valid = np.ones((7, 7), bool)
    valid[:, 3] = False  # a wall of invalid cells splits the map
    reward = -np.ones((7, 7))
    sol = V.goal_values(reward, valid, np.array([2, 1]), discount=0.95)
    v = np.asarray(sol.values)
    assert bool(sol.converged) and not bool(sol.diverged)
    assert np.all(np.isfinite(v[:, :3]))
    assert np.all(v[:, 3:] == -np.inf)
    lp = np.asarray(P.log_policy(reward, v, valid, discount=0.95))
    assert np.all(lp[:, :, 3:] == -np.inf)
    # no move of the left part crosses the wall
    assert np.all(lp[:, :, 2][[3, 5, 7]] == -np.inf)  # right, up-right, down-right from column 2
    # a path from the right side has likelihood -inf
    left, entered = W.path_counts(np.array([[2, 4], [2, 5]]), (7, 7))
    assert L.goal_log_likelihood(reward, valid, np.array([2, 1]), left, entered) == -np.inf


# ----------------------------------------------------------------------------------------------
# (3) gradient of the likelihood vs finite differences


@pytest.mark.parametrize("discount", [0.9, 1.0])
def test_likelihood_gradient_matches_finite_differences(x64, discount):
    shape = (5, 5)
    rng = np.random.default_rng(3)
    valid = np.ones(shape, bool)
    valid[2, 2] = False
    low = 2.5 if discount < 1 else math.log(8) + 0.8  # soft values below 0: the goal attracts
    reward = -rng.uniform(low, low + 1.0, size=shape)
    goal, start = np.array([0, 1]), np.array([4, 3])
    settings = dict(connectivity=8, discount=discount, tol=1e-13, visitation_tol=1e-13)
    paths = W.sample_paths(
        jax.random.PRNGKey(1), reward, valid, start, goal, 3, discount=discount, tol=1e-13, max_steps=200
    )
    paths.append(np.array([[1, 1], [0, 1]]))
    assert all(tuple(p[-1]) == (0, 1) for p in paths) and max(len(p) for p in paths) > 3
    left, entered = W.batch_counts(paths, shape)

    def f(r):
        return L.goal_log_likelihood(r, valid, goal, left, entered, **settings)

    grad = np.asarray(jax.jit(jax.grad(f))(jnp.asarray(reward)))
    f_jit = jax.jit(f)
    h = 1e-5
    fd = np.zeros(shape)
    for i in range(shape[0]):
        for j in range(shape[1]):
            e = np.zeros(shape)
            e[i, j] = h
            fd[i, j] = (float(f_jit(reward + e)) - float(f_jit(reward - e))) / (2 * h)
    np.testing.assert_allclose(grad, fd, atol=1e-6)
    assert np.abs(grad).max() > 0.1
    assert grad[2, 2] == 0.0


def test_gradient_discount_one_single_path_is_mu_minus_expected_visitation(x64):
    shape = (5, 5)
    rng = np.random.default_rng(4)
    valid = np.ones(shape, bool)
    reward = -rng.uniform(3.0, 4.0, size=shape)
    goal, start = np.array([0, 0]), np.array([4, 4])
    path = np.array([[4, 4], [3, 3], [3, 2], [2, 1], [1, 1], [0, 0]])
    left, entered = W.path_counts(path, shape)
    grad = jax.grad(L.goal_log_likelihood)(
        jnp.asarray(reward), valid, goal, left, entered, discount=1.0, tol=1e-13, visitation_tol=1e-13
    )
    ev, status = P.expected_visitation(reward, valid, start, goal, discount=1.0, tol=1e-13, visitation_tol=1e-13)
    assert bool(status.converged)
    np.testing.assert_allclose(np.asarray(grad), left - np.asarray(ev), atol=1e-10)


# ----------------------------------------------------------------------------------------------
# (4) forecast vs Monte-Carlo


def test_expected_visitation_matches_monte_carlo():
    shape = (5, 5)
    rng = np.random.default_rng(5)
    valid = np.ones(shape, bool)
    valid[1, 3] = False
    reward = -rng.uniform(1.5, 3.0, size=shape)
    start, goal = np.array([4, 4]), np.array([0, 0])
    ev, status = P.expected_visitation(reward, valid, start, goal, discount=0.9)
    ev = np.asarray(ev)
    assert bool(status.converged)
    n = 4000
    paths = W.sample_paths(jax.random.PRNGKey(0), reward, valid, start, goal, n, discount=0.9, max_steps=300)
    assert all(tuple(p[-1]) == (0, 0) for p in paths)
    counts = np.zeros((n,) + shape)
    for i, p in enumerate(paths):
        np.add.at(counts[i], (p[:-1, 0], p[:-1, 1]), 1.0)
        assert np.all(valid[p[:, 0], p[:, 1]])
        assert np.all(np.abs(np.diff(p, axis=0)).max(axis=1) == 1)
    mc = counts.mean(axis=0)
    se = counts.std(axis=0) / np.sqrt(n)
    assert np.all(np.abs(mc - ev) <= 5 * se + 1e-3), np.abs(mc - ev) / (se + 1e-12)
    assert ev[4, 4] >= 1.0 and ev[0, 0] == 0.0 and ev[1, 3] == 0.0


def test_sample_paths_reproducible():
    reward, valid, goal = random_map(2)
    start = tuple(int(x) for x in np.argwhere(valid)[0])
    a = W.sample_paths(jax.random.PRNGKey(7), reward, valid, start, goal, 5)
    b = W.sample_paths(jax.random.PRNGKey(7), reward, valid, start, goal, 5)
    c = W.sample_paths(jax.random.PRNGKey(8), reward, valid, start, goal, 5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(len(x) == len(y) and np.array_equal(x, y) for x, y in zip(a, c))
    assert all(len(p) <= 4 * sum(SHAPE) + 1 for p in a)


# ----------------------------------------------------------------------------------------------
# (5) likelihood = sum of per-step log pi


@pytest.mark.parametrize("connectivity,discount", [(8, 0.9), (4, 0.97)])
def test_likelihood_equals_sum_of_step_log_policies(x64, connectivity, discount):
    reward, valid, goal = random_map(11, low=2.5, high=4.0)
    cells = np.argwhere(valid)
    starts = [tuple(int(x) for x in cells[i]) for i in (0, len(cells) // 2, -1)]
    settings = dict(connectivity=connectivity, discount=discount, tol=1e-12)
    paths = []
    for i, s in enumerate(starts):
        paths += W.sample_paths(jax.random.PRNGKey(i), reward, valid, s, goal, 2, max_steps=100, **settings)
    paths = [p for p in paths if tuple(p[-1]) == goal]
    assert len(paths) >= 4
    sol = V.goal_values(reward, valid, np.array(goal), **settings)
    lp = np.asarray(P.log_policy(reward, sol.values, valid, connectivity=connectivity, discount=discount, goal=goal))
    index = {d: k for k, d in enumerate(moves(connectivity))}
    expected = 0.0
    for p in paths:
        for t in range(len(p) - 1):
            k = index[tuple((p[t + 1] - p[t]).tolist())]
            expected += lp[k, p[t][0], p[t][1]]
    left, entered = W.batch_counts(paths, reward.shape, connectivity=connectivity)
    ll, status = L.goal_log_likelihood_and_status(reward, valid, np.array(goal), left, entered, **settings)
    assert bool(status.converged) and not bool(status.diverged)
    assert abs(float(ll) - expected) < 1e-8 * max(1.0, abs(expected))
    assert expected < 0


# ----------------------------------------------------------------------------------------------
# (6) vmap over the goals of padded maps


def test_vmap_over_goals_of_padded_maps():
    rng = np.random.default_rng(6)
    full = (5, 6)  # the batch's shape; two of the maps are 4x4 maps padded into it
    sizes = [(5, 6), (4, 4), (4, 4)]
    goals = [(0, 0), (3, 2), (0, 3)]
    paths = [
        np.array([[4, 5], [3, 4], [2, 3], [1, 2], [1, 1], [0, 0]]),
        np.array([[0, 0], [1, 1], [2, 1], [3, 2]]),
        np.array([[3, 0], [2, 1], [1, 2], [1, 3], [0, 3]]),
    ]
    rewards = -rng.uniform(0.5, 2.0, size=(3,) + full)  # the padding holds garbage too
    valids = np.zeros((3,) + full, bool)
    lefts, entereds = np.zeros((3,) + full), np.zeros((3,) + full)
    for b, (h, w) in enumerate(sizes):
        valids[b, :h, :w] = True
        lefts[b], entereds[b] = W.path_counts(paths[b], full)
    goal_arr = np.array(goals)

    sols = jax.jit(jax.vmap(lambda r, v, g: V.goal_values(r, v, g, discount=0.95)))(rewards, valids, goal_arr)

    def ll(r, v, g, left, entered):
        return L.goal_log_likelihood(r, v, g, left, entered, discount=0.95)

    lls = jax.jit(jax.vmap(ll))(rewards, valids, goal_arr, lefts, entereds)
    grads = jax.jit(jax.vmap(jax.grad(ll)))(rewards, valids, goal_arr, lefts, entereds)
    for b, (h, w) in enumerate(sizes):
        r = rewards[b, :h, :w]
        one = V.goal_values(r, np.ones((h, w), bool), np.array(goals[b]), discount=0.95)
        v = np.asarray(sols.values[b])
        np.testing.assert_allclose(v[:h, :w], np.asarray(one.values), rtol=1e-6, atol=1e-5)
        assert np.all(v[~valids[b]] == -np.inf)
        assert bool(sols.converged[b]) and int(sols.sweeps[b]) == int(one.sweeps)
        left, entered = W.path_counts(paths[b], (h, w))
        ll_one = L.goal_log_likelihood(r, np.ones((h, w), bool), np.array(goals[b]), left, entered, discount=0.95)
        np.testing.assert_allclose(float(lls[b]), float(ll_one), rtol=1e-5)
        g_one = jax.grad(L.goal_log_likelihood)(
            jnp.asarray(r), np.ones((h, w), bool), np.array(goals[b]), left, entered, discount=0.95
        )
        g = np.asarray(grads[b])
        np.testing.assert_allclose(g[:h, :w], np.asarray(g_one), atol=1e-4)
        assert np.all(g[~valids[b]] == 0.0)


# ----------------------------------------------------------------------------------------------
# (7) divergence


@pytest.mark.parametrize("connectivity,cost", [(8, 0.0), (4, 0.0), (8, 1.5), (4, 1.0)])
def test_discount_one_with_small_costs_diverges(connectivity, cost):
    reward = -cost * np.ones((6, 6))
    valid = np.ones((6, 6), bool)
    sol = V.goal_values(reward, valid, np.array([2, 3]), connectivity=connectivity, discount=1.0)
    assert bool(sol.diverged) and not bool(sol.converged)
    assert int(sol.sweeps) < 200
    with pytest.raises(DivergedError, match="discount 1"):
        V.check_solution(sol.converged, sol.diverged, "map 0")
    left, entered = W.path_counts(np.array([[0, 0], [1, 1], [2, 2], [2, 3]]), (6, 6))
    _, status = L.goal_log_likelihood_and_status(
        reward, valid, np.array([2, 3]), left, entered, connectivity=connectivity, discount=1.0
    )
    assert bool(status.diverged)


def spectral_radius(cost, valid, goal, connectivity):
    """Of the exp(-cost)-weighted move matrix with the goal removed: the path partition function of
    discount 1 is finite iff it is below 1."""
    h, w = cost.shape
    index = {c: n for n, c in enumerate((i, j) for i in range(h) for j in range(w) if valid[i, j] and (i, j) != goal)}
    a = np.zeros((len(index), len(index)))
    for (i, j), n in index.items():
        for dr, dc in moves(connectivity):
            if (i + dr, j + dc) in index:
                a[n, index[(i + dr, j + dc)]] = math.exp(-cost[i, j])
    return float(np.abs(np.linalg.eigvals(a)).max())


@pytest.mark.parametrize("connectivity", [4, 8])
def test_divergence_flag_agrees_with_spectral_radius(connectivity):
    """Near the threshold (costs around log K): diverged only where rho > 1, converged only where rho < 1."""
    rng = np.random.default_rng(connectivity)
    seen = set()
    for n in range(10):
        valid = rng.random((6, 6)) >= 0.1
        goal = tuple(int(x) for x in np.argwhere(valid)[n])
        cost = math.log(connectivity) + rng.uniform(-0.5, 0.15) + rng.uniform(-0.1, 0.1, size=(6, 6))
        rho = spectral_radius(cost, valid, goal, connectivity)
        sol = V.goal_values(-cost, valid, np.array(goal), connectivity=connectivity, discount=1.0, max_iter=3000)
        if rho > 1.02:
            assert bool(sol.diverged) and not bool(sol.converged), rho
            seen.add("diverged")
        elif rho < 0.98:
            assert bool(sol.converged) and not bool(sol.diverged), rho
            seen.add("converged")
        else:
            assert not (bool(sol.diverged) and rho < 1) and not (bool(sol.converged) and rho > 1), rho
    assert seen == {"diverged", "converged"}


@pytest.mark.parametrize("connectivity", [4, 8])
def test_discount_one_with_costs_above_entropy_converges(connectivity):
    reward = -(math.log(connectivity) + 0.2) * np.ones((6, 6))
    sol = V.goal_values(reward, np.ones((6, 6), bool), np.array([2, 3]), connectivity=connectivity, discount=1.0)
    assert bool(sol.converged) and not bool(sol.diverged)
    assert V.check_solution(sol.converged, sol.diverged, "map 0") is True
    # a cap too small: not converged, not diverged, and check_solution raises nothing; fast sweeping
    # rounds the cap up to a whole cycle of four sweeps
    for solver, sweeps in (("jacobi", 2), ("fast-sweeping", 4)):
        short = V.goal_values(reward, np.ones((6, 6), bool), np.array([2, 3]), connectivity=connectivity, max_iter=2,
                              solver=solver)
        assert not bool(short.converged) and not bool(short.diverged) and int(short.sweeps) == sweeps
        assert V.check_solution(short.converged, short.diverged, "map 0") is False


# ----------------------------------------------------------------------------------------------
# (8) most likely path and the modified Hausdorff distance


def test_most_likely_path_follows_cheap_corridor():
    shape = (8, 8)
    cost = np.full(shape, 5.0)
    corridor = [(7, c) for c in range(0, 6)] + [(r, 5) for r in range(6, 0, -1)] + [(1, c) for c in range(4, 0, -1)]
    for cell in corridor:
        cost[cell] = 1.0
    valid = np.ones(shape, bool)
    # discount 1: with a discount below 1 and costs below log K, wandering forever beats the goal
    path, reached = W.most_likely_path(-cost, valid, np.array([7, 0]), np.array([1, 1]), discount=1.0)
    assert reached and tuple(path[0]) == (7, 0) and tuple(path[-1]) == (1, 1)
    # every cell left (the goal's cost is not collected) is on the corridor, moves are one step
    assert all(cost[tuple(c)] == 1.0 for c in path[:-1])
    assert np.all(np.abs(np.diff(path, axis=0)).max(axis=1) == 1)
    # the cap: not reached within 2 moves
    short, reached_short = W.most_likely_path(
        -cost, valid, np.array([7, 0]), np.array([1, 1]), discount=1.0, max_steps=2
    )
    assert not reached_short and len(short) == 3


def test_modified_hausdorff_hand_examples():
    a = np.array([[0, 0], [1, 1], [2, 3]])
    assert W.modified_hausdorff(a, a) == 0.0
    assert W.modified_hausdorff([[0, 0]], [[0, 3], [4, 0]]) == pytest.approx(3.5)
    assert W.modified_hausdorff([[0, 0], [0, 1]], [[0, 0]]) == pytest.approx(0.5)
    assert W.modified_hausdorff([[0, 0]], [[3, 4]]) == pytest.approx(5.0)
    assert W.modified_hausdorff(a, [[0, 0]]) == W.modified_hausdorff([[0, 0]], a)


# ----------------------------------------------------------------------------------------------
# input checks


def test_inputs_are_checked():
    reward, valid = -np.ones((4, 5)), np.ones((4, 5), bool)
    valid[1, 1] = False
    with pytest.raises(InputError, match=r"goal \(4, 0\) is outside the 4x5 map"):
        V.goal_values(reward, valid, np.array([4, 0]))
    with pytest.raises(InputError, match="not a valid cell"):
        V.goal_values(reward, valid, np.array([1, 1]))
    with pytest.raises(InputError, match="valid must have the reward's shape"):
        V.goal_values(reward, valid[:3], np.array([0, 0]))
    with pytest.raises(InputError, match="discount"):
        V.goal_values(reward, valid, np.array([0, 0]), discount=1.5)
    with pytest.raises(InputError, match="connectivity"):
        V.goal_values(reward, valid, np.array([0, 0]), connectivity=6)
    with pytest.raises(InputError, match=r"start \(0, 9\)"):
        W.most_likely_path(reward, valid, np.array([0, 9]), np.array([0, 0]))
    with pytest.raises(InputError, match="path step 1"):
        W.path_counts(np.array([[0, 0], [0, 1], [0, 3]]), (4, 5))
    with pytest.raises(InputError, match="path 1: path step 0"):
        W.batch_counts([np.array([[0, 0], [0, 1]]), np.array([[0, 0], [1, 1]])], (4, 5), connectivity=4)
    with pytest.raises(InputError, match="left must have"):
        L.goal_log_likelihood(reward, valid, np.array([0, 0]), np.zeros((3, 3)), np.zeros((4, 5)))


# --- stopping on the paths' cells (value_stop="paths") ------------------------------------------------


def _random_path(rng, shape, connectivity, steps):
    deltas = moves(connectivity)
    cells = [(int(rng.integers(shape[0])), int(rng.integers(shape[1])))]
    while len(cells) <= steps:
        dr, dc = deltas[int(rng.integers(len(deltas)))]
        nxt = (cells[-1][0] + dr, cells[-1][1] + dc)
        if 0 <= nxt[0] < shape[0] and 0 <= nxt[1] < shape[1] and nxt not in cells:
            cells.append(nxt)
    return np.array(cells)


@pytest.mark.parametrize("connectivity, discount", [(8, 0.99), (4, 0.9), (8, 1.0), (4, 1.0)])
def test_stopping_on_the_paths_cells_keeps_the_likelihood_and_gradient(x64, connectivity, discount):
    """value_stop="paths" gives the likelihood and gradient of the full rule to the tolerance, in no
    more sweeps."""
    rng = np.random.default_rng(11)
    for _ in range(6):
        shape = (14, 17)
        reward = -jnp.asarray(rng.uniform(3.0, 9.0, shape))
        valid = jnp.ones(shape, bool)
        cells = _random_path(rng, shape, connectivity, 6)
        left, entered = W.path_counts(cells, shape, connectivity=connectivity)
        goal = jnp.asarray(cells[-1])
        # The fast-sweeping test's settings and map shape: its fast-sweeping solves are this test's "all".
        settings = dict(connectivity=connectivity, discount=discount, tol=1e-9, max_iter=50_000, visitation_tol=1e-10)
        results = {}
        for stop in ("all", "paths"):
            def ll(r, stop=stop):
                return L.goal_log_likelihood_and_status(r, valid, goal, left, entered, value_stop=stop, **settings)
            (value, status), grad = jax.value_and_grad(ll, has_aux=True)(reward)
            results[stop] = (float(value), np.asarray(grad), int(status.sweeps), bool(status.converged))
        (full, g_full, s_full, c_full), (fast, g_fast, s_fast, c_fast) = results["all"], results["paths"]
        assert c_full and c_fast and s_fast <= s_full
        np.testing.assert_allclose(fast, full, rtol=0, atol=1e-6)
        np.testing.assert_allclose(g_fast, g_full, rtol=0, atol=1e-6 * np.abs(g_full).sum())


def test_stopping_on_the_paths_cells_is_stable_where_far_cells_wander():
    """Cheap cells (below log 8) at discount 0.99: far cells wander and are left unconverged. The
    gradient stays finite and close to the full rule's (its adjoint uses the normalised policy)."""
    rng = np.random.default_rng(5)
    shape = (48, 48)
    reward = -jnp.asarray(rng.uniform(1.5, 4.0, shape), jnp.float32)
    valid = jnp.ones(shape, bool)
    cells = np.array([(20 + i, 20 + i) for i in range(8)])
    left, entered = W.path_counts(cells, shape)
    goal = jnp.asarray(cells[-1])
    settings = dict(connectivity=8, discount=0.99, tol=1e-4, max_iter=5000, visitation_tol=1e-6)
    grads, sweeps = {}, {}
    for stop in ("all", "paths"):
        def ll(r, stop=stop):
            return L.goal_log_likelihood_and_status(r, valid, goal, left, entered, value_stop=stop, **settings)
        (_, status), grads[stop] = jax.value_and_grad(ll, has_aux=True)(reward)
        sweeps[stop] = int(status.sweeps)
    assert sweeps["paths"] < sweeps["all"]
    assert np.all(np.isfinite(np.asarray(grads["paths"])))
    error = np.abs(np.asarray(grads["paths"]) - np.asarray(grads["all"])).sum() / np.abs(np.asarray(grads["all"])).sum()
    assert error < 1e-2, error


def test_value_stop_is_checked():
    reward, valid = -jnp.ones((4, 4)), jnp.ones((4, 4), bool)
    left, entered = W.path_counts(np.array([(0, 0), (1, 1)]), (4, 4))
    with pytest.raises(InputError, match="value_stop must be one of all, paths"):
        L.goal_log_likelihood_and_status(reward, valid, jnp.asarray((1, 1)), left, entered, value_stop="some")


# --- fast sweeping against Jacobi -------------------------------------------------------------------------


def _walled_map(rng, shape, connectivity):
    """Random costs and invalid cells, a wall sealing off the last columns (cells no path can reach
    the goal from), and a self-avoiding walk over valid cells on the open side, ending at the goal."""
    valid = rng.random(shape) >= 0.12
    valid[:, shape[1] - 4] = False
    deltas = moves(connectivity)
    while True:
        cells = [(int(rng.integers(shape[0])), int(rng.integers(shape[1] - 4)))]
        if not valid[cells[0]]:
            continue
        for _ in range(400):
            if len(cells) > 12:
                break
            dr, dc = deltas[int(rng.integers(len(deltas)))]
            nxt = (cells[-1][0] + dr, cells[-1][1] + dc)
            if 0 <= nxt[0] < shape[0] and 0 <= nxt[1] < shape[1] - 4 and valid[nxt] and nxt not in cells:
                cells.append(nxt)
        if len(cells) > 12:
            return valid, np.array(cells)


@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("discount", [0.9, 0.99, 1.0])
def test_fast_sweeping_gives_the_jacobi_likelihood_and_gradient(x64, connectivity, discount):
    """Both solvers reach the same fixed points: the likelihood within 1e-5 nats per move and the
    gradient within 1e-4 relative L1, on random maps with invalid and unreachable cells; the
    unreachable cells stay -inf under both."""
    rng = np.random.default_rng(connectivity * 10 + int(discount * 100))
    # Three random maps of the stopping-on-the-paths test's shape and solver settings (one compiled solve
    # per solver and setting; where the settings are that test's, its compiled "all" rule is the
    # fast-sweeping likelihood here).
    shape = (14, 17)
    for _ in range(3):
        valid, cells = _walled_map(rng, shape, connectivity)
        low = math.log(connectivity) + 0.3 if discount == 1.0 else 0.3
        reward = -jnp.asarray(rng.uniform(low, low + 4.0, shape))
        left, entered = W.path_counts(cells, shape, connectivity=connectivity)
        goal = jnp.asarray(cells[-1])
        settings = dict(connectivity=connectivity, discount=discount, tol=1e-9, max_iter=50_000,
                        visitation_tol=1e-10)
        out = {}
        for solver in ("jacobi", "fast-sweeping"):
            def ll(r, solver=solver):
                return L.goal_log_likelihood_and_status(r, jnp.asarray(valid), goal, left, entered, solver=solver,
                                                        **settings)
            (value, status), grad = jax.value_and_grad(ll, has_aux=True)(reward)
            values = V.goal_values(reward, valid, goal, solver=solver, **{k: settings[k] for k in
                                                                          ("connectivity", "discount", "tol", "max_iter")})
            assert bool(status.converged) and bool(values.converged)
            out[solver] = (float(value), np.asarray(grad), np.asarray(values.values), int(status.sweeps))
        (ll_j, g_j, v_j, s_j), (ll_f, g_f, v_f, s_f) = out["jacobi"], out["fast-sweeping"]
        moves_made = len(cells) - 1
        assert abs(ll_f - ll_j) / moves_made <= 1e-5
        assert np.abs(g_f - g_j).sum() <= 1e-4 * np.abs(g_j).sum()
        np.testing.assert_array_equal(np.isfinite(v_f), np.isfinite(v_j))
        assert not np.isfinite(v_f[:, shape[1] - 3:]).any()
        assert s_f <= s_j + 3


def test_fast_sweeping_crosses_a_long_corridor_in_few_sweeps():
    """A value moves one cell per Jacobi sweep; a Gauss–Seidel sweep carries it along a straight
    corridor in one sweep, so the sweeps do not grow with the corridor's length (discount 1: at
    discount < 1 the far end of a long corridor is in the wandering regime, where both converge at
    the discount's rate)."""
    sweeps = {}
    for length in (40, 160):
        # both corridors on one 3x160 map (the short one's cells past its end invalid): one compiled
        # solve per solver
        reward = -np.full((3, 160), 3.0)
        valid = np.zeros((3, 160), bool)
        valid[1, :length] = True
        for solver in ("jacobi", "fast-sweeping"):
            sol = V.goal_values(reward, valid, np.array([1, 0]), discount=1.0, tol=1e-5, solver=solver)
            assert bool(sol.converged)
            sweeps[solver, length] = int(sol.sweeps)
    assert sweeps["jacobi", 160] >= 160 > 40 >= sweeps["fast-sweeping", 160] == sweeps["fast-sweeping", 40]


def test_solver_is_checked():
    with pytest.raises(InputError, match="solver must be one of"):
        V.goal_values(-np.ones((3, 3)), np.ones((3, 3), bool), np.array([0, 0]), solver="newton")


def test_sweep_views_are_undone_and_keep_the_move_set():
    """Each sweep direction's view of the map is undone by unorient, and a cell's neighbours on the
    map are its neighbours in the view under the same move set."""
    from deepirl.planning.goal.grid_sweeps import orient, unorient

    x = np.arange(20).reshape(4, 5)
    for direction in range(4):
        view = orient(x, direction)
        np.testing.assert_array_equal(unorient(view, direction), x)
        i, j = (int(k) for k in np.argwhere(view == x[1, 2])[0])
        on_map = {int(x[1 + dr, 2 + dc]) for dr, dc in moves(8)}
        in_view = {int(view[i + dr, j + dc]) for dr, dc in moves(8)
                   if 0 <= i + dr < view.shape[0] and 0 <= j + dc < view.shape[1]}
        assert in_view == on_map
