"""deepirl.fit on bad or hard problems: clear errors, one warning, checkpoints that resume anywhere."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.train.run_checkpoints import model_fingerprint

GRID = deepirl.grid_mdp(6, 6)


def _problem(mdp=GRID, features=None, seed=0):
    features = jax.random.normal(jax.random.key(seed), (mdp.num_states, 3)) if features is None else features
    policy = deepirl.soft_value_iteration(mdp, jnp.asarray(features)[..., 0].reshape(-1)).policy
    demos = deepirl.sample_demonstrations(mdp, policy, 8, 6, key=jax.random.key(seed + 1))
    return deepirl.Problem(mdp, features, demos)


# --- features against the grid -------------------------------------------------------------------


def test_a_transposed_map_is_refused_even_with_as_many_cells():
    grid = deepirl.grid_mdp(20, 30)
    demos = deepirl.Demonstrations(np.zeros((1, 2), np.int32), np.zeros((1, 2), np.int32))
    with pytest.raises(deepirl.InputError, match=r"30 x 20 cells but the grid is 20 x 30.*transposed"):
        deepirl.Problem(grid, np.zeros((30, 20, 3)), demos)
    with pytest.raises(deepirl.InputError, match=r"10 x 60 cells but the grid is 20 x 30"):
        deepirl.Problem(grid, np.zeros((10, 60, 3)), demos)
    assert deepirl.Problem(grid, np.zeros((20, 30, 3)), demos).features.shape == (20, 30, 3)
    assert deepirl.Problem(grid, np.zeros((600, 3)), demos).features.shape == (600, 3)


def test_non_finite_features_name_the_cell_and_channel():
    demos = deepirl.Demonstrations(np.zeros((1, 2), np.int32), np.zeros((1, 2), np.int32))
    features = np.zeros((6, 6, 2))
    features[4, 1, 1] = np.nan
    with pytest.raises(deepirl.InputError, match=r"nan at cell \(row 4, col 1\), channel 1"):
        deepirl.Problem(GRID, features, demos)
    flat = np.zeros((36, 2))
    flat[7, 0] = np.inf
    with pytest.raises(deepirl.InputError, match=r"inf at state 7, channel 0"):
        deepirl.Problem(GRID, flat, demos)


def test_integer_and_boolean_features_become_floats_and_strings_are_refused():
    demos = deepirl.Demonstrations(np.zeros((1, 2), np.int32), np.zeros((1, 2), np.int32))
    for features in (np.ones((36, 2), np.int64), np.ones((36, 2), bool)):
        problem = deepirl.Problem(GRID, features, demos)
        assert jnp.issubdtype(problem.features.dtype, jnp.floating)
        np.testing.assert_array_equal(problem.features, 1.0)
    with pytest.raises(deepirl.InputError, match="real numbers"):
        deepirl.Problem(GRID, np.full((36, 2), 1 + 2j), demos)


# --- non-convergence and divergence -----------------------------------------------------------------


def test_unconverged_solves_warn_once_with_the_category_users_can_filter():
    problem = _problem()
    config = deepirl.TrainConfig(iterations=4, chunk=2, max_iter=2, patience=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = deepirl.fit(problem, config=config, progress=False)
    ours = [w for w in caught if issubclass(w.category, deepirl.DeepIRLWarning)]
    assert len(ours) == 1 and issubclass(ours[0].category, deepirl.NotConvergedWarning)
    assert "4 of 4 iterations" in str(ours[0].message) and "max_iter = 2" in str(ours[0].message)
    assert not result.solver_converged and result.unconverged_iterations == 4
    with warnings.catch_warnings():
        warnings.simplefilter("error", deepirl.DeepIRLWarning)
        with pytest.raises(deepirl.NotConvergedWarning):
            deepirl.fit(problem, config=config, progress=False)


def test_a_converged_fit_is_silent():
    with warnings.catch_warnings():
        warnings.simplefilter("error", deepirl.DeepIRLWarning)
        result = deepirl.fit(_problem(), config=deepirl.TrainConfig(iterations=4, chunk=2), progress=False)
    assert result.solver_converged and result.unconverged_iterations == 0


def test_discount_one_without_escape_stops_with_the_iteration_and_the_cause():
    # With deterministic moves every cell can stay forever, so with discount 1 the entropy term
    # makes V grow every sweep (the case of a goal-directed grid given discount=1).
    grid = deepirl.grid_mdp(6, 6, determinism=1.0, discount=1.0, terminal=np.arange(36) == 35)
    features = jax.random.normal(jax.random.key(0), (36, 3))
    demos = deepirl.Demonstrations.from_trajectories([([0, 1, 2], [2, 2, 2])])
    problem = deepirl.Problem(grid, features, demos)
    # The default sweep cap, as test_a_converged_fit_is_silent's fit (the same compiled chunk): the
    # runaway test compares the values with what max_iter sweeps could build, whatever max_iter.
    config = deepirl.TrainConfig(iterations=4, chunk=2)
    with pytest.raises(deepirl.DivergedError, match=r"iteration 1: the soft values grew without bound.*discount = 1"):
        deepirl.fit(problem, config=config, progress=False)
    with pytest.raises(deepirl.DivergedError, match=r"problem 0: training diverged at iteration 1"):
        deepirl.train.fit_many([problem], config=config, progress=False)


class _NaNReward(eqx.Module):
    weight: jax.Array

    def __call__(self, features):
        return features[..., 0] * self.weight


def test_nan_rewards_stop_training_naming_the_iteration():
    problem = _problem()
    build = lambda features, *, key: _NaNReward(jnp.asarray(jnp.nan))  # noqa: E731
    with pytest.raises(deepirl.DivergedError, match=r"iteration 1: the objective or the soft values are not finite"):
        deepirl.fit(problem, build, config=deepirl.TrainConfig(iterations=2, chunk=1), progress=False)


# --- checkpoints ------------------------------------------------------------------------------------


def test_a_custom_builder_fingerprint_is_its_model_not_its_address():
    build = lambda features, *, key: deepirl.rewards.MLPReward(3, (4,), key=key)  # noqa: E731
    again = lambda features, *, key: deepirl.rewards.MLPReward(3, (4,), key=key)  # noqa: E731
    other = lambda features, *, key: deepirl.rewards.MLPReward(3, (5,), key=key)  # noqa: E731
    key = jax.random.key(0)
    features = jnp.zeros((4, 3))
    fingerprint = model_fingerprint(build, build(features, key=key))
    assert "0x" not in fingerprint
    assert fingerprint == model_fingerprint(again, again(features, key=key))
    assert fingerprint != model_fingerprint(other, other(features, key=key))
    assert fingerprint != model_fingerprint(build, build(features, key=jax.random.key(1)))


_RESUME_SCRIPT = textwrap.dedent(
    """
    import sys, jax, jax.numpy as jnp, deepirl
    grid = deepirl.grid_mdp(5, 5)
    features = jax.random.normal(jax.random.key(0), (25, 3))
    policy = deepirl.soft_value_iteration(grid, features[:, 0]).policy
    demos = deepirl.sample_demonstrations(grid, policy, 4, 5, key=jax.random.key(1))
    build = lambda f, *, key: deepirl.rewards.MLPReward(3, (8,), key=key)
    config = deepirl.TrainConfig(iterations=int(sys.argv[2]), chunk=2, checkpoint_every=2, patience=0)
    result = deepirl.fit(deepirl.Problem(grid, features, demos), build, config=config,
                         checkpoint_dir=sys.argv[1], progress=False)
    print(result.resumed_from, result.iterations)
    """
)


@pytest.mark.slow
def test_a_custom_builder_checkpoint_resumes_in_a_new_process(tmp_path):
    def run(iterations):
        done = subprocess.run([sys.executable, "-c", _RESUME_SCRIPT, str(tmp_path), str(iterations)],
                              capture_output=True, text=True, check=True)
        return done.stdout.split()

    assert run(4) == ["0", "4"]
    assert run(6) == ["4", "6"]


def test_a_corrupted_checkpoint_is_a_clear_error(tmp_path):
    problem = _problem()
    config = deepirl.TrainConfig(iterations=2, chunk=2, patience=0)
    deepirl.fit(problem, config=config, checkpoint_dir=tmp_path, progress=False)
    state = tmp_path / "checkpoint.eqx"
    state.write_bytes(state.read_bytes()[:20])
    with pytest.raises(deepirl.InputError, match=r"checkpoint state .*checkpoint.eqx cannot be read"):
        deepirl.fit(problem, config=config, checkpoint_dir=tmp_path, progress=False)
    (tmp_path / "checkpoint.json").write_text('{"fingerprint": ')
    with pytest.raises(deepirl.InputError, match=r"checkpoint.json is not valid JSON"):
        deepirl.fit(problem, config=config, checkpoint_dir=tmp_path, progress=False)
