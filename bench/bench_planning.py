"""Planning benchmark: soft VI, visitation and one whole MaxEnt gradient step on square grids.

For each grid side it times, as medians of repeated runs in this one process:

* ``soft_vi``: soft value iteration from V = 0 to tol 1e-4 (and the time per sweep);
* ``bound``: this machine's exp/log throughput for one sweep's worth of work (5 exp + 1 log per
  state), the lower bound for a soft VI sweep; ``sweep / bound`` is the ratio to it;
* ``visitation``: the discounted visitation of the soft policy from a uniform start, to the default
  mass rule ``Σ|ΔD| <= 1e-5 Σ|D|`` (and its sweeps, the time per sweep and its ratio to a soft VI
  sweep);
* ``cold``: both public calls one after the other, soft VI from V = 0 and the visitation of its
  policy from the uniform start, as a user runs them, beside ``stencil``: the same two solves as
  plain NumPy stencils on the ``[H, W]`` arrays (float32, the move probabilities of the policy
  computed once, the same stopping rules with the same last-place margin; :func:`numpy_stencil`).
  ``stencil / cold`` is how many times faster deepirl is; the NumPy answer's relative L1 distance
  to deepirl's visitation is reported as a check;
* ``step``: one whole training step of a 2-hidden-layer MLP reward (width 64, ReLU, AdaGrad lr 0.1)
  — reward forward, soft VI to 1e-4 warm-started from the previous step, visitation warm-started
  likewise, μ_D − D back-propagated, update — during a training run on expert demonstrations;
* ``mlp``: the reward network's forward + backward alone, so the solver's share of ``step`` shows;
* ``dense``: a plain dense NumPy reference (P as [S, A, S]) of soft VI and visitation to the same
  tolerances, where it fits in memory (side <= 32);
* ``peak MB``: the peak resident memory of a process that ran only that size.

Each size runs in its own subprocess (so its peak memory is its own). Writes
bench/results/planning.json and prints a table. Usage: ``python bench/bench_planning.py
[--sizes 32 128 512 1024] [--steps N] [--width 64] [--solvers-only]``; ``--solvers-only`` skips the
training step and the MLP (the solves alone: about a minute at 1024x1024). XLA sizes its thread pool
from the process's CPU affinity, so ``taskset -c 1 python bench/bench_planning.py`` measures one core
with one thread.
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
VISITATION_TOL = deepirl.planning.VISITATION_TOL
DENSE_MAX_SIDE = 32
#: The solvers' last-place margin on every threshold (deepirl.planning.fixed_point.ULPS), so the
#: NumPy references stop after the same sweeps.
ULPS = 8.0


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


def values_settled(new: np.ndarray, old: np.ndarray) -> bool:
    """Soft VI's rule: ``max|ΔV| <= tol`` plus the solvers' last-place margin of ``max|V|``."""
    eps = np.finfo(new.dtype).eps
    return float(np.max(np.abs(new - old))) <= TOL + ULPS * eps * float(np.max(np.abs(new)))


def mass_settled(new: np.ndarray, old: np.ndarray) -> bool:
    """The visitation's rule: ``Σ|ΔD| <= tol Σ|D|`` plus the last-place margin of ``Σ|D|``."""
    eps = np.finfo(new.dtype).eps
    mass = float(np.sum(np.abs(new)))
    return float(np.sum(np.abs(new - old))) <= (VISITATION_TOL + ULPS * eps) * mass


# --- the NumPy stencil: the same two solves as plain NumPy on the [H, W] arrays ------------------
# Moves off the grid stay in place (docs/conventions.md): a value is read from the clamped
# neighbour, and mass pushed off an edge lands on the edge cell.


def _np_backup_moves(v: np.ndarray) -> tuple[np.ndarray, ...]:
    """V at the intended successor of stay, down, right, up, left."""
    down = np.concatenate([v[1:], v[-1:]], axis=0)
    right = np.concatenate([v[:, 1:], v[:, -1:]], axis=1)
    up = np.concatenate([v[:1], v[:-1]], axis=0)
    left = np.concatenate([v[:, :1], v[:, :-1]], axis=1)
    return v, down, right, up, left


def _np_mix(grid) -> tuple[np.float32, np.float32]:
    """(weight of the intended move beyond the uniform share d - e, the uniform share e = (1 - d) / 4)."""
    determinism = np.float32(grid.determinism)
    slip = (np.float32(1.0) - determinism) / np.float32(4.0)
    return determinism - slip, slip


def _np_q_values(grid, reward: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
    """Q for the 5 actions: the intended move with d - e, each of the 5 moves with e."""
    own, slip = _np_mix(grid)
    moves = _np_backup_moves(v)
    shared = slip * sum(moves)
    discount = np.float32(grid.discount)
    return [reward + discount * (own * m + shared) for m in moves]


def _np_logsumexp(q: list[np.ndarray]) -> np.ndarray:
    top = np.maximum.reduce(q)
    return top + np.log(sum(np.exp(qa - top) for qa in q))


def _np_push(moves: list[np.ndarray], d: np.ndarray) -> np.ndarray:
    """Mass ``moves[k] * d`` moved by move k (stay, down, right, up, left), summed per cell."""
    stay, down, right, up, left = (m * d for m in moves)
    out = stay
    out[1:] += down[:-1]
    out[-1] += down[-1]
    out[:, 1:] += right[:, :-1]
    out[:, -1] += right[:, -1]
    out[:-1] += up[1:]
    out[0] += up[0]
    out[:, :-1] += left[:, 1:]
    out[:, 0] += left[:, 0]
    return out


def _np_soft_value_iteration(grid, reward: np.ndarray, terminal: np.ndarray) -> tuple[np.ndarray, int]:
    """V from V = 0 to soft VI's rule, and the sweeps it took."""
    v, sweeps = np.zeros(reward.shape, np.float32), 0
    while True:
        v_new = np.where(terminal, np.float32(0.0), _np_logsumexp(_np_q_values(grid, reward, v)))
        sweeps += 1
        if values_settled(v_new, v):
            return v_new, sweeps
        v = v_new


def _np_move_probabilities(grid, reward: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
    """The soft policy of V, mixed with the slip once: the probability of each move from each cell."""
    q = _np_q_values(grid, reward, v)
    log_total = _np_logsumexp(q)
    policy = [np.exp(qa - log_total) for qa in q]
    own, slip = _np_mix(grid)
    shared = slip * sum(policy)
    return [own * p + shared for p in policy]


def _np_visitation(grid, moves: list[np.ndarray], terminal: np.ndarray) -> tuple[np.ndarray, int]:
    """D from the start distribution to the visitation's mass rule, and the sweeps it took."""
    init = np.asarray(grid.start, np.float32).reshape(terminal.shape)
    discount = np.float32(grid.discount)
    d, sweeps = init.copy(), 0
    while True:
        d_new = np.where(terminal, np.float32(0.0), init + discount * _np_push(moves, d))
        sweeps += 1
        if mass_settled(d_new, d):
            return d_new, sweeps
        d = d_new


def numpy_stencil(grid, reward) -> tuple[np.ndarray, int, int]:
    """Soft VI from V = 0 and the visitation of its policy from the start, in NumPy float32.

    The same sweeps as deepirl's grid solvers, written the natural NumPy way: shifted slices, the
    policy's move probabilities computed once before the visitation's loop. Returns (D [H, W],
    soft VI sweeps, visitation sweeps).
    """
    shape = (grid.height, grid.width)
    r = np.asarray(reward, np.float32).reshape(shape)
    terminal = np.asarray(grid.terminal).reshape(shape)
    v, value_sweeps = _np_soft_value_iteration(grid, r, terminal)
    d, visitation_sweeps = _np_visitation(grid, _np_move_probabilities(grid, r, v), terminal)
    return d, value_sweeps, visitation_sweeps


def cold_solves(grid, reward) -> jax.Array:
    """Soft VI from V = 0, then the visitation of its policy from the start: the public calls."""
    policy = deepirl.soft_value_iteration(grid, reward).policy
    return deepirl.state_visitation(grid, policy, grid.start).d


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
            if values_settled(v_new, v):
                return v_new, q
            v = v_new

    def visitation(policy):
        p_pi = np.einsum("sa,sat->st", policy, p)
        init = np.full(grid.num_states, 1.0 / grid.num_states)
        d = init.copy()
        while True:
            d_new = init + 0.9 * p_pi.T @ d
            if mass_settled(d_new, d):
                return d_new
            d = d_new

    v, q = soft_vi()
    policy = np.exp(q - v[:, None])
    return median_seconds(soft_vi, repeats=repeats), median_seconds(lambda: visitation(policy), repeats=repeats)


def time_cold_against_stencil(grid, reward, repeats: int) -> dict:
    """The public soft VI + visitation against :func:`numpy_stencil`, and how far their answers are.

    The two alternate, run for run, so a change in the machine's load between them (it is shared)
    reaches both medians alike.
    """
    d = np.asarray(jax.block_until_ready(cold_solves(grid, reward)), np.float64)  # compiles
    cold, stencil = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(cold_solves(grid, reward))
        cold.append(time.perf_counter() - start)
        start = time.perf_counter()
        d_numpy, value_sweeps, visitation_sweeps = numpy_stencil(grid, reward)
        stencil.append(time.perf_counter() - start)
    distance = float(np.abs(d_numpy.reshape(-1) - d).sum() / np.abs(d).sum())
    return {
        "cold_s": float(np.median(cold)),
        "stencil_s": float(np.median(stencil)),
        "stencil_over_cold": float(np.median(stencil) / np.median(cold)),
        "stencil_sweeps_vi_visitation": [value_sweeps, visitation_sweeps],
        "stencil_visitation_l1": distance,
    }


def bench_size(side: int, steps: int, width: int, solvers_only: bool = False) -> dict:
    grid, features, true_reward, demos = synthetic_problem(side)
    repeats = 20 if side <= 128 else 5
    soft = deepirl.soft_value_iteration(grid, true_reward)
    sweeps = int(soft.iterations)
    soft_vi = median_seconds(lambda: deepirl.soft_value_iteration(grid, true_reward).v, repeats=repeats)
    bound = exp_log_bound(grid.num_states, repeats)
    visitation_sweeps = int(deepirl.state_visitation(grid, soft.policy, grid.start).iterations)
    visitation = median_seconds(
        lambda: deepirl.state_visitation(grid, soft.policy, grid.start).d, repeats=repeats
    )
    row = {
        "side": side,
        "states": grid.num_states,
        "soft_vi_s": soft_vi,
        "soft_vi_sweeps": sweeps,
        "sweep_s": soft_vi / sweeps,
        "bound_sweep_s": bound,
        "sweep_over_bound": soft_vi / sweeps / bound,
        "visitation_s": visitation,
        "visitation_sweeps": visitation_sweeps,
        "visitation_sweep_s": visitation / visitation_sweeps,
        "visitation_over_vi_sweep": (visitation / visitation_sweeps) / (soft_vi / sweeps),
        **time_cold_against_stencil(grid, true_reward, repeats),
    }
    if not solvers_only:
        step, step_sweeps = time_training_steps(grid, features, demos, steps if side <= 128 else max(steps // 10, 12), width)
        row.update(step_s=step, step_sweeps_vi_visitation=step_sweeps, mlp_width=width,
                   mlp_forward_backward_s=time_mlp(features, width, repeats))
    row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if side <= DENSE_MAX_SIDE:
        dense_vi, dense_visit = dense_reference(grid, true_reward, repeats=3)
        row.update(dense_soft_vi_s=dense_vi, dense_visitation_s=dense_visit, speedup_soft_vi=dense_vi / soft_vi)
    return row


def fmt(seconds: float) -> str:
    return f"{seconds * 1e3:9.3f}"


def run_in_subprocess(side: int, steps: int, width: int, solvers_only: bool) -> dict:
    """One size in a fresh interpreter, so its peak memory is measured alone."""
    command = [sys.executable, __file__, "--single", str(side), "--steps", str(steps), "--width", str(width)]
    command += ["--solvers-only"] if solvers_only else []
    done = subprocess.run(command, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 128, 512, 1024])
    parser.add_argument("--steps", type=int, default=300, help="training steps timed on small grids")
    parser.add_argument("--width", type=int, default=64, help="hidden width of the MLP reward")
    parser.add_argument("--solvers-only", action="store_true", help="skip the training step and the MLP")
    parser.add_argument("--single", type=int, help=argparse.SUPPRESS)  # internal: one size, JSON out
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "planning.json")
    args = parser.parse_args(argv)
    if args.single is not None:
        print(json.dumps(bench_size(args.single, args.steps, args.width, args.solvers_only)))
        return 0

    rows = []
    print(f"{'side':>5} {'soft VI ms':>10} {'sweeps':>6} {'sweep ms':>9} {'bound ms':>9} {'ratio':>5} "
          f"{'visit ms':>9} {'sweeps':>6} {'sweep ms':>9} {'/VI':>5} {'cold ms':>9} {'stencil ms':>10} {'x':>5} "
          f"{'step ms':>9} {'step sweeps':>12} {'mlp ms':>9} {'peak MB':>8} {'dense VI ms':>11}",
          flush=True)
    for side in args.sizes:
        row = run_in_subprocess(side, args.steps, args.width, args.solvers_only)
        rows.append(row)
        dense = fmt(row["dense_soft_vi_s"]) if "dense_soft_vi_s" in row else "        -"
        if "step_s" in row:
            vi_sw, d_sw = row["step_sweeps_vi_visitation"]
            step = f"{fmt(row['step_s'])} {vi_sw:5.1f}/{d_sw:5.1f} {fmt(row['mlp_forward_backward_s'])}"
        else:
            step = f"{'-':>9} {'-':>12} {'-':>9}"
        print(f"{side:>5} {fmt(row['soft_vi_s']):>10} {row['soft_vi_sweeps']:>6} {fmt(row['sweep_s'])} "
              f"{fmt(row['bound_sweep_s'])} {row['sweep_over_bound']:5.2f} {fmt(row['visitation_s'])} "
              f"{row['visitation_sweeps']:>6} {fmt(row['visitation_sweep_s'])} {row['visitation_over_vi_sweep']:5.2f} "
              f"{fmt(row['cold_s'])} {fmt(row['stencil_s']):>10} {row['stencil_over_cold']:5.2f} "
              f"{step} {row['peak_rss_mb']:8.0f} {dense:>11}", flush=True)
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
