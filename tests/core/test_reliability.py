"""The bad-input battery over the public API (docs/reliability.md lists the kinds and outcomes).

Property tests draw random bad inputs — shapes, dtypes, NaN/inf placement, out-of-range and
impossible states, wrong action counts, bad settings, corrupted model directories — and require each
to end in a correct result or an :class:`deepirl.InputError` whose message names the problem: never
another exception type (a traceback for bad input), and never a NaN in a result.
Run it alone with ``python -m pytest tests/test_reliability.py``; ``--hypothesis-seed`` reproduces a run.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import deepirl

GRID = deepirl.grid_mdp(4, 5)  # 20 states, 5 actions: small and fixed, so nothing recompiles
S, A = GRID.num_states, GRID.num_actions
POLICY = jnp.full((S, A), 1.0 / A)
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])

shapes = st.lists(st.integers(0, 25), min_size=0, max_size=3).map(tuple)
bad_values = st.sampled_from([np.nan, np.inf, -np.inf])


def _one_line_error(excinfo, *words: str) -> None:
    message = str(excinfo.value)
    assert "\n" not in message, message
    for word in words:
        assert word in message, (word, message)


# --- rewards and policies into the solvers ---------------------------------------------------------


@FAST
@given(shape=shapes)
def test_rewards_of_a_wrong_shape_are_refused_naming_the_shape(shape):
    assume(shape != (S,))
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.soft_value_iteration(GRID, jnp.zeros(shape))
    _one_line_error(excinfo, "reward", str(S))


@FAST
@given(state=st.integers(0, S - 1), value=bad_values)
def test_non_finite_rewards_name_the_state(state, value):
    reward = np.zeros(S, np.float32)
    reward[state] = value
    for solver in (deepirl.soft_value_iteration, deepirl.value_iteration):
        with pytest.raises(deepirl.InputError) as excinfo:
            solver(GRID, jnp.asarray(reward))
        _one_line_error(excinfo, f"state {state}")


@FAST
@given(actions=st.integers(1, 8), state=st.integers(0, S - 1), kind=st.sampled_from(["negative", "nan", "sum"]))
def test_bad_policies_are_refused_naming_the_state(actions, state, kind):
    policy = np.full((S, actions), 1.0 / actions)
    if actions != A:
        with pytest.raises(deepirl.InputError) as excinfo:
            deepirl.state_visitation(GRID, jnp.asarray(policy), GRID.start)
        _one_line_error(excinfo, "policy", f"({S}, {A})")
        return
    policy[state, 0] = {"negative": -0.5, "nan": np.nan, "sum": 0.9}[kind]
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.state_visitation(GRID, jnp.asarray(policy), GRID.start)
    _one_line_error(excinfo, f"s={state}" if kind != "sum" else f"state {state}")


@FAST
@given(state=st.integers(0, S - 1), value=bad_values)
def test_non_finite_start_terms_name_the_state(state, value):
    init = np.full(S, 1.0 / S)
    init[state] = value
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.state_visitation(GRID, POLICY, jnp.asarray(init))
    _one_line_error(excinfo, f"state {state}")


@FAST
@given(scale=st.floats(1e-30, 1e30), seed=st.integers(0, 3))
def test_visitation_of_any_scale_is_finite_and_scales(scale, seed):
    init = jax.random.uniform(jax.random.key(seed), (S,)) * scale
    result = deepirl.state_visitation(GRID, POLICY, init)
    assert bool(jnp.all(jnp.isfinite(result.d))) and bool(result.converged)
    np.testing.assert_allclose(float(result.d.sum()) / float(init.sum()), 10.0, rtol=1e-3)


# --- demonstrations ----------------------------------------------------------------------------------


@FAST
@given(n=st.integers(1, 4), t=st.integers(1, 6), i=st.integers(0, 3), j=st.integers(0, 5),
       field=st.sampled_from(["state", "action"]), value=st.sampled_from([-1, S, A, 10**6]))
def test_out_of_range_demonstrations_name_trajectory_and_step(n, t, i, j, field, value):
    assume(i < n and j < t)
    assume(not (field == "state" and value == A) and not (field == "action" and value in (S,) and S < A))
    states = np.zeros((n, t), np.int32)
    actions = np.zeros((n, t), np.int32)
    (states if field == "state" else actions)[i, j] = value
    limit = S if field == "state" else A
    assume(not 0 <= value < limit)
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.Demonstrations(states, actions).validate(GRID)
    _one_line_error(excinfo, f"trajectory {i}", f"step {j}")


@FAST
@given(row=st.integers(0, 3), col=st.integers(0, 4), to_row=st.integers(0, 3), to_col=st.integers(0, 4))
def test_impossible_moves_are_refused_and_neighbours_accepted(row, col, to_row, to_col):
    start, end = row * 5 + col, to_row * 5 + to_col
    demos = deepirl.Demonstrations([[start, end]], [[2, 0]])
    if abs(row - to_row) + abs(col - to_col) <= 1:
        demos.validate(GRID)  # a slip or the move itself: possible at determinism 0.7
        return
    with pytest.raises(deepirl.InputError) as excinfo:
        demos.validate(GRID)
    _one_line_error(excinfo, "trajectory 0", "step 0", "impossible")


@FAST
@given(value=st.sampled_from([1.5, np.nan, np.inf, -2, True]))
def test_non_integer_states_are_never_truncated(value):
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.Demonstrations.from_trajectories([([0, value], [0, 0])])
    _one_line_error(excinfo, "trajectory 0", "step 1")


# --- features into a problem ----------------------------------------------------------------------


@FAST
@given(shape=st.lists(st.integers(1, 30), min_size=1, max_size=4).map(tuple), dtype=st.sampled_from(["float32", "int32", "bool", "complex64", "U1"]))
def test_problem_features_of_any_shape_and_dtype_are_used_or_refused(shape, dtype):
    demos = deepirl.Demonstrations([[0, 1]], [[2, 0]])
    features = np.zeros(shape, dtype)
    fits = dtype not in ("complex64", "U1") and (shape[:-1] in ((S,), (4, 5)))
    if fits:
        problem = deepirl.Problem(GRID, features, demos)
        assert jnp.issubdtype(problem.features.dtype, jnp.floating)
        return
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.Problem(GRID, features, demos)
    _one_line_error(excinfo, "features")


@FAST
@given(index=st.tuples(st.integers(0, 3), st.integers(0, 4), st.integers(0, 2)), value=bad_values)
def test_non_finite_features_name_the_cell(index, value):
    features = np.zeros((4, 5, 3), np.float32)
    features[index] = value
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.Problem(GRID, features, deepirl.Demonstrations([[0, 1]], [[2, 0]]))
    _one_line_error(excinfo, f"row {index[0]}, col {index[1]}", f"channel {index[2]}")


# --- settings ----------------------------------------------------------------------------------------

bad_numbers = st.sampled_from([0, -1, np.nan, np.inf, -np.inf])


@FAST
@given(name=st.sampled_from(["iterations", "restarts", "chunk", "checkpoint_every", "tol", "visitation_tol", "max_iter"]),
       value=bad_numbers)
def test_bad_train_settings_are_refused_naming_the_field(name, value):
    assume(not (name in ("iterations", "restarts", "chunk", "checkpoint_every", "max_iter") and isinstance(value, float)
                and not math.isfinite(value)) or True)
    with pytest.raises((deepirl.InputError, OverflowError, ValueError)) as excinfo:
        deepirl.TrainConfig(**{name: value})
    assert isinstance(excinfo.value, deepirl.InputError), repr(excinfo.value)
    _one_line_error(excinfo, name)


@FAST
@given(name=st.sampled_from(["learning_rate", "weight_decay"]), value=st.sampled_from([-1.0, np.nan, -np.inf]))
def test_bad_optimiser_settings_are_refused_naming_the_field(name, value):
    with pytest.raises(deepirl.InputError) as excinfo:
        deepirl.OptimiserConfig(**{name: value})
    _one_line_error(excinfo, name)


def test_an_unknown_optimiser_or_model_kind_is_refused():
    with pytest.raises(deepirl.InputError, match="not an optax optimiser"):
        deepirl.OptimiserConfig("adagradd")
    with pytest.raises(deepirl.InputError, match="unknown model kind"):
        deepirl.ModelConfig(kind="cnn")


def test_a_custom_model_of_the_wrong_output_shape_is_refused():
    problem = deepirl.Problem(GRID, np.zeros((S, 3)), deepirl.Demonstrations([[0, 1]], [[2, 0]]))
    build = lambda features, *, key: deepirl.rewards.LinearReward(2, key=key)  # noqa: E731  (depth 2, not 3)
    with pytest.raises(deepirl.InputError):
        deepirl.fit(problem, build, config=deepirl.TrainConfig(iterations=1), progress=False)
    with pytest.raises(deepirl.InputError, match="not a callable equinox.Module"):
        deepirl.fit(problem, lambda features, *, key: 3.0, config=deepirl.TrainConfig(iterations=1), progress=False)


# --- saved models ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory):
    problem = deepirl.Problem(GRID, jax.random.normal(jax.random.key(0), (S, 3)), deepirl.Demonstrations([[0, 1]], [[2, 0]]))
    result = deepirl.fit(problem, config=deepirl.TrainConfig(iterations=2, chunk=2), progress=False)
    directory = tmp_path_factory.mktemp("model")
    deepirl.save_model(result.model, directory)
    return directory


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_corrupted_model_directory_is_a_clear_error(saved_model, tmp_path_factory, data):
    files = sorted(p.name for p in saved_model.iterdir() if p.is_file())
    name = data.draw(st.sampled_from(files))
    damage = data.draw(st.sampled_from(["truncate", "garbage", "delete", "empty"]))
    copy = tmp_path_factory.mktemp("damaged")
    for path in saved_model.iterdir():
        (copy / path.name).write_bytes(path.read_bytes())
    target = copy / name
    content = target.read_bytes()
    if damage == "truncate":
        target.write_bytes(content[: max(1, len(content) // data.draw(st.integers(2, 10)))])
    elif damage == "garbage":
        target.write_bytes(bytes(data.draw(st.lists(st.integers(0, 255), min_size=1, max_size=64))))
    elif damage == "delete":
        target.unlink()
    else:
        target.write_bytes(b"")
    try:
        model = deepirl.load_model(copy)
    except deepirl.InputError as error:
        assert "\n" not in str(error)
        return
    # A damage that left a loadable model must still predict finite rewards (or refuse).
    rewards = deepirl.predict(model, np.zeros((S, 3), np.float32))
    assert np.all(np.isfinite(rewards))


# --- the command line -----------------------------------------------------------------------------------


def _cli(argv, capsys) -> tuple[int, str]:
    from deepirl.cli import main

    status = main([str(a) for a in argv])
    return status, capsys.readouterr().err


def _one_line_cli_error(status: int, err: str) -> None:
    assert status in (1, 2), (status, err)  # 2: a usage error, 1: bad input
    lines = err.strip().splitlines()
    assert lines and "Traceback" not in err, err
    # One message, the last line; lines before it are notes (the run's configuration).
    assert lines[-1].startswith("deepirl: error:" if status == 1 else "deepirl"), err
    assert sum(line.startswith("deepirl: error:") for line in lines) <= 1, err


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    # Mostly the model's depth (3), so finite results are drawn as well as refusals.
    shape=st.tuples(st.lists(st.integers(0, 6), min_size=0, max_size=3), st.sampled_from([3, 3, 3, 0, 5])).map(
        lambda parts: (*parts[0], parts[1])),
    dtype=st.sampled_from(["float32", "float64", "int16", "bool", "complex64", "U2"]),
    poison=st.sampled_from([None, np.nan, np.inf, -np.inf, 1e39]),
    container=st.sampled_from(["npy", "npz", "npz-two", "bytes"]),
    junk=st.binary(min_size=0, max_size=40),
)
def test_predict_on_any_feature_file_ends_in_finite_rewards_or_one_line(
    saved_model, tmp_path_factory, capsys, shape, dtype, poison, container, junk
):
    directory = tmp_path_factory.mktemp("predict")
    features = np.ones(shape, dtype) if dtype != "U2" else np.full(shape, "ab")
    if poison is not None and features.size and np.issubdtype(features.dtype, np.floating):
        with np.errstate(over="ignore"):
            features.flat[features.size // 2] = poison
    path = directory / ("f.npy" if container in ("npy", "bytes") else "f.npz")
    if container == "npy":
        np.save(path, features)
    elif container == "npz":
        np.savez(path, features=features)
    elif container == "npz-two":
        np.savez(path, a=features, b=features)
    else:
        path.write_bytes(junk)
    out = directory / "r.npy"
    status, err = _cli(["predict", "--model", saved_model, "--features", path, "--out", out], capsys)
    if status == 0:
        rewards = np.load(out)
        assert np.all(np.isfinite(rewards)) and rewards.shape == shape[:-1]
    else:
        _one_line_cli_error(status, err)
        assert not out.exists()


_BAD_TRAIN_OPTIONS = {
    "--demos": ["0", "-3", "x"],
    "--iterations": ["0", "-1", "1.5"],
    "--lr": ["0", "-0.1", "nan", "inf"],
    "--weight-decay": ["-1", "nan"],
    "--size": ["0", "-2"],
    "--seed": ["-1", "abc"],
    "--hidden": ["0", "-4"],
    "--features": ["nonsense"],
    "--env": ["mazeworld"],
    "--algo": ["qlearning"],
    "--optimiser": ["adagradd"],
    "--max-iter": ["0"],
    "--restarts": ["0"],
}


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(sorted(_BAD_TRAIN_OPTIONS)), data=st.data())
def test_train_with_a_bad_option_is_one_line_and_writes_nothing(tmp_path_factory, capsys, option, data):
    value = data.draw(st.sampled_from(_BAD_TRAIN_OPTIONS[option]))
    args = {"--env": "objectworld", "--features": "continuous", "--algo": "deepirl", "--demos": "4",
            "--seed": "0", "--size": "8", "--iterations": "2"}
    args[option] = value
    out = tmp_path_factory.mktemp("train") / "run"
    argv = ["train", "--out", out] + [x for pair in args.items() for x in pair]
    status, err = _cli(argv, capsys)
    _one_line_cli_error(status, err)
    assert not (out / "metrics.json").exists() and not (out / "model").exists()
