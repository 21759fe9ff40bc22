"""The visitation's stopping rule, before and after, side by side in one process.

Before: SPEC §4.2's absolute ``max|ΔD| <= 1e-4``. After: the ``"mass"`` rule, ``Σ|ΔD| <= 1e-5 Σ|D|``
(docs/conventions.md, "Stopping rules"). For each grid side this times, as medians:

* ``visitation``: the visitation of a soft-optimal policy from the uniform start distribution —
  sweeps, milliseconds, and its error against a tight solve (largest error / largest entry, and
  total error / total mass);
* ``step``: training steps of bench_planning.py's problem (MLP reward, soft VI to 1e-4, visitation
  warm-started from the previous step) — visitation sweeps per step (the cost the rule sets; the
  step's time is bench_planning.py's and fit_speed.py's) and the median relative L1 error of the
  step's gradient ``μ_D − D`` against a tight visitation of the same policy.

Usage: ``python bench/stopping_rules.py [--sizes 32 128 512 1024] [--steps 20]``; writes
bench/results/stopping_rules.json and prints a table.
"""

from __future__ import annotations

import argparse
import functools
import json
import platform
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

import deepirl
from bench_planning import median_seconds, mlp_rewards, synthetic_problem
from deepirl.maxent import log_likelihood_and_policy, maxent_statistics
from deepirl.planning import DEFAULT_MAX_ITER, VALUE_TOL, VISITATION_TOL
from deepirl.planning.fixed_point import solve_fixed_point
from deepirl.planning.visitation import visitation_sweep

RULES = {"before": ("absolute", 1e-4), "after": ("mass", VISITATION_TOL)}
TIGHT = ("mass", 1e-9)


def visitation(mdp, policy, init, init_d, rule):
    """The visitation solve of the trainer with a given (rule, tol)."""
    name, tol = rule
    step = functools.partial(visitation_sweep, mdp.policy_push(policy), init, mdp.discount.astype(init.dtype), mdp.terminal)
    return solve_fixed_point(step, init_d, tol, DEFAULT_MAX_ITER, name)


def errors(d, exact) -> tuple[float, float]:
    return (
        float(jnp.max(jnp.abs(d - exact)) / jnp.max(jnp.abs(exact))),
        float(jnp.sum(jnp.abs(d - exact)) / jnp.sum(jnp.abs(exact))),
    )


def bench_visitation(grid, policy, repeats: int) -> dict:
    start = grid.start
    solve = jax.jit(visitation, static_argnames="rule")
    exact = solve(grid, policy, start, start, TIGHT)[0]
    row = {}
    for label, rule in RULES.items():
        d, sweeps, _ = solve(grid, policy, start, start, rule)
        seconds = median_seconds(lambda: solve(grid, policy, start, start, rule)[0], repeats=repeats)
        row[label] = {"sweeps": int(sweeps), "ms": 1e3 * seconds, "max_error": errors(d, exact)[0], "mass_error": errors(d, exact)[1]}
    return row


def bench_steps(grid, features, demos, steps: int) -> dict:
    stats = maxent_statistics(grid, demos)
    params0, rewards = mlp_rewards(features, 64)
    optimiser = optax.adagrad(0.1)

    @functools.partial(jax.jit, static_argnames="rule")
    def step(params, opt_state, v, d, rule):
        reward, pullback = jax.vjp(rewards, params)
        _, solution = log_likelihood_and_policy(grid, reward, stats, v, VALUE_TOL, DEFAULT_MAX_ITER)
        d, sweeps, _ = visitation(grid, solution.policy, stats.init, d, rule)
        exact, _, _ = visitation(grid, solution.policy, stats.init, d, TIGHT)
        gradient_error = jnp.sum(jnp.abs(d - exact)) / jnp.sum(jnp.abs(stats.state_counts - exact))
        (grads,) = pullback(-(stats.state_counts - d))
        updates, opt_state = optimiser.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, solution.v, d, sweeps, gradient_error

    row = {}
    for label, rule in RULES.items():
        params, opt_state = params0, optimiser.init(params0)
        v, d = jnp.zeros(grid.num_states), stats.state_counts
        jax.block_until_ready(step(params, opt_state, v, d, rule))  # compile
        sweeps, errs = [], []
        for _ in range(steps):
            params, opt_state, v, d, used, err = step(params, opt_state, v, d, rule)
            sweeps.append(int(used))
            errs.append(float(err))
        row[label] = {"visitation_sweeps": float(np.mean(sweeps)), "gradient_error": float(np.median(errs))}
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 128, 512, 1024])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "stopping_rules.json")
    args = parser.parse_args()
    results = {"machine": platform.processor() or platform.machine(), "backend": jax.default_backend(), "sizes": {}}
    print(f"{'side':>5} {'rule':>7} | {'vis sweeps':>10} {'vis ms':>8} {'max err':>8} {'mass err':>8} | {'step sweeps':>11} {'grad err':>8}")
    for side in args.sizes:
        grid, features, true_reward, demos = synthetic_problem(side)
        policy = deepirl.soft_value_iteration(grid, true_reward).policy
        repeats = 10 if side <= 128 else 3
        steps = args.steps if side <= 128 else max(2, args.steps // 5)
        vis = bench_visitation(grid, policy, repeats)
        step = bench_steps(grid, features, demos, steps)
        results["sizes"][side] = {"visitation": vis, "step": step}
        for label in RULES:
            v, s = vis[label], step[label]
            print(f"{side:5d} {label:>7} | {v['sweeps']:10d} {v['ms']:8.2f} {v['max_error']:8.1e} {v['mass_error']:8.1e} | "
                  f"{s['visitation_sweeps']:11.1f} {s['gradient_error']:8.1e}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
