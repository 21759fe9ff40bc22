"""deepirl's finite horizon beside imitation's MCE IRL, on outputs imitation computed (tests/fixtures).

``bench/imitation_reference.py`` ran imitation 1.0.1 on seals' CliffWorld and a seeded random
tabular POMDP and stored its inputs and outputs; imitation itself is not needed here.
"""

from __future__ import annotations

import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import deepirl
from deepirl.interop import demonstrations_from_trajectories, final_states
from deepirl.mce import mce_gradient, mce_statistics
from deepirl.planning.finite_horizon import finite_horizon_occupancy, finite_horizon_soft_values
from deepirl.train import ModelConfig, OptimiserConfig, TrainConfig

pytestmark = pytest.mark.usefixtures("x64")

FIXTURE = np.load(Path(__file__).parent.parent / "fixtures" / "imitation_mce.npz")
TOLERANCE = 1e-8


def problem_arrays(name):
    get = lambda key: FIXTURE[f"{name}/{key}"]  # noqa: E731
    return types.SimpleNamespace(
        transitions=get("transition_matrix"), features=get("observation_matrix"), reward=get("reward_matrix"),
        start=get("initial_state_dist"), horizon=int(get("horizon")), discount=float(get("discount")), get=get,
    )


def imported_mdp(arrays):
    # seals' models have no terminal states: the MDP gets an infinite-horizon discount below 1 and
    # the finite horizon its own discount (imitation's default is 1).
    return deepirl.TabularMDP.from_dense(arrays.transitions, discount=0.99, start=arrays.start)


def trajectories(arrays):
    obs, acts = arrays.get("demo_obs"), arrays.get("demo_acts")
    return [types.SimpleNamespace(obs=o, acts=a) for o, a in zip(obs, acts)]


def assert_close(actual, expected):
    np.testing.assert_allclose(np.asarray(actual), expected, rtol=TOLERANCE, atol=TOLERANCE)


@pytest.mark.parametrize("name, prefix, discount_key", [
    ("cliff", "", None), ("cliff", "discounted/", "discounted/discount"), ("cliff", "learned/", None),
    ("random", "", None), ("random", "learned/", None),
])
def test_soft_values_and_occupancy_equal_imitations(name, prefix, discount_key):
    arrays = problem_arrays(name)
    mdp = imported_mdp(arrays)
    discount = float(arrays.get(discount_key)) if discount_key else arrays.discount
    reward = arrays.get("learned/reward") if prefix == "learned/" else arrays.reward
    solution = finite_horizon_soft_values(mdp, reward, arrays.horizon, discount=discount)
    assert_close(solution.v, arrays.get(prefix + "V"))
    assert_close(solution.q, arrays.get(prefix + "Q"))
    assert_close(solution.policy, arrays.get(prefix + "pi"))
    d, total = finite_horizon_occupancy(mdp, solution.policy, discount=discount)
    assert_close(d, arrays.get(prefix + "D"))
    assert_close(total, arrays.get(prefix + "Dcum"))


def imitation_convention_occupancy(mdp, reward, horizon, discount):
    """imitation's trainer: the occupancy of the *undiscounted* soft policy, discounted, final row included."""
    policy = finite_horizon_soft_values(mdp, reward, horizon, discount=1.0).policy
    return finite_horizon_occupancy(mdp, policy, discount=discount)[1]


@pytest.mark.parametrize("name", ["cliff", "random"])
def test_imitations_trainer_occupancy_is_reproduced_with_its_conventions(name):
    arrays = problem_arrays(name)
    mdp = imported_mdp(arrays)
    for reward_key, occupancy_key in (("reward_matrix", "Dcum_trainer_convention"),
                                      ("learned/last_step_reward", "learned/trainer_Dcum")):
        occupancy = imitation_convention_occupancy(mdp, arrays.get(reward_key), arrays.horizon, arrays.discount)
        assert_close(occupancy, arrays.get(occupancy_key))


@pytest.mark.parametrize("name", ["cliff", "random"])
def test_the_demonstrations_occupancy_is_imitations_less_the_final_observation(name):
    arrays = problem_arrays(name)
    mdp = imported_mdp(arrays)
    paths = trajectories(arrays)
    demos = demonstrations_from_trajectories(paths)
    stats = mce_statistics(mdp, demos, arrays.horizon, discount=arrays.discount, start="initial")
    last = np.bincount(final_states(paths), minlength=mdp.num_states)
    imitation_style = (np.asarray(stats.target) + arrays.discount ** arrays.horizon * last) / len(paths)
    np.testing.assert_allclose(imitation_style, arrays.get("learned/demo_state_om"), rtol=1e-12, atol=1e-12)


def linear_ascent(gradient, features, steps, learning_rate):
    """Adam on θ of the linear reward Φθ, ascending ``gradient(r) [S]`` (a direction in reward space)."""
    optimiser = optax.adam(learning_rate)
    features = jnp.asarray(features)

    def step(carry, _):
        theta, state = carry
        direction = features.T @ gradient(features @ theta)
        updates, state = optimiser.update(-direction, state, theta)
        return (optax.apply_updates(theta, updates), state), jnp.linalg.norm(direction)

    theta = jnp.zeros(features.shape[1])
    (theta, _), norms = jax.lax.scan(step, (theta, optimiser.init(theta)), None, length=steps)
    return theta, norms[-1]


def test_imitations_optimum_is_reached_with_its_update_and_deepirls_with_the_exact_gradient():
    """The random POMDP with a linear reward: imitation stopped at ‖∇θ‖ < 1e-4 (its grad_l2_eps)."""
    arrays = problem_arrays("random")
    mdp = imported_mdp(arrays)
    paths = trajectories(arrays)
    demo_om = arrays.get("learned/demo_state_om")
    horizon, discount = arrays.horizon, arrays.discount
    imitation_features = np.concatenate([arrays.features, np.ones((mdp.num_states, 1))], axis=1)  # its bias

    # imitation's update, rebuilt from deepirl's solver: demo occupancy minus its convention's.
    imitation_update = lambda r: demo_om - imitation_convention_occupancy(mdp, r, horizon, discount)  # noqa: E731
    theta, norm = jax.jit(lambda: linear_ascent(imitation_update, imitation_features, 3000, 0.05))()
    assert norm < 1e-8
    # A constant reward changes no policy, so the bias is free: compare the rewards less their means.
    centred = lambda r: np.asarray(r) - np.mean(r)  # noqa: E731
    np.testing.assert_allclose(centred(imitation_features @ theta), centred(arrays.get("learned/reward")), atol=2e-3)

    # deepirl's own trainer on the exact objective (no bias: a constant does not change it).
    demos = demonstrations_from_trajectories(paths)
    problem = deepirl.Problem(mdp, jnp.asarray(arrays.features), demos)
    result = deepirl.fit(
        problem, ModelConfig(kind="linear", standardise=False), OptimiserConfig(name="adam", learning_rate=0.05, weight_decay=0.0),
        TrainConfig(horizon=horizon, horizon_start="initial", horizon_discount=discount, iterations=2000, patience=0), progress=False,
    )
    reward = np.asarray(result.model(jnp.asarray(arrays.features))).reshape(-1)
    exact = mce_gradient(mdp, reward, demos, horizon, discount=discount, start="initial").grad / len(paths)
    assert np.linalg.norm(arrays.features.T @ exact) < 1e-4  # within imitation's own stopping rule
    # The two optima differ by the conventions only (the final observation; the undiscounted policy).
    assert np.corrcoef(centred(reward), centred(arrays.get("learned/reward")))[0, 1] > 0.99
