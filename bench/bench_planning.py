"""Planning benchmark: soft VI, visitation and one whole MaxEnt gradient step on square grids.

For each grid side it times, as medians of repeated runs in this one process:

* ``soft_vi``: soft value iteration from V = 0 to tol 1e-4 (and the time per sweep);
* ``bound``: this machine's exp/log throughput for one sweep's worth of work (5 exp + 1 log per
  state), the lower bound for a soft VI sweep; ``sweep / bound`` is the ratio to it;
* ``visitation``: the discounted visitation of the soft policy from a uniform start, to tol 1e-4;
* ``step``: one whole training step of a 2-hidden-layer MLP reward (width 64, ReLU, AdaGrad lr 0.1)
  — reward forward, soft VI to 1e-4 warm-started from the previous step, visitation warm-started
  likewise, μ_D − D back-propagated, update — during a training run on expert demonstrations;
* ``mlp``: the reward network's forward + backward alone, so the solver's share of ``step`` shows;
* ``dense``: a plain dense NumPy reference (P as [S, A, S]) of soft VI and visitation to the same
  tolerance, where it fits in memory (side <= 32);
* ``peak MB``: the peak resident memory of a process that ran only that size.

Each size runs in its own subprocess (so its peak memory is its own). Writes
bench/results/planning.json and prints a table. Usage: ``python bench/bench_planning.py
[--sizes 32 128 512 1024] [--steps N] [--width 64]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

import deepirl  # noqa: E402
from deepirl.maxent import solve_maxent, maxent_statistics  # noqa: E402
from deepirl.sampling import sample_demonstrations  # noqa: E402

TOL = 1e-4
DENSE_MAX_SIDE = 32


def median_seconds(fn, *, repeats: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def synthetic_problem(side: int, seed: int = 0):
    """A grid with 4 smooth random features, a nonlinear ±5-scale true reward and 64 demos of 8 steps."""
    rng = np.random.default_rng(seed)
    grid = deepirl.grid_mdp(side, side)
    raw = rng.normal(size=(side, side, 4))
    kernel = np.ones(5) / 5.0  # smooth each channel a little so features vary spatially
    for axis in (0, 1):
        raw = np.apply_along_axis(lambda x: np.convolve(x, kernel, mode="same"), axis, raw)
    features = jnp.asarray((raw / raw.std()).reshape(-1, 4), jnp.float32)
    true_reward = 5.0 * jnp.tanh(features[:, 0] * features[:, 1]) - 2.0 * jax.nn.relu(features[:, 2])
    expert = deepirl.soft_value_iteration(grid, true_reward).policy
    demos = sample_demonstrations(grid, expert, 64, 8, key=jax.random.key(seed))
    return grid, features, true_reward, demos


def exp_log_bound(num_states: int, repeats: int) -> float:
    """Seconds for 5 exp + 1 log on num_states float32 values: the floor of one soft VI sweep."""
    x = jnp.linspace(-3.0, 3.0, num_states, dtype=jnp.float32)

    @jax.jit
    def work(x):
        return jnp.log(jnp.exp(x) + jnp.exp(x - 0.1) + jnp.exp(x - 0.2) + jnp.exp(x - 0.3) + jnp.exp(x - 0.4))

    sweeps = 20  # amortise dispatch over a loop, as the solver does

    @jax.jit
    def loop(x):
        return jax.lax.fori_loop(0, sweeps, lambda _, y: work(y) - 1.6, x)

    return median_seconds(lambda: loop(x), repeats=repeats) / sweeps


def mlp_rewards(features, width: int):
    """A 2-hidden-layer ReLU MLP applied per state: (initial params, params -> rewards [S])."""
    model = deepirl.rewards.MLPReward(features.shape[1], (width, width), key=jax.random.key(1))
    params, static = eqx.partition(model, eqx.is_inexact_array)
    return params, lambda p: eqx.combine(p, static)(features)


def time_mlp(features, width: int, repeats: int) -> float:
    params, rewards = mlp_rewards(features, width)

    @jax.jit
    def forward_backward(p):
        reward, pullback = jax.vjp(rewards, p)
        return pullback(jnp.ones_like(reward))

    return median_seconds(lambda: forward_backward(params), repeats=repeats)


def make_training_step(grid, features, stats, optimiser, width: int):
    params, rewards = mlp_rewards(features, width)

    @jax.jit
    def step(params, opt_state, v, d):
        reward, pullback = jax.vjp(rewards, params)
        result = solve_maxent(grid, reward, stats, v, d, TOL, deepirl.planning.DEFAULT_MAX_ITER)
        (grads,) = pullback(-result.grad)  # ascend L_D: minimise its negative
        updates, opt_state = optimiser.update(grads, opt_state, params)
        sweeps = (result.value_sweeps, result.visitation_sweeps)
        return optax.apply_updates(params, updates), opt_state, result.v, result.visitation, sweeps

    return params, step


def time_training_steps(grid, features, demos, steps: int, width: int):
    stats = maxent_statistics(grid, demos)
    optimiser = optax.adagrad(0.1)
    params, step = make_training_step(grid, features, stats, optimiser, width)
    opt_state = optimiser.init(params)
    v, d = jnp.zeros(grid.num_states), stats.state_counts
    out = step(params, opt_state, v, d)  # compile
    jax.block_until_ready(out)
    times, sweeps = [], []
    for _ in range(steps):
        start = time.perf_counter()
        params, opt_state, v, d, used = step(params, opt_state, v, d)
        jax.block_until_ready(v)
        times.append(time.perf_counter() - start)
        sweeps.append([int(used[0]), int(used[1])])
    settled = slice(min(10, steps // 2), None)  # the first steps start far from the fixed point
    return float(np.median(times[settled])), np.asarray(sweeps)[settled].mean(axis=0).tolist()


def dense_reference(grid, reward, repeats: int):
    """Soft VI and visitation with a dense [S, A, S] array in NumPy, same tolerance."""
    p = grid.to_dense()
    r = np.asarray(reward, np.float64)

    def soft_vi():
        v = np.zeros(grid.num_states)
        while True:
            q = r[:, None] + 0.9 * np.einsum("sat,t->sa", p, v)
            m = q.max(axis=1)
            v_new = m + np.log(np.exp(q - m[:, None]).sum(axis=1))
            if np.max(np.abs(v_new - v)) <= TOL:
                return v_new, q
            v = v_new

    def visitation(policy):
        p_pi = np.einsum("sa,sat->st", policy, p)
        init = np.full(grid.num_states, 1.0 / grid.num_states)
        d = init.copy()
        while True:
            d_new = init + 0.9 * p_pi.T @ d
            if np.max(np.abs(d_new - d)) <= TOL:
                return d_new
            d = d_new

    v, q = soft_vi()
    policy = np.exp(q - v[:, None])
    return median_seconds(soft_vi, repeats=repeats), median_seconds(lambda: visitation(policy), repeats=repeats)


def bench_size(side: int, steps: int, width: int) -> dict:
    grid, features, true_reward, demos = synthetic_problem(side)
    repeats = 20 if side <= 128 else 5
    soft = deepirl.soft_value_iteration(grid, true_reward)
    sweeps = int(soft.iterations)
    soft_vi = median_seconds(lambda: deepirl.soft_value_iteration(grid, true_reward).v, repeats=repeats)
    bound = exp_log_bound(grid.num_states, repeats)
    visitation = median_seconds(
        lambda: deepirl.state_visitation(grid, soft.policy, grid.start).d, repeats=repeats
    )
    step, step_sweeps = time_training_steps(grid, features, demos, steps if side <= 128 else max(steps // 10, 12), width)
    mlp = time_mlp(features, width, repeats)
    row = {
        "side": side,
        "states": grid.num_states,
        "soft_vi_s": soft_vi,
        "soft_vi_sweeps": sweeps,
        "sweep_s": soft_vi / sweeps,
        "bound_sweep_s": bound,
        "sweep_over_bound": soft_vi / sweeps / bound,
        "visitation_s": visitation,
        "step_s": step,
        "step_sweeps_vi_visitation": step_sweeps,
        "mlp_width": width,
        "mlp_forward_backward_s": mlp,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if side <= DENSE_MAX_SIDE:
        dense_vi, dense_visit = dense_reference(grid, true_reward, repeats=3)
        row.update(dense_soft_vi_s=dense_vi, dense_visitation_s=dense_visit, speedup_soft_vi=dense_vi / soft_vi)
    return row


def fmt(seconds: float) -> str:
    return f"{seconds * 1e3:9.3f}"


def run_in_subprocess(side: int, steps: int, width: int) -> dict:
    """One size in a fresh interpreter, so its peak memory is measured alone."""
    command = [sys.executable, __file__, "--single", str(side), "--steps", str(steps), "--width", str(width)]
    done = subprocess.run(command, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 128, 512, 1024])
    parser.add_argument("--steps", type=int, default=300, help="training steps timed on small grids")
    parser.add_argument("--width", type=int, default=64, help="hidden width of the MLP reward")
    parser.add_argument("--single", type=int, help=argparse.SUPPRESS)  # internal: one size, JSON out
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "planning.json")
    args = parser.parse_args(argv)
    if args.single is not None:
        print(json.dumps(bench_size(args.single, args.steps, args.width)))
        return 0

    rows = []
    print(f"{'side':>5} {'soft VI ms':>10} {'sweeps':>6} {'sweep ms':>9} {'bound ms':>9} {'ratio':>5} "
          f"{'visit ms':>9} {'step ms':>9} {'step sweeps':>12} {'mlp ms':>9} {'peak MB':>8} {'dense VI ms':>11}",
          flush=True)
    for side in args.sizes:
        row = run_in_subprocess(side, args.steps, args.width)
        rows.append(row)
        dense = fmt(row["dense_soft_vi_s"]) if "dense_soft_vi_s" in row else "        -"
        vi_sw, d_sw = row["step_sweeps_vi_visitation"]
        print(f"{side:>5} {fmt(row['soft_vi_s']):>10} {row['soft_vi_sweeps']:>6} {fmt(row['sweep_s'])} "
              f"{fmt(row['bound_sweep_s'])} {row['sweep_over_bound']:5.2f} {fmt(row['visitation_s'])} "
              f"{fmt(row['step_s'])} {vi_sw:5.1f}/{d_sw:5.1f} {fmt(row['mlp_forward_backward_s'])} "
              f"{row['peak_rss_mb']:8.0f} {dense:>11}", flush=True)
    report = {
        "rows": rows,
        "tol": TOL,
        "mlp_width": args.width,
        "dtype": str(jnp.result_type(float)),
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "python": sys.version.split()[0],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
