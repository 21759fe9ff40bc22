"""Seconds and sweeps of one goal-conditioned value solve, by solver and start, on large town maps.

Run: ``taskset -c 1 python bench/goal_solvers.py [--sides 128 256 512] [--repeats 3]``.

For each side a synthetic town (``make_town(TownConfig(height=side, width=side), seed=0)``) and
three cost maps: the town's true cost (the regime a trained network reaches), a constant 3 (just
above the moves' entropy log 8 = 2.08: walkers wander, as at the start of training) and a constant
40 (far above it: values are set by the way to the goal). Three goals: near the centre, near a
corner and near an edge. Each solve runs to the default stopping rule (``tol`` 1e-4, discount
0.99, float32) with

* ``jacobi``, cold (from ``-inf``) — the solver before issue 28;
* ``fast-sweeping``, cold;
* ``fast-sweeping``, started from the map's wandering values (``value_solves.wander_values``, solved
  once per map and timed on its own: a training step solves it once per map for all its goals).

Reported: the median seconds of ``repeats`` timed calls after one compiling call, the sweeps, and
the largest difference of the values from the Jacobi solve's (both are within the stopping rule's
bound of the fixed point, ``(tol + 8 ulps) gamma / (1 - gamma)``). Writes
``bench/results/goal_solvers.json`` (or ``--out``) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

COSTS = ("true", "3", "40")
DISCOUNT = 0.99
TOL = 1e-4
MAX_ITER = 5000


def _timed(call, repeats: int):
    import jax

    out = call()
    jax.block_until_ready(out)
    seconds = []
    for _ in range(repeats):
        started = time.perf_counter()
        out = call()
        jax.block_until_ready(out)
        seconds.append(time.perf_counter() - started)
    return out, statistics.median(seconds)


def _goals(side: int) -> dict[str, tuple[int, int]]:
    return {"centre": (side // 2, side // 3), "corner": (10, 10), "edge": (side - 20, side // 2)}


def measure(side: int, cost_name: str, repeats: int) -> list[dict]:
    import jax.numpy as jnp
    import numpy as np

    from deepirl.planning.goal import grid_values
    from deepirl.navigation.town import TownConfig, make_town
    from deepirl.navigation.terrain import true_cost

    town = make_town(TownConfig(height=side, width=side), seed=0)
    cost = true_cost(town.features) if cost_name == "true" else np.full((side, side), float(cost_name))
    reward = -jnp.asarray(cost, jnp.float32)
    valid = jnp.ones((side, side), bool)
    settings = {"discount": DISCOUNT, "tol": TOL, "max_iter": MAX_ITER}
    wander, wander_s = _timed(lambda: grid_values.wander_values(reward, valid, solver="fast-sweeping", **settings), repeats)
    rows = []
    for goal_name, goal in _goals(side).items():
        goal = jnp.asarray(goal)
        runs = {}
        for label, solver, start in (("jacobi", "jacobi", None), ("fast-sweeping", "fast-sweeping", None),
                                     ("fast-sweeping + wander", "fast-sweeping", wander.values)):
            solution, seconds = _timed(
                lambda: grid_values.goal_values(reward, valid, goal, solver=solver, start=start, **settings), repeats)
            runs[label] = (solution, seconds)
        reference = np.asarray(runs["jacobi"][0].values)
        finite = np.isfinite(reference)
        for label, (solution, seconds) in runs.items():
            values = np.asarray(solution.values)
            rows.append({
                "side": side, "cost": cost_name, "goal": goal_name, "solve": label, "seconds": seconds,
                "sweeps": int(solution.sweeps), "converged": bool(solution.converged),
                "max_diff_from_jacobi": float(np.max(np.abs(values[finite] - reference[finite]))),
                "wander_seconds": wander_s if "wander" in label else None,
                "wander_sweeps": int(wander.sweeps) if "wander" in label else None,
            })
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sides", type=int, nargs="+", default=[128, 256, 512])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "goal_solvers.json")
    args = parser.parse_args()

    from deepirl.runtime import set_cpu_threads

    set_cpu_threads(1)  # one core, as the other benches
    import jax

    rows = []
    print("| side | cost | goal | jacobi s / sweeps | fast sweeping s / sweeps | + wandering start s / sweeps "
          "(its map's solve s / sweeps) |")
    print("|---:|---|---|---:|---:|---:|")
    for side in args.sides:
        for cost in COSTS:
            measured = measure(side, cost, args.repeats)
            rows += measured
            for goal in _goals(side):
                by = {row["solve"]: row for row in measured if row["goal"] == goal}
                j, f, w = by["jacobi"], by["fast-sweeping"], by["fast-sweeping + wander"]
                print(f"| {side} | {cost} | {goal} | {j['seconds']:.3f} / {j['sweeps']} | {f['seconds']:.3f} / "
                      f"{f['sweeps']} | {w['seconds']:.3f} / {w['sweeps']} ({w['wander_seconds']:.3f} / "
                      f"{w['wander_sweeps']}) |", flush=True)
    out = args.out
    out.write_text(json.dumps({"machine": platform.processor() or platform.machine(), "jax": jax.__version__,
                               "backend": jax.default_backend(), "discount": DISCOUNT, "tol": TOL, "rows": rows},
                              indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
