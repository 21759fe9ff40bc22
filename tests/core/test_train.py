"""The Algorithm 1 trainer: gradients, determinism, restarts, early stopping and checkpoints."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.maxent import maxent_statistics
from deepirl.metrics import expected_value_difference
from deepirl.penalties import input_relevance_penalty
from deepirl.rewards import trainable_filter
from deepirl.paper.protocol import sample_expert_demonstrations
from deepirl.sampling import demonstration_key
from deepirl.problem import Problem
from deepirl.train import (
    ModelConfig,
    OptimiserConfig,
    TrainConfig,
    fit,
    fit_many,
    step_data,
    step_settings,
    train_step,
)
from deepirl.train.step import initial_state


#: Demonstrations drawn per world; a problem of ``n`` takes the first ``n`` (each count drawn would
#: compile its own sampler, ~4 s a count and dtype).
DRAWN = 48


#: One step of Algorithm 1 compiled whole, as the trainer runs it: the step tests below share one
#: program per model (run op by op, each test's first step compiled its ~150 operations one by one).
_compiled_step = eqx.filter_jit(train_step)


def _one_step(state, data, settings, iteration=0):
    return _compiled_step(state, data, settings, jnp.asarray(iteration, jnp.int32))


def _small_problem(seed: int = 0, size: int = 8, n: int = 32):
    # Twice the benchmark's object density, so that small worlds have a non-trivial reward.
    assert n <= DRAWN
    world = deepirl.make("objectworld", seed=seed, size=size, placement=0.1)
    drawn = sample_expert_demonstrations(world, DRAWN, key=demonstration_key(seed))
    demos = deepirl.Demonstrations(*(np.asarray(x)[:n] for x in (drawn.states, drawn.actions, drawn.mask)))
    return world, Problem(world.mdp, world.features("continuous"), demos)


def test_linear_model_gradient_is_the_linear_maxent_formula(x64):
    """With LinearReward and no weight decay, the step's gradient is Fᵀ(μ_D − D) (the paper's remark)."""
    world, problem = _small_problem()
    features = problem.features.reshape(-1, problem.feature_depth)
    model = deepirl.rewards.LinearReward(problem.feature_depth, key=jax.random.key(3))
    stats = maxent_statistics(problem.mdp, problem.demos)
    cfg = TrainConfig(objective="sum", tol=1e-12, visitation_tol=1e-12)
    opt = OptimiserConfig(name="sgd", learning_rate=1.0, weight_decay=0.0)
    _, static = eqx.partition(model, trainable_filter(model))
    state = initial_state(model, opt.build(), problem, stats, batched=False)
    new_state, record = _one_step(state, step_data(problem, static, stats, opt, cfg), step_settings(opt, cfg))
    applied = np.asarray(new_state.params.weights - state.params.weights)  # sgd lr 1: + gradient
    result = deepirl.maxent_gradient(problem.mdp, features @ model.weights, problem.demos, tol=1e-12, visitation_tol=1e-12)
    np.testing.assert_allclose(applied, np.asarray(features.T @ result.grad), atol=1e-8)
    np.testing.assert_allclose(float(record.log_likelihood), float(result.log_likelihood), atol=1e-8)


def test_weight_decay_enters_the_step():
    _, problem = _small_problem()
    model = deepirl.rewards.MLPReward(problem.feature_depth, (8, 8), key=jax.random.key(0))
    stats = maxent_statistics(problem.mdp, problem.demos)
    _, static = eqx.partition(model, trainable_filter(model))
    moves = []
    for decay in (0.0, 10.0):
        opt = OptimiserConfig(name="sgd", learning_rate=1e-3, weight_decay=decay)
        state = initial_state(model, opt.build(), problem, stats, batched=False)
        data, settings = step_data(problem, static, stats, opt, TrainConfig()), step_settings(opt, TrainConfig())
        moves.append(np.asarray(_one_step(state, data, settings)[0].params.weights[0] - state.params.weights[0]))
    # Strong decay pulls every weight towards zero on top of the data gradient.
    w = np.asarray(model.weights[0])
    np.testing.assert_allclose(moves[1] - moves[0], -1e-3 * 10.0 * w, rtol=1e-3, atol=1e-7)


def test_input_penalty_enters_the_step_and_the_objective():
    _, problem = _small_problem()
    model = deepirl.rewards.MLPReward(problem.feature_depth, (8, 8), key=jax.random.key(0))
    stats = maxent_statistics(problem.mdp, problem.demos)
    _, static = eqx.partition(model, trainable_filter(model))
    moves, objectives = [], []
    for rho in (0.0, 2.0):
        opt = OptimiserConfig(name="sgd", learning_rate=1e-3, weight_decay=0.0, input_penalty=rho)
        state = initial_state(model, opt.build(), problem, stats, batched=False)
        data, settings = step_data(problem, static, stats, opt, TrainConfig()), step_settings(opt, TrainConfig())
        new_state, record = _one_step(state, data, settings)
        moves.append(np.asarray(new_state.params.weights[0] - state.params.weights[0]))
        objectives.append(float(record.objective))
    w = np.asarray(model.weights[0])
    unit_rows = w / np.linalg.norm(w, axis=1, keepdims=True)
    np.testing.assert_allclose(moves[1] - moves[0], -1e-3 * 2.0 * unit_rows, rtol=1e-3, atol=1e-7)
    penalty = float(input_relevance_penalty(model))
    np.testing.assert_allclose(objectives[0] - objectives[1], 2.0 * penalty, rtol=1e-4)


def test_input_penalty_ramp_goes_linearly_from_zero_to_one():
    from deepirl.train.step import input_penalty_ramp

    ramp = [float(input_penalty_ramp(t, jnp.asarray(4.0))) for t in range(7)]
    assert ramp == [0.0, 0.25, 0.5, 0.75, 1.0, 1.0, 1.0]
    assert float(input_penalty_ramp(0, jnp.asarray(0.0))) == 1.0  # no warmup: the full penalty at once


def test_input_penalty_warmup_ramps_the_step_but_not_the_objective():
    _, problem = _small_problem()
    model = deepirl.rewards.MLPReward(problem.feature_depth, (8, 8), key=jax.random.key(0))
    stats = maxent_statistics(problem.mdp, problem.demos)
    _, static = eqx.partition(model, trainable_filter(model))

    def step(opt, iteration):
        state = initial_state(model, opt.build(), problem, stats, batched=False)
        data, settings = step_data(problem, static, stats, opt, TrainConfig()), step_settings(opt, TrainConfig())
        new_state, record = _one_step(state, data, settings, iteration)
        return np.asarray(new_state.params.weights[0] - state.params.weights[0]), float(record.objective)

    sgd = dict(name="sgd", learning_rate=1e-3, weight_decay=0.0)
    free_move, _ = step(OptimiserConfig(**sgd), 0)
    full_move, full_objective = step(OptimiserConfig(**sgd, input_penalty=2.0), 0)
    for iteration, share in ((0, 0.0), (5, 0.5), (10, 1.0), (40, 1.0)):
        move, objective = step(OptimiserConfig(**sgd, input_penalty=2.0, input_penalty_warmup=10), iteration)
        np.testing.assert_allclose(move - free_move, share * (full_move - free_move), rtol=1e-3, atol=1e-8)
        np.testing.assert_allclose(objective, full_objective, rtol=1e-6)  # always the full prior's


def test_input_penalty_warmup_counts_iterations_across_chunks():
    # Chunks of 20 as the other fits here (one compiled step); the warmup of 30 ramps across the
    # chunk boundary at 20, so a count restarted by the second chunk would ramp again from zero.
    _, problem = _small_problem(n=16)
    model = ModelConfig(hidden=(8, 8))
    warm = OptimiserConfig(learning_rate=0.1, input_penalty=0.3, input_penalty_warmup=30)
    fits = [fit(problem, model, warm, TrainConfig(iterations=40, chunk=chunk, patience=0)) for chunk in (20, 40)]
    for a, b in zip(jax.tree.leaves(fits[0].model), jax.tree.leaves(fits[1].model)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    plain = fit(problem, model, dataclasses.replace(warm, input_penalty_warmup=0), TrainConfig(iterations=40, chunk=20, patience=0))
    assert not np.allclose(np.asarray(plain.model.model.weights[0]), np.asarray(fits[0].model.model.weights[0]))
    with pytest.raises(ValueError, match="input_penalty_warmup must be at least 0, got -1"):
        OptimiserConfig(input_penalty_warmup=-1)


def test_several_warmups_train_side_by_side_and_keep_the_best_objective():
    _, problem = _small_problem(n=16)
    model = ModelConfig(hidden=(8, 8))
    cfg = TrainConfig(iterations=40, chunk=20, patience=0)  # chunks of 20 as the other fits here: one compiled step
    warm = OptimiserConfig(learning_rate=0.1, input_penalty=0.3)
    alone = [fit(problem, model, dataclasses.replace(warm, input_penalty_warmup=k), cfg, progress=False) for k in (0, 20)]
    both = fit(problem, model, dataclasses.replace(warm, input_penalty_warmup=(0, 20)), cfg, progress=False)
    # Each member is the fit of its warmup alone, from the same initialisation.
    np.testing.assert_allclose(both.all_objectives, [a.objective for a in alone], rtol=1e-4)
    winner = int(np.argmax([a.objective for a in alone]))
    assert both.objective == max(both.all_objectives)
    for a, b in zip(jax.tree.leaves(alone[winner].model), jax.tree.leaves(both.model)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    # With restarts, restart r's initialisation is trained with every warmup (member r·W + w).
    grid = fit(problem, model, dataclasses.replace(warm, input_penalty_warmup=(0, 20)), dataclasses.replace(cfg, restarts=2),
               progress=False)
    restarted = fit(problem, model, warm, dataclasses.replace(cfg, restarts=2), progress=False)
    assert len(grid.all_objectives) == 4
    np.testing.assert_allclose(grid.all_objectives[:2], both.all_objectives, rtol=1e-4)
    np.testing.assert_allclose(grid.all_objectives[::2], restarted.all_objectives, rtol=1e-4)


def test_several_warmups_fit_many_matches_fit():
    problems = [_small_problem(seed, n=16)[1] for seed in (0, 1)]
    model, cfg = ModelConfig(hidden=(8, 8)), TrainConfig(iterations=40, chunk=20, patience=0)
    optimiser = OptimiserConfig(learning_rate=0.1, input_penalty=0.3, input_penalty_warmup=(0, 15))
    batch = fit_many(problems, model, optimiser, cfg, progress=False)
    for problem, result in zip(problems, batch):
        np.testing.assert_allclose(result.all_objectives, fit(problem, model, optimiser, cfg, progress=False).all_objectives,
                                   rtol=1e-4)


@pytest.mark.parametrize("value, message", [
    ((), "input_penalty_warmup is empty"),
    ((0, 300, 0), r"input_penalty_warmup \(0, 300, 0\) names a warmup twice"),
    ((0, -3), r"input_penalty_warmup\[1\] must be at least 0, got -3"),
    ("300", "input_penalty_warmup must be an integer"),
])
def test_warmups_are_checked(value, message):
    with pytest.raises(ValueError, match=message):
        OptimiserConfig(input_penalty_warmup=value)


def test_one_warmup_in_a_list_is_that_warmup():
    assert OptimiserConfig(input_penalty_warmup=[300]) == OptimiserConfig(input_penalty_warmup=300)
    assert OptimiserConfig(input_penalty_warmup=[0, 300]).warmups == (0, 300)
    assert OptimiserConfig(input_penalty_warmup=300).warmups == (300,)


def test_layer_decay_scales_each_layers_pull_in_the_step():
    _, problem = _small_problem()
    model = deepirl.rewards.MLPReward(problem.feature_depth, (8, 8), key=jax.random.key(0))
    stats = maxent_statistics(problem.mdp, problem.demos)
    _, static = eqx.partition(model, trainable_filter(model))
    scales = (0.0, 1.0, 0.25)

    def moved(opt):
        state = initial_state(model, opt.build(), problem, stats, batched=False)
        data = step_data(problem, static, stats, opt, TrainConfig(), opt.layer_scales(model))
        new_state, _ = _one_step(state, data, step_settings(opt, TrainConfig()))
        return [np.asarray(new - old) for new, old in zip(new_state.params.weights, state.params.weights)]

    free = moved(OptimiserConfig(name="sgd", learning_rate=1e-3, weight_decay=0.0))
    scaled = moved(OptimiserConfig(name="sgd", learning_rate=1e-3, weight_decay=10.0, layer_decay=scales))
    for layer, (s, w) in enumerate(zip(scales, model.weights)):
        np.testing.assert_allclose(scaled[layer] - free[layer], -1e-3 * 10.0 * s * np.asarray(w), rtol=1e-3, atol=1e-7,
                                   err_msg=f"layer {layer}")
    # All ones is plain weight decay, exactly.
    plain = moved(OptimiserConfig(name="sgd", learning_rate=1e-3, weight_decay=10.0))
    ones = moved(OptimiserConfig(name="sgd", learning_rate=1e-3, weight_decay=10.0, layer_decay=(1, 1, 1)))
    for a, b in zip(plain, ones):
        np.testing.assert_array_equal(a, b)


def test_layer_decay_must_have_one_scale_per_weight_array():
    _, problem = _small_problem()
    with pytest.raises(ValueError, match=r"layer_decay has 2 values \(1.0, 0.1\), but the model .* has 3 weight arrays"):
        fit(problem, ModelConfig(hidden=(8, 8)), OptimiserConfig(layer_decay=(1, 0.1)), TrainConfig(iterations=2), progress=False)
    with pytest.raises(ValueError, match=r"layer_decay\[1\] must lie in \[0, inf\], got -1"):
        OptimiserConfig(layer_decay=(1, -1))
    with pytest.raises(ValueError, match="layer_decay must be a sequence"):
        OptimiserConfig(layer_decay=0.1)
    assert OptimiserConfig(layer_decay=[1, 0.5]).layer_decay == (1.0, 0.5)


def test_the_input_penalty_must_be_non_negative():
    with pytest.raises(ValueError, match="input_penalty must be >= 0"):
        OptimiserConfig(input_penalty=-1.0)


def test_training_a_small_world_end_to_end_lowers_evd():
    # The 8x8 world and network of the other fits here, so their compiled chunk of 20 steps serves
    # (measured: the EVD ends at 0.6 to 1.6 % of the zero reward's on seeds 0 to 3).
    world, problem = _small_problem(n=48)
    constant = float(expected_value_difference(world.mdp, world.true_reward, jnp.zeros(world.mdp.num_states)))
    result = fit(problem, ModelConfig(hidden=(8, 8)), OptimiserConfig(), TrainConfig(iterations=300, chunk=20), progress=False)
    learned = result.model(world.features("continuous")).reshape(-1)
    evd = float(expected_value_difference(world.mdp, world.true_reward, learned))
    assert result.solver_converged
    assert result.history["objective"][-1] > result.history["objective"][0]
    assert evd < 0.5 * constant, (evd, constant)


def test_same_seed_same_model_and_restarts_keep_the_best():
    _, problem = _small_problem()
    cfg = TrainConfig(iterations=60, chunk=20)
    a = fit(problem, ModelConfig(hidden=(8, 8)), config=cfg, progress=False)
    b = fit(problem, ModelConfig(hidden=(8, 8)), config=cfg, progress=False)
    np.testing.assert_array_equal(np.asarray(a.model(problem.features)), np.asarray(b.model(problem.features)))
    # 4 restarts: the members of the side-by-side warmups test's grid (2 restarts x 2 warmups), so its
    # compiled 4-member step serves.
    several = fit(problem, ModelConfig(hidden=(8, 8)), config=dataclasses.replace(cfg, restarts=4), progress=False)
    assert len(several.all_objectives) == 4
    assert several.objective == max(several.all_objectives)
    # Restart 0 of the vmapped run is the single run with the same seed.
    np.testing.assert_allclose(several.all_objectives[0], a.objective, rtol=1e-4)


def test_early_stopping_ends_a_stalled_run():
    _, problem = _small_problem()
    # Nothing moves: the objective stalls. The default optimiser and the 8 8 network of the other fits
    # here, at a learning rate of 1e-9, so the compiled chunk of 20 steps is theirs.
    tiny = OptimiserConfig(learning_rate=1e-9)
    result = fit(problem, ModelConfig(hidden=(8, 8)), tiny, TrainConfig(iterations=1000, patience=40, chunk=20, min_improvement=1e-3), progress=False)
    assert result.stopped_early and result.iterations < 1000


def test_checkpoint_resume_continues_the_same_run(tmp_path):
    _, problem = _small_problem()
    model = ModelConfig(hidden=(8, 8))
    full = fit(problem, model, config=TrainConfig(iterations=80, chunk=20), progress=False)
    first = fit(problem, model, config=TrainConfig(iterations=40, chunk=20, checkpoint_every=20), checkpoint_dir=tmp_path, progress=False)
    assert first.iterations == 40 and (tmp_path / "checkpoint.eqx").exists()
    resumed = fit(problem, model, config=TrainConfig(iterations=80, chunk=20, checkpoint_every=20), checkpoint_dir=tmp_path, progress=False)
    assert resumed.iterations == 80
    np.testing.assert_allclose(resumed.history["objective"], full.history["objective"], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(resumed.model(problem.features)), np.asarray(full.model(problem.features)), atol=1e-5)
    with pytest.raises(ValueError, match="holds the checkpoint of another run"):
        fit(problem, ModelConfig(hidden=(4, 4)), config=TrainConfig(iterations=80), checkpoint_dir=tmp_path, progress=False)


def test_a_second_fit_of_the_same_shape_reuses_the_compiled_step(monkeypatch):
    """Fits differing only in data, seed, learning rate and decay trace the step once."""
    import deepirl.train.step as train  # the module whose run_steps calls train_step

    traced = []
    original = train.train_step
    monkeypatch.setattr(train, "train_step", lambda *a, **k: (traced.append(1), original(*a, **k))[1])
    _, first = _small_problem(seed=11)
    _, second = _small_problem(seed=12)
    cfg = TrainConfig(iterations=20, chunk=20)
    fit(first, ModelConfig(hidden=(4, 4)), OptimiserConfig(learning_rate=0.1, weight_decay=1e-2), cfg, progress=False)
    after_first = len(traced)
    assert after_first > 0
    fit(second, ModelConfig(hidden=(4, 4)), OptimiserConfig(learning_rate=0.05, weight_decay=1e-3), dataclasses.replace(cfg, seed=3), progress=False)
    assert len(traced) == after_first


def test_fit_many_equals_fit_world_by_world_with_its_own_early_stop(x64):
    problems = [_small_problem(seed=s, n=16 + 8 * s)[1] for s in range(3)]  # unequal numbers of demonstrations
    model, opt = ModelConfig(hidden=(8, 8)), OptimiserConfig()
    cfg = TrainConfig(iterations=200, chunk=20, patience=20, min_improvement=1e-2, tol=1e-10, visitation_tol=1e-10)  # stops at 140, 120, 160
    singles = [fit(p, model, opt, dataclasses.replace(cfg, seed=10 + i), progress=False) for i, p in enumerate(problems)]
    batch = fit_many(problems, model, opt, cfg, seeds=[10, 11, 12], progress=False)
    assert len({r.iterations for r in singles}) > 1, "the check needs worlds that stop at different iterations"
    for single, batched, problem in zip(singles, batch, problems):
        assert batched.iterations == single.iterations and batched.stopped_early == single.stopped_early
        np.testing.assert_allclose(batched.history["objective"], single.history["objective"], rtol=1e-9)
        np.testing.assert_allclose(np.asarray(batched.model(problem.features)), np.asarray(single.model(problem.features)), atol=1e-8)


def test_fit_many_refuses_problems_of_different_shapes():
    _, small = _small_problem(size=8)
    # A 10x10 grid with the same feature depth, built without a world or a sampler of its own.
    grid = deepirl.grid_mdp(10, 10)
    large = Problem(grid, np.random.default_rng(0).normal(size=(10, 10, small.feature_depth)),
                    deepirl.Demonstrations.from_trajectories([([0, 1, 2], [1, 1, 1])]))
    with pytest.raises(ValueError, match="problem 1's initial state differs"):
        fit_many([small, large], ModelConfig(hidden=(4,)), config=TrainConfig(iterations=20), progress=False)
    with pytest.raises(ValueError, match="2 seeds for 1 problems"):
        fit_many([small], seeds=[1, 2])


def test_any_optax_optimiser_and_custom_model():
    _, problem = _small_problem()
    custom = lambda features, *, key: deepirl.rewards.LinearReward(features.shape[-1], key=key)  # noqa: E731
    result = fit(problem, custom, OptimiserConfig(name="adam", learning_rate=0.05), TrainConfig(iterations=40, chunk=20), progress=False)
    assert isinstance(result.model, deepirl.rewards.LinearReward)
    # Adam trained it: the objective rose and the weights left their initialisation.
    assert result.objective > result.history["objective"][0] + 1e-3
    start = custom(problem.features, key=jax.random.split(jax.random.key(0), 1)[0])
    assert not np.allclose(result.model.weights, start.weights)


def test_configuration_errors():
    with pytest.raises(ValueError, match="unknown optimiser 'nope'"):
        OptimiserConfig(name="nope")
    with pytest.raises(ValueError, match="unknown model kind"):
        ModelConfig(kind="transformer")
    with pytest.raises(ValueError, match="iterations must be at least 1"):
        TrainConfig(iterations=0)
    grid = deepirl.grid_mdp(3, 3)
    demos = deepirl.Demonstrations([[0]], [[0]])
    with pytest.raises(ValueError, match="features describe 8 states but the MDP has 9"):
        Problem(grid, jnp.zeros((8, 2)), demos)


def test_log1p_transform_is_built_into_the_model_and_needs_standardisation():
    _, problem = _small_problem()
    model = ModelConfig(hidden=(4,), feature_transform="log1p").build(problem.features, key=jax.random.key(0))
    assert model.scaler.transform == "log1p"
    standardised = (np.log1p(np.asarray(problem.features)) - np.asarray(model.scaler.mean)) / np.asarray(model.scaler.std)
    np.testing.assert_allclose(np.asarray(model.scaler(problem.features)), standardised, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="needs standardise=True"):
        ModelConfig(standardise=False, feature_transform="log1p")
    with pytest.raises(ValueError, match="unknown feature_transform 'sqrt'"):
        ModelConfig(feature_transform="sqrt")
