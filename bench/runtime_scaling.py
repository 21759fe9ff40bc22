"""GPIRL against DeepIRL: time of one fit as the number of demonstrations and of states grows.

The DeepIRL paper's central practical claim (SPEC §10.4, issue 5) is that DeepIRL's cost per
iteration does not depend on the number of demonstrations N — they enter only through the
visitation counts μ_D — while GPIRL's grows with N, because its inducing points are the demonstrated
states (an ``[S, n_u]`` kernel, an ``n_u × n_u`` Cholesky and ``n_u`` more optimisation variables).

Two scans, on Objectworld (C = 2, discrete features: the toolkit's GPIRL pairing, plain ARD kernel),
world seed 0, expert demonstrations of length 8 from ``demonstration_key(0)``:

* N ∈ {8, 16, 32, 64, 128, 256} on 32×32;
* n × n ∈ {16², 32², 48², 64²} states at N = 32.

For every setting, side by side in one process:

* **GPIRL**: the warm time of one objective-and-gradient evaluation (median of 5) at the initial
  hyperparameters with ``u = 0`` — what every L-BFGS iteration costs (plus line-search
  evaluations), with the MDP solves inside made equal across N (reward 0); with
  ``--full-fits`` also one whole ``fit_gpirl`` with the default config (5 starts at the loose
  tolerance, the restart, the final tight run), cold: its shapes depend on n_u, so every setting
  compiles anew and the time includes that.
* **DeepIRL**: the warm time of one Algorithm 1 iteration, from ``deepirl.fit`` with the recommended
  configs for discrete features (:func:`deepirl.paper.recommended.recommended_configs`: MLP (64, 64), AdaGrad
  lr 0.01): the jitted 50-iteration chunk that ``deepirl.fit`` runs, compiled once, warm, median of
  5 chunks after a first one; with ``--full-fits`` also the whole recommended fit (2000 iterations),
  which reuses that compiled chunk.

The whole fit's time is iterations × cost per iteration; the iteration counts of GPIRL's fits vary
by a factor of 5 between worlds (bench/gpirl_sweep.py records them), so the per-iteration costs are
the scaling the claim is about. Writes bench/results/runtime_scaling.json and prints a Markdown
table. Usage: ``python bench/runtime_scaling.py [--demos 8 16 ...] [--sizes 16 32 ...] [--full-fits]``.
Not part of the test suite.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import deepirl
from deepirl.baselines.gpirl import GPIRLConfig, fit_gpirl, fit_keys, gpirl_objective, inducing_states, initial_params
from deepirl.paper.protocol import sample_expert_demonstrations
from deepirl.sampling import demonstration_key
from deepirl.problem import Problem
from deepirl.paper.recommended import recommended_configs
from deepirl.train import fit, run_steps, step_settings
from deepirl.train.step import start_run

FEATURES = "discrete"
CHUNK = 50
SEED = 0


def _time(thunk) -> tuple[float, object]:
    start = time.perf_counter()
    out = jax.block_until_ready(thunk())
    return time.perf_counter() - start, out


def gpirl_timings(world, features, demos, full_fit: bool) -> dict:
    config = GPIRLConfig()
    # One objective + gradient evaluation at the first start, warm: what each L-BFGS step costs.
    inducing_key, start_keys, _ = fit_keys(config)
    states = inducing_states(demos, world.mdp.num_states, count=config.num_inducing, key=inducing_key)
    flat = features.reshape(world.mdp.num_states, -1)
    params = initial_params(len(states), flat.shape[1], config, start_keys[0], True, flat.dtype)
    # u = 0 (reward 0): the soft VI and visitation inside then take the same sweeps at every N, so
    # the evaluations differ only by what depends on n_u — kernels, Cholesky, their gradients.
    params = eqx.tree_at(lambda p: p.u, params, jnp.zeros_like(params.u))

    def evaluate():
        return gpirl_objective(world.mdp, flat, flat[states], demos, params)

    _time(evaluate)  # compile
    row = {"inducing": int(len(states)), "evaluation_s": statistics.median(_time(evaluate)[0] for _ in range(5))}
    if full_fit:
        problem = Problem(world.mdp, features, demos)
        fit_s, result = _time(lambda: fit_gpirl(problem, config))
        row.update(fit_s=fit_s, iterations=int(result.iterations))
    return row


def deepirl_timings(world, features, demos, num_demos, full_fit: bool) -> dict:
    model, optimiser, train = recommended_configs(FEATURES, num_demos)
    problem = Problem(world.mdp, features, demos)
    # The jitted chunk of iterations that deepirl.fit runs, timed warm: the first call compiles it.
    state, data = start_run(problem, model.build, optimiser, train, train.seed)
    settings = step_settings(optimiser, train)
    run = lambda state: run_steps(state, data, None, settings, CHUNK, False, False)  # noqa: E731
    state, _ = jax.block_until_ready(run(state))  # compiles; the first 50 iterations settle
    times = []
    for _ in range(5):
        seconds, (state, _) = _time(lambda: run(state))
        times.append(seconds)
    row = {"iteration_s": statistics.median(times) / CHUNK}
    if full_fit:
        fit_s, result = _time(lambda: fit(problem, model, optimiser, train, progress=False))
        row.update(fit_s=fit_s, iterations=int(result.iterations))
    return row


def one_setting(size: int, num_demos: int, full_fits: bool) -> dict:
    world = deepirl.make("objectworld", seed=SEED, size=size)
    features = world.features(FEATURES)
    demos = sample_expert_demonstrations(world, num_demos, key=demonstration_key(SEED))
    row = {"size": size, "states": size * size, "demos": num_demos, "depth": int(features.shape[-1])}
    row["gpirl"] = gpirl_timings(world, features, demos, full_fits)
    row["deepirl"] = deepirl_timings(world, features, demos, num_demos, full_fits)
    return row


def _row(r: dict) -> str:
    g, d = r["gpirl"], r["deepirl"]
    cells = [f"{r['size']}²", str(r["demos"]), str(g["inducing"]), f"{1e3 * g['evaluation_s']:.1f}",
             f"{1e3 * d['iteration_s']:.2f}", f"{g['evaluation_s'] / d['iteration_s']:.1f}"]
    if "fit_s" in g:
        cells += [f"{g['fit_s']:.1f} ({g['iterations']})", f"{d['fit_s']:.1f} ({d['iterations']})"]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", type=int, nargs="+", default=[8, 16, 32, 64, 128, 256], help="N scan on 32x32")
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 48, 64], help="size scan at N = 32")
    parser.add_argument("--full-fits", action="store_true", help="also time whole fits (tens of minutes)")
    args = parser.parse_args()
    settings = [(32, n) for n in args.demos] + [(s, 32) for s in args.sizes if (s, 32) not in [(32, n) for n in args.demos]]
    header = ["states", "N", "GPIRL n_u", "GPIRL ms / evaluation", "DeepIRL ms / iteration", "ratio"]
    if args.full_fits:
        header += ["GPIRL fit s (iterations)", "DeepIRL fit s (iterations)"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    rows = []
    for size, num_demos in settings:
        rows.append(one_setting(size, num_demos, args.full_fits))
        print(_row(rows[-1]), flush=True)
    out = Path(__file__).parent / "results" / "runtime_scaling.json"
    out.parent.mkdir(exist_ok=True)
    meta = {"features": FEATURES, "seed": SEED, "platform": platform.platform(), "jax": jax.__version__,
            "device": str(jax.devices()[0]), "x64": bool(jax.config.jax_enable_x64)}
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"-> {out}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
