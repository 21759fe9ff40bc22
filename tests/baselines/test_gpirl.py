"""GPIRL baseline (SPEC §7): kernel, objective and its gradient, inducing points, recovery, seeding, transfer."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.baselines import gpirl
from deepirl.baselines.gpirl import (
    GPIRLConfig,
    GPIRLParams,
    ard_kernel,
    fit_gpirl,
    gpirl_kernel,
    gpirl_objective,
    inducing_states,
)
from deepirl.metrics import expected_value_difference
from deepirl.sampling import (
    demonstration_key,
    expert_policy,
    sample_demonstrations,
)
from deepirl.paper.protocol import sample_expert_demonstrations
from deepirl.problem import Problem

NOISE = 1e-2  # 2σ², SPEC §7.1


def _numpy_kernel(a, b, lam, beta, noise, same, warp=None):
    """SPEC §7.1 / §7.2 entry by entry: noise off the diagonal of K_uu and on every entry of K_ru.

    ``warp = (ℓ, m, s)`` warps every coordinate by a sigmoid and scales the noise by ``∂w/∂x + s``.
    """
    a, b, lam = (np.asarray(x, np.float64) for x in (a, b, lam))
    noise_a, noise_b = np.ones_like(a), np.ones_like(b)
    if warp is not None:
        ell, m, s = (np.asarray(x, np.float64) for x in warp)
        a, b = (1.0 / (1.0 + np.exp(-(x - m) / ell)) for x in (a, b))
        noise_a, noise_b = (w * (1.0 - w) / ell + s for w in (a, b))
    k = np.empty((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            distinct = not (same and i == j)
            penalty = 0.25 * noise * np.sum(lam * (noise_a[i] + noise_b[j]))
            k[i, j] = beta * np.exp(-0.5 * np.sum(lam * (a[i] - b[j]) ** 2) - distinct * penalty)
    return k


def _numpy_log_prior(u, k_uu, lam, warp=None):
    inverse = np.linalg.inv(k_uu)
    _, log_det = np.linalg.slogdet(k_uu)
    n = u.shape[0]
    log_prior = (-0.5 * u @ inverse @ u - 0.5 * log_det - 0.5 * n * math.log(2 * math.pi)
                 - 0.5 * np.trace(inverse @ inverse) - np.sum(np.log(lam + 1.0)))
    if warp is not None:  # Gaussian ℓ and s, Gamma(shape 2, rate 1/2) m, up to constants
        ell, m, s = warp
        log_prior += np.sum(-0.5 * ell**2 - 0.5 * s**2 + np.log(m) - 0.5 * m)
    return log_prior


def _random_problem(size, depth, num_demos, seed):
    mdp = deepirl.grid_mdp(size, size, determinism=0.7, discount=0.9)
    rng = np.random.default_rng(seed)
    features = jnp.asarray(rng.uniform(size=(size * size, depth)), deepirl.mdp.float_dtype())
    reward = 3.0 * jnp.sin(3.0 * features[:, 0]) - 2.0 * features[:, 1] ** 2
    demos = sample_demonstrations(mdp, expert_policy(mdp, reward), num_demos, key=jax.random.key(seed))
    return mdp, features, demos


def _random_params(num_inducing, depth, seed, dtype, warp=False):
    rng = np.random.default_rng(seed)
    warp_params = {}
    if warp:
        warp_params = {name: jnp.asarray(rng.normal(scale=0.3, size=depth), dtype)
                       for name in ("log_scale", "log_centre", "log_noise")}
    return GPIRLParams(
        u=jnp.asarray(rng.normal(size=num_inducing), dtype),
        log_lambda=jnp.asarray(rng.normal(scale=0.5, size=depth), dtype),
        log_beta=jnp.asarray(0.7, dtype),
        **warp_params,
    )


def _warp_values(params):
    if not params.warped:
        return None
    return tuple(np.exp(np.asarray(x)) for x in (params.log_scale, params.log_centre, params.log_noise))


def test_kernel_matrices_are_the_spec_formula_and_positive_definite():
    with jax.enable_x64(True):
        rng = np.random.default_rng(0)
        x = rng.uniform(size=(9, 3))
        x[4] = x[1]  # a duplicated inducing vector: only the noise term keeps K_uu non-singular
        log_lambda, log_beta = jnp.log(jnp.asarray([0.5, 2.0, 1.0])), jnp.log(5.0)
        k_uu = np.asarray(ard_kernel(x, x, log_lambda, log_beta, NOISE, same=True))
        np.testing.assert_allclose(k_uu, _numpy_kernel(x, x, [0.5, 2.0, 1.0], 5.0, NOISE, True), rtol=1e-12)
        np.testing.assert_array_equal(k_uu, k_uu.T)
        np.testing.assert_array_equal(np.diag(k_uu), 5.0)
        assert np.linalg.eigvalsh(k_uu).min() > 1e-3
        # K_ru treats a state that *is* an inducing point as distinct: noise on every entry.
        k_ru = np.asarray(ard_kernel(x, x, log_lambda, log_beta, NOISE, same=False))
        np.testing.assert_allclose(k_ru, _numpy_kernel(x, x, [0.5, 2.0, 1.0], 5.0, NOISE, False), rtol=1e-12)
        np.testing.assert_allclose(np.diag(k_ru), 5.0 * np.exp(-0.5 * NOISE * 3.5), rtol=1e-12)
        np.testing.assert_allclose(k_uu[1, 4], k_ru[1, 1], rtol=1e-12)


def test_warped_kernel_is_the_spec_formula_and_positive_definite():
    with jax.enable_x64(True):
        x = np.random.default_rng(8).uniform(0.0, 5.0, size=(9, 3))
        x[4] = x[1]
        params = _random_params(9, 3, seed=9, dtype=jnp.float64, warp=True)
        lam, beta, warp = np.exp(np.asarray(params.log_lambda)), math.exp(0.7), _warp_values(params)
        k_uu = np.asarray(gpirl_kernel(x, x, params, NOISE, same=True))
        np.testing.assert_allclose(k_uu, _numpy_kernel(x, x, lam, beta, NOISE, True, warp), rtol=1e-12)
        np.testing.assert_array_equal(np.diag(k_uu), beta)
        np.testing.assert_allclose(k_uu, k_uu.T, rtol=1e-14)
        assert np.linalg.eigvalsh(k_uu).min() > 0.0
        y = x[:5] + 0.3
        np.testing.assert_allclose(np.asarray(gpirl_kernel(y, x, params, NOISE, same=False)),
                                   _numpy_kernel(y, x, lam, beta, NOISE, False, warp), rtol=1e-12)
        # With ∂w/∂x + s = 1 everywhere the noise term is the plain kernel's ½·noise·Σλ.
        plain = GPIRLParams(params.u, params.log_lambda, params.log_beta)
        np.testing.assert_allclose(np.asarray(gpirl_kernel(x, x, plain, NOISE, same=False)),
                                   _numpy_kernel(x, x, lam, beta, NOISE, False), rtol=1e-12)


def test_cholesky_and_eigen_fallback_agree_and_the_fallback_catches_singular_matrices():
    with jax.enable_x64(True):
        a = np.random.default_rng(1).normal(size=(6, 6))
        k = jnp.asarray(a @ a.T + 0.5 * np.eye(6))
        chol, eig = gpirl.cholesky_inverse(k), gpirl.eigen_inverse(k)
        np.testing.assert_allclose(np.asarray(chol.matrix), np.linalg.inv(np.asarray(k)), rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(np.asarray(eig.matrix), np.asarray(chol.matrix), rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(float(eig.log_det), float(chol.log_det), rtol=1e-10)
        assert not bool(gpirl.safe_inverse(k).fallback)
        singular = gpirl.safe_inverse(-jnp.ones((4, 4)))  # not positive definite: the Cholesky factor is NaN
        assert bool(singular.fallback)
        assert np.all(np.isfinite(np.asarray(singular.matrix))) and np.isfinite(float(singular.log_det))


#: The objective's and its gradient's checks: one problem size, the default jitter and one solver
#: tolerance, so that both compile one objective (per warp) between them.
OBJECTIVE_DEMOS, OBJECTIVE_TOLERANCE, JITTER = 12, 1e-12, 1e-6


@pytest.mark.parametrize("warp", [False, True])
def test_objective_is_log_likelihood_plus_gp_and_hyperpriors(warp):
    with jax.enable_x64(True):
        mdp, features, demos = _random_problem(4, 3, OBJECTIVE_DEMOS, seed=2)
        inducing = features[jnp.asarray([0, 3, 5, 9, 12, 15])]
        params = _random_params(6, 3, seed=3, dtype=jnp.float64, warp=warp)
        objective = gpirl_objective(mdp, features, inducing, demos, params, jitter=JITTER,
                                    solver_tolerance=OBJECTIVE_TOLERANCE)
        lam, beta, warp_values = np.exp(np.asarray(params.log_lambda)), math.exp(0.7), _warp_values(params)
        # K_uu with the jitter on its diagonal, relative to β (the fits' default).
        k_uu = _numpy_kernel(inducing, inducing, lam, beta, NOISE, True, warp_values) + JITTER * beta * np.eye(6)
        k_ru = _numpy_kernel(features, inducing, lam, beta, NOISE, False, warp_values)
        u = np.asarray(params.u)
        reward = k_ru @ np.linalg.solve(k_uu, u)
        log_likelihood = float(deepirl.maxent_log_likelihood(mdp, jnp.asarray(reward), demos, tol=1e-10, visitation_tol=1e-10))
        np.testing.assert_allclose(float(objective.log_likelihood), log_likelihood, rtol=1e-8)
        expected = -(log_likelihood + _numpy_log_prior(u, k_uu, lam, warp_values))
        np.testing.assert_allclose(float(objective.value), expected, rtol=1e-9)
        assert not bool(objective.fallback)


@pytest.mark.parametrize("warp", [False, True])
def test_objective_gradient_matches_central_differences(warp):
    with jax.enable_x64(True):
        mdp, features, demos = _random_problem(4, 3, OBJECTIVE_DEMOS, seed=4)
        inducing = features[jnp.asarray([1, 2, 6, 7, 10, 14])]
        params = _random_params(6, 3, seed=5, dtype=jnp.float64, warp=warp)
        kwargs = {"solver_tolerance": OBJECTIVE_TOLERANCE, "jitter": JITTER}
        objective = gpirl_objective(mdp, features, inducing, demos, params, **kwargs)
        flat, unravel = jax.flatten_util.ravel_pytree(params)
        analytic, _ = jax.flatten_util.ravel_pytree(objective.grad)
        assert analytic.dtype == jnp.float64 and analytic.shape == (10 + 9 * warp,)
        h = 1e-6
        numeric = np.empty(flat.shape[0])
        for k in range(flat.shape[0]):
            e = jnp.zeros_like(flat).at[k].set(h)
            up = gpirl_objective(mdp, features, inducing, demos, unravel(flat + e), **kwargs).value
            down = gpirl_objective(mdp, features, inducing, demos, unravel(flat - e), **kwargs).value
            numeric[k] = (up - down) / (2 * h)
        np.testing.assert_allclose(np.asarray(analytic), numeric, rtol=1e-6, atol=1e-7)


def test_inducing_states_are_the_demonstrated_ones_topped_up_to_64():
    demos = deepirl.Demonstrations([[5, 5, 7, 90], [3, 99, 0, 0]], [[0] * 4] * 2, [[True] * 4, [True, True, False, False]])
    picked = inducing_states(demos, 100, key=jax.random.key(0))
    assert picked.shape == (64,) and np.unique(picked).size == 64
    assert {3, 5, 7, 90, 99} <= set(picked.tolist())
    np.testing.assert_array_equal(picked, inducing_states(demos, 100, key=jax.random.key(0)))
    assert not np.array_equal(picked, inducing_states(demos, 100, key=jax.random.key(1)))
    # No cap above the count; "all" is every state; a world smaller than the count gives every state.
    np.testing.assert_array_equal(inducing_states(demos, 100, count=3, key=jax.random.key(0)), [3, 5, 7, 90, 99])
    np.testing.assert_array_equal(inducing_states(demos, 100, choice="all", key=None), np.arange(100))
    np.testing.assert_array_equal(inducing_states(demos, 40 + 60, count=500, key=jax.random.key(0)), np.arange(100))
    with pytest.raises(ValueError, match="choice must be one of examplesplus, all"):
        inducing_states(demos, 100, choice="some", key=None)


#: Short fits keep the file fast; the defaults (5 starts, 2000 iterations) are exercised by the bench.
FAST = GPIRLConfig(initialisations=1, max_iterations=200)


@pytest.fixture(scope="module")
def objectworld():
    """An 8×8 Objectworld, its discrete features and 32 demonstrations: the problem of the file's fits,
    whose shapes (and settings but the iteration counts) they share, so L-BFGS is compiled once."""
    world = deepirl.make("objectworld", seed=0, size=8, placement=0.1)
    demos = sample_expert_demonstrations(world, 32, key=demonstration_key(0))
    return world, world.features("discrete"), demos


@pytest.fixture(scope="module")
def objectworld_fit(objectworld):
    world, features, demos = objectworld
    return world, features, demos, fit_gpirl(Problem(world.mdp, features, demos), FAST)


def test_recovers_the_nonlinear_objectworld_reward(objectworld_fit):
    world, features, demos, result = objectworld_fit
    learned = result(features)
    assert learned.shape == (8, 8)
    evd = float(expected_value_difference(world.mdp, world.true_reward, learned))
    constant = float(expected_value_difference(world.mdp, world.true_reward, jnp.zeros((8, 8))))
    assert constant > 20.0
    assert evd < 0.1 * constant
    assert not bool(result.fallback)
    # Inducing points are the visited states (topped up to 64 = every state of the 8×8 world here).
    visited = np.unique(np.asarray(demos.states))
    assert set(visited.tolist()) <= set(np.asarray(result.inducing_states).tolist())
    np.testing.assert_array_equal(np.asarray(result.inducing_features), np.asarray(features.reshape(64, -1))[
        np.asarray(result.inducing_states)])
    # The fit lowers J well below its value at the first seeded start.
    start = gpirl.initial_params(64, features.shape[-1], FAST, gpirl.fit_keys(FAST)[1][0], True,
                                 features.dtype)
    start_value = gpirl_objective(world.mdp, features, result.inducing_features, demos, start).value
    assert float(result.objective) < float(start_value) - 10.0


def test_same_seed_same_fit_and_the_seed_sets_the_starts(objectworld):
    world, features, demos = objectworld
    problem = Problem(world.mdp, features, demos)
    config = GPIRLConfig(initialisations=2, max_iterations=5)
    first = fit_gpirl(problem, config)
    again = fit_gpirl(problem, config)
    other = fit_gpirl(problem, dataclasses.replace(config, seed=1))
    for a, b in zip(jax.tree_util.tree_leaves(first), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.array_equal(np.asarray(first.params.u), np.asarray(other.params.u))
    assert int(first.iterations) <= (2 + 1 + 1) * 5


def test_restarts_redraw_only_the_warp_centres():
    # Depth 4, the warped fit's (Objectworld's continuous features): one compiled Gamma draw for both.
    params = _random_params(6, 4, seed=10, dtype=jnp.float32, warp=True)
    key = jax.random.key(3)
    restarted = gpirl.restart_params(params, key)
    for name in ("u", "log_lambda", "log_beta", "log_scale", "log_noise"):
        np.testing.assert_array_equal(np.asarray(getattr(restarted, name)), np.asarray(getattr(params, name)))
    assert not np.allclose(np.asarray(restarted.log_centre), np.asarray(params.log_centre))
    np.testing.assert_array_equal(np.asarray(gpirl.restart_params(params, key).log_centre),
                                  np.asarray(restarted.log_centre))
    plain = GPIRLParams(params.u, params.log_lambda, params.log_beta)
    assert gpirl.restart_params(plain, key) is plain
    assert GPIRLConfig().num_restarts == 1 and GPIRLConfig(warp=True).num_restarts == 4
    assert GPIRLConfig(warp=True, restarts=0).num_restarts == 0


def test_warped_kernel_recovers_the_reward_from_continuous_features(objectworld):
    world, _, demos = objectworld
    features = world.features("continuous")
    config = GPIRLConfig(warp=True, initialisations=1, restarts=1, max_iterations=200)
    result = fit_gpirl(Problem(world.mdp, features, demos), config)
    assert result.params.warped and result.params.log_centre.shape == (4,)
    evd = float(expected_value_difference(world.mdp, world.true_reward, result(features)))
    constant = float(expected_value_difference(world.mdp, world.true_reward, jnp.zeros((8, 8))))
    assert evd < 0.05 * constant  # measured: 0.52 against 48


def test_predicts_on_another_world(objectworld_fit):
    _, _, _, result = objectworld_fit
    new = deepirl.make("objectworld", seed=1001, size=8, placement=0.1).features("discrete")
    predicted = result(new)
    assert predicted.shape == (8, 8)
    lam, beta = np.asarray(result.lambdas, np.float64), float(result.beta)
    x_u = np.asarray(result.inducing_features, np.float64)
    k_uu = _numpy_kernel(x_u, x_u, lam, beta, NOISE, True) + 1e-6 * beta * np.eye(x_u.shape[0])
    k_ru = _numpy_kernel(np.asarray(new).reshape(64, -1), x_u, lam, beta, NOISE, False)
    expected = k_ru @ np.linalg.solve(k_uu, np.asarray(result.params.u, np.float64))
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(np.asarray(predicted).ravel(), expected, atol=1e-3 * scale)
    np.testing.assert_array_equal(np.asarray(result.reward(new.reshape(64, -1))), np.asarray(predicted).ravel())
    with pytest.raises(ValueError, match="depth D = 28, got depth 27"):
        result(new[..., :27])
    with pytest.raises(ValueError, match=r"\[S, D\] or \[H, W, D\]"):
        result(new[0, 0])


def test_bad_inputs_raise_clear_errors():
    mdp, features, demos = _random_problem(4, 3, OBJECTIVE_DEMOS, seed=7)
    with pytest.raises(ValueError, match="features describe 15 states but the MDP has 16"):
        fit_gpirl(Problem(mdp, features[:15], demos))
    with pytest.raises(ValueError, match="features are nan at state 2, channel 1"):
        fit_gpirl(Problem(mdp, features.at[2, 1].set(jnp.nan), demos))
    with pytest.raises(ValueError, match="state 30 is outside 0..15"):
        fit_gpirl(Problem(mdp, features, deepirl.Demonstrations([[30]], [[0]])))
    with pytest.raises(ValueError, match="config must be of type GPIRLConfig"):
        fit_gpirl(Problem(mdp, features, demos), {"seed": 1})
    params = _random_params(5, 3, seed=0, dtype=features.dtype)
    with pytest.raises(ValueError, match=r"params.u must have shape \(4,\)"):
        gpirl_objective(mdp, features, features[:4], demos, params)
    half_warped = GPIRLParams(params.u[:4], params.log_lambda, params.log_beta, log_centre=params.log_lambda)
    with pytest.raises(ValueError, match="all of log_scale, log_centre, log_noise"):
        gpirl_objective(mdp, features, features[:4], demos, half_warped)
    with pytest.raises(ValueError, match="depth D = 3, got depth 2"):
        gpirl_objective(mdp, features, features[:5, :2], demos, params)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("inducing", "every", "inducing must be one of examplesplus, all"),
        ("num_inducing", 0, "num_inducing must be at least 1"),
        ("noise", 0.0, "noise must lie in"),
        ("initial_beta", -1.0, "initial_beta must lie in"),
        ("initialisations", 0, "initialisations must be at least 1"),
        ("restarts", -1, "restarts must be at least 0"),
        ("warp", 1, "warp must be True or False"),
        ("initial_warp_centre", 0.0, "initial_warp_centre must lie in"),
        ("jitter", float("nan"), "jitter must be a finite number"),
        ("max_iterations", 2.5, "max_iterations must be an integer"),
        ("seed", -1, "seed must be at least 0"),
    ],
)
def test_config_validation(field, value, message):
    with pytest.raises(ValueError, match=message):
        GPIRLConfig(**{field: value})


def test_all_states_variant_uses_every_state_as_an_inducing_point(objectworld):
    # The file's problem: every state is as many inducing points as its fits have, so the compiled run
    # is reused. With a count of 12 the demonstrated states alone would be fewer than all 64.
    world, features, demos = objectworld
    assert inducing_states(demos, 64, count=12, key=jax.random.key(0)).size < 64
    config = GPIRLConfig(inducing="all", num_inducing=12, initialisations=1, max_iterations=3)
    result = fit_gpirl(Problem(world.mdp, features, demos), config)
    np.testing.assert_array_equal(np.asarray(result.inducing_states), np.arange(64))
    np.testing.assert_array_equal(np.asarray(result.inducing_features), np.asarray(features).reshape(64, -1))
    assert result.params.u.shape == (64,) and int(result.iterations) <= 3 * 3
