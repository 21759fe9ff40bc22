"""Stopping rules that scale with the answer (docs/conventions.md, "Stopping rules").

Each solver's result is compared with a tight solve of the same problem: visitations are within
``tol γ / (1 - γ)`` of their total mass whatever the mass of the start term and the grid size, and
reward-scaled values (hard value iteration, policy evaluation) behave the same in any reward unit.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.maxent import maxent_statistics
from deepirl.planning import VISITATION_TOL

TIGHT = 1e-9  # below float32's resolution: the solve stops at the dtype's last bits


def _policy(grid: deepirl.grid.GridMDP) -> jax.Array:
    reward = jax.random.normal(jax.random.key(grid.height), (grid.num_states,))
    return deepirl.soft_value_iteration(grid, reward).policy


def _start_terms(grid: deepirl.grid.GridMDP, policy: jax.Array) -> dict[str, jax.Array]:
    """A uniform start distribution, a point start, and the trainer's demonstration-derived term."""
    demos = deepirl.sample_demonstrations(grid, policy, 64, 8, key=jax.random.key(1))
    return {
        "uniform": jnp.full(grid.num_states, 1.0 / grid.num_states),
        "point": jnp.zeros(grid.num_states).at[grid.num_states // 3].set(1.0),
        "counts": maxent_statistics(grid, demos).init,
    }


@pytest.mark.parametrize("side", [8, 32, 128, pytest.param(1024, marks=pytest.mark.slow)])
def test_visitation_is_within_the_relative_tolerance_at_every_size(side):
    grid = deepirl.grid_mdp(side, side)
    policy = _policy(grid)
    discount = float(grid.discount)
    for name, init in _start_terms(grid, policy).items():
        tight = deepirl.state_visitation(grid, policy, init, tol=TIGHT).d
        mass = float(jnp.sum(jnp.abs(tight)))
        for tol in (1e-4, VISITATION_TOL):
            result = deepirl.state_visitation(grid, policy, init, tol=tol)
            error = float(jnp.sum(jnp.abs(result.d - tight))) / mass
            assert bool(result.converged)
            # The tight solve's own float32 rounding (~1e-6 of the mass) is inside the margin.
            assert error <= tol * discount / (1.0 - discount) + 1e-6, (side, name, tol, error)
            # Not trivially met: the answer moved from its start term over several sweeps.
            assert int(result.iterations) >= 10, (side, name, tol)


@pytest.mark.slow
def test_the_issue_case_a_start_distribution_on_a_million_states_is_solved():
    grid = deepirl.grid_mdp(1024, 1024)
    policy = _policy(grid)
    result = deepirl.state_visitation(grid, policy, grid.start)
    tight = deepirl.state_visitation(grid, policy, grid.start, tol=TIGHT).d
    # Measured as the issue measured it: the largest error against the largest entry (was 0.98).
    error = float(jnp.max(jnp.abs(result.d - tight)) / jnp.max(tight))
    assert error <= 1e-3
    np.testing.assert_allclose(float(result.d.sum()), 1.0 / (1.0 - float(grid.discount)), rtol=1e-3)


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_visitation_sweeps_do_not_depend_on_the_mass_of_the_start_term(scale):
    grid = deepirl.grid_mdp(32, 32)  # a size of the first test: its solves and sampler are compiled
    policy = _policy(grid)
    init = _start_terms(grid, policy)["counts"]
    reference = deepirl.state_visitation(grid, policy, init)
    scaled = deepirl.state_visitation(grid, policy, init * scale)
    assert abs(int(scaled.iterations) - int(reference.iterations)) <= 1  # float32 rounding
    np.testing.assert_allclose(scaled.d / scale, reference.d, rtol=1e-4, atol=1e-6 * float(jnp.max(jnp.abs(reference.d))))


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e4])
def test_hard_values_and_policy_evaluation_are_the_same_in_any_reward_unit(scale):
    grid = deepirl.grid_mdp(12, 12)
    reward = jax.random.normal(jax.random.key(3), (grid.num_states,))
    reference = deepirl.value_iteration(grid, reward)
    scaled = deepirl.value_iteration(grid, reward * scale)
    assert abs(int(scaled.iterations) - int(reference.iterations)) <= 1  # float32 rounding
    np.testing.assert_array_equal(scaled.actions, reference.actions)
    policy = jnp.full((grid.num_states, 5), 0.2)
    values = deepirl.planning.policy_evaluation(grid, reward * scale, policy)
    tight = np.linalg.solve(
        np.eye(grid.num_states) - 0.9 * np.einsum("sa,sat->st", np.asarray(policy), grid.to_dense()),
        np.asarray(reward, np.float64) * scale,
    )
    np.testing.assert_allclose(values, tight, rtol=0, atol=1e-5 * np.abs(tight).max())


@pytest.mark.parametrize("reward_scale", [1e-3, 1.0, 30.0])
@pytest.mark.parametrize("discount", [0.5, 0.9, 0.99])
def test_soft_values_meet_their_absolute_bound_at_any_reward_scale(reward_scale, discount, x64):
    grid = deepirl.grid_mdp(10, 10, discount=discount)
    reward = reward_scale * jax.random.normal(jax.random.key(4), (grid.num_states,))
    tight = deepirl.soft_value_iteration(grid, reward, tol=1e-13)
    result = deepirl.soft_value_iteration(grid, reward)
    bound = deepirl.planning.VALUE_TOL * discount / (1.0 - discount)
    assert float(jnp.max(jnp.abs(result.v - tight.v))) <= bound
    assert float(jnp.max(jnp.abs(result.log_policy - tight.log_policy))) <= 2 * bound


def test_the_trainer_uses_the_relative_visitation_rule():
    # The trainer's visitation solve stops on the same relative rule as state_visitation, so a
    # problem whose demonstration counts are scaled (weights) keeps its accuracy.
    grid = deepirl.grid_mdp(8, 8)
    policy = _policy(grid)
    # The count and length of _start_terms' demonstrations (on the first test's 8x8 grid): one sampler.
    demos = deepirl.sample_demonstrations(grid, policy, 64, 8, key=jax.random.key(2))
    reward = jax.random.normal(jax.random.key(5), (grid.num_states,))
    loose = deepirl.maxent_gradient(grid, reward, demos, visitation_tol=1e-3)
    tight = deepirl.maxent_gradient(grid, reward, demos, visitation_tol=TIGHT)
    mass = float(jnp.sum(jnp.abs(tight.visitation)))
    assert float(jnp.sum(jnp.abs(loose.visitation - tight.visitation))) <= 1e-3 * 0.9 / (1 - 0.9) * mass
    assert int(loose.visitation_sweeps) < int(tight.visitation_sweeps)
