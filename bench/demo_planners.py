"""`make demo`: plan on a 32 x 32 grid world and print what each solver costs (a script, not part of the library).

A first look at the foundation: soft value iteration, hard value iteration, visitation and one
MaxEnt gradient, on a random reward, with timings after compilation.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

import deepirl
from deepirl.sampling import sample_demonstrations


def _timed(fn, repeats: int = 20) -> float:
    jax.block_until_ready(fn())  # compile
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main(side: int = 32, seed: int = 0) -> None:
    grid = deepirl.grid_mdp(side, side)
    reward = 5.0 * jax.random.normal(jax.random.key(seed), (grid.num_states,))
    soft = deepirl.soft_value_iteration(grid, reward)
    hard = deepirl.value_iteration(grid, reward)
    demos = sample_demonstrations(grid, soft.policy, 64, 8, key=jax.random.key(seed + 1))
    gradient = deepirl.maxent_gradient(grid, reward, demos)

    print(f"deepirl {deepirl.__version__} on {jax.devices()[0]}: {side}x{side} grid, "
          f"determinism {float(grid.determinism):.1f}, discount {float(grid.discount):.1f}")
    rows = [
        ("soft value iteration", f"{int(soft.iterations)} sweeps", lambda: deepirl.soft_value_iteration(grid, reward).v),
        ("value iteration", f"{int(hard.iterations)} sweeps", lambda: deepirl.value_iteration(grid, reward).v),
        ("state visitation", "uniform start", lambda: deepirl.state_visitation(grid, soft.policy, grid.start).d),
        ("MaxEnt gradient", f"{int(demos.num_pairs)} demo pairs", lambda: deepirl.maxent_gradient(grid, reward, demos).grad),
    ]
    for name, detail, fn in rows:
        print(f"  {name:<22} {_timed(fn):8.3f} ms   ({detail})")
    print(f"  log-likelihood of the demonstrations under their own reward: {float(gradient.log_likelihood):.2f}")
    print(f"  |μ_D − D| (gradient norm): {float(jnp.linalg.norm(gradient.grad)):.3f}; "
          f"visitation mass {float(gradient.visitation.sum()):.1f} = N·T = {int(demos.num_pairs)}")


if __name__ == "__main__":
    main()
