"""Finite-horizon MCE IRL, deepirl against imitation on the same grids — and deepirl's finite horizon
against its own discounted objective.

What it measures, per grid side ``n`` (an ``n × n`` :func:`deepirl.grid_mdp`, determinism 0.7,
5 actions, uniform start):

* **deepirl, finite horizon**: one training iteration of
  ``deepirl.fit(problem, ModelConfig(kind="mlp", hidden=(32, 32)), OptimiserConfig(),
  TrainConfig(horizon=H, horizon_start="initial", horizon_discount=1.0, ...))`` — the reward network
  forward, ``H`` soft backups, ``H`` occupancy pushes, the backward pass through the network and the
  AdaGrad update, all in one compiled step (:mod:`deepirl.mce`). ms/step is ``FitResult.seconds /
  iterations`` of a fit of ``--steps`` iterations in one jitted chunk, run after a first fit of the
  same shape has compiled the program (median over ``--repeats`` fits); iterations/s is ``--steps``
  divided by the wall time of the whole ``fit()`` call (setup, statistics and model build
  included). The bare objective and gradient without the network is timed beside it: ten calls of
  :func:`deepirl.mce.solve_mce` (what :func:`deepirl.mce.mce_gradient` runs) in one jitted
  ``lax.map``, per gradient (the JSON also has a blocking per-call time of ``mce_gradient``).
* **imitation, finite horizon**: ``imitation.algorithms.mce_irl.MCEIRL`` on a
  ``seals.base_envs.TabularModelPOMDP`` holding the same grid as a dense ``P[s, a, s']`` (float64),
  the same features as its observation matrix, the same demonstrations (as ``Trajectory`` objects,
  so imitation computes its own ``demo_state_om``), a ``BasicRewardNet`` (state only, hidden
  ``[32, 32]``) and its default Adam. ms/step is the median wall time of ``trainer._train_step``
  (what ``train()`` runs per iteration: the network forward, ``mce_occupancy_measures`` — which
  calls ``mce_partition_fh`` — the surrogate loss, backprop and the optimiser step; the first call
  is a warm-up, kept only when it is the one step affordable); iterations/s comes from a timed
  ``trainer.train(max_iter=m)`` (early stopping off: ``linf_eps = grad_l2_eps = 0``; it adds one
  final ``mce_partition_fh``) when ``--imitation-budget`` allows ``m >= 2``, else it is
  ``1 / ms-per-step`` (flagged in the JSON).
* **deepirl, discounted**: the same problem, network and optimiser with ``TrainConfig()`` without a
  horizon — the infinite-horizon objective at the grid's discount 0.99 (soft value iteration to
  1e-4 nats and the visitation to 1e-5, warm-started from the previous iteration). Its sweeps per
  step are the mean of ``history["sweeps"]`` of the timed fits; the finite horizon's are exactly
  ``2H``. If a sweep cost the same in both, the finite horizon would cost
  ``(2H / discounted sweeps) ×`` the discounted step; the table prints that prediction beside the
  measured ratio. A finite-horizon time step does more than two sweeps' work — its occupancy pass
  recomputes ``Q_t`` and the policy (a stacked ``[S, A]`` log-softmax) from ``V_{t+1}`` before the
  push — so the measured ratio is the larger; the µs/sweep columns show by how much.

Also per process: peak resident memory (``VmHWM``, the peak of the worker's own address space;
the JSON has ``resource.getrusage`` beside it, which Linux carries over from the parent through
fork and exec, see :func:`peak_rss_mb`) and the library versions, with where deepirl was imported
from and a hash of its finite-horizon code (``PYTHONPATH=<checkout>/src`` benchmarks another
checkout). Each library runs in its own subprocess per size and round, pinned with
``taskset -c <--cpu>`` (default core 0) and single-threaded (``XLA_FLAGS`` with
``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``,
``OMP/OPENBLAS/MKL_NUM_THREADS=1``, ``torch.set_num_threads(1)``); ``--rounds`` rounds interleave
the two libraries (the order alternates per round) and the reported number is the median over
rounds of each round's value (min–max in the JSON).

Choices:

* **Horizon: a fixed H = 64 by default** (``--horizon``; ``--horizon 0`` means ``2 × side``, a path
  across the grid). Both libraries' step costs are linear in ``H`` (deepirl ``O(H S A)``,
  imitation ``O(H S² A)`` — dense matrix-vector products), so their ratio does not depend on ``H``;
  a fixed ``H`` makes the sizes differ in ``S`` alone, and keeps imitation's 128 × 128 step under
  two minutes (measured 105 s; with ``H = 2 × side = 256`` it would be about 4× that, beyond this
  script's ~15 minute budget). 64 is long enough to cross a 32 × 32 grid and half a 64 × 64 one.
* **Discount 1.0 for the finite horizon in both libraries** (imitation's default, deepirl's
  ``horizon_discount=1.0``). In imitation 1.0.1 ``mce_occupancy_measures`` builds its policy with
  ``mce_partition_fh``'s default discount 1.0 whatever ``MCEIRL(discount=...)`` says (only the
  occupancy sum is discounted), so 1.0 is the one value at which both compute the same objective.
  The discounted deepirl objective uses the grid's 0.99.
* **Objectives.** deepirl's ``horizon_start="initial"`` is imitation's form: occupancy from the
  start distribution over the ``H`` decisions. imitation also counts the state after the last
  decision (``H + 1`` occupancy rows, and ``H + 1`` demonstrated observations per trajectory);
  deepirl counts the ``H`` state-action pairs. Same ``H`` backups and ``H`` pushes per step.
* **Data**, made once per size in the parent (deepirl venv) from ``--seed``: Gaussian random
  features ``[S, --features]`` (float32; both libraries read the same array), a random linear
  "true" reward, its finite-horizon soft-optimal policy (:func:`deepirl.planning.finite_horizon.
  finite_horizon_soft_values`, discount 1) and ``--demos`` trajectories of ``H`` actions sampled
  from it with a seeded NumPy generator from the uniform start (``H + 1`` states each). These go
  to an ``.npz`` in a temporary directory (deleted at the end, also on SIGTERM), with, for
  imitation, the dense transitions as an ``.npy`` written block by block (the parent never holds
  them; checked against deepirl's ``GridMDP.to_dense()`` up to 32 × 32). The directory is in
  ``/dev/shm`` (RAM) where there is one, and each imitation worker memory-maps the file read-only
  and touches every page before timing (:func:`scratch_directory` says why); its peak RSS counts
  the mapped pages, so it still shows the 10.7 GB.
* **Dense dtype: float64.** imitation's recursions keep their values in float64 (``V = np.full(...,
  -inf)``), so a float32 ``P`` does not halve the memory: every ``P @ V`` casts the whole array to a
  float64 temporary (measured at 64 × 64: peak 2× the float32 array, 5× slower). At 128 × 128 the
  float64 array is 16384 × 5 × 16384 × 8 B = 10.7 GB, imitation's real cost; it is skipped (and the
  reason recorded) when it exceeds 85% of the memory available, or above ``--imitation-max-side``.
* Optimisers differ (deepirl's default AdaGrad 0.1 with weight decay; imitation's default Adam
  1e-2): a negligible part of a step. deepirl computes in float32 (its default; ``--x64`` for
  float64), imitation's planning in float64 and its network in float32.

Run (from the repository root; a default run took 13.6 minutes on one core, most of it imitation's
128 × 128 steps and writing its 10.7 GB array, 40–120 s)::

    .venv/bin/python bench/mce_speed.py                      # sizes 32 64 128, H = 64, 3 rounds
    .venv/bin/python bench/mce_speed.py --sizes 16 32 --rounds 1 --steps 10   # a quick check

Writes ``bench/results/mce_speed.json`` (``--out``) and ``bench/results/mce_speed.md`` (the
printed markdown tables).

imitation is not a dependency of deepirl. Make its own virtual environment (it needs neither
deepirl nor JAX; a CPU-only torch build is enough, e.g. ``--index-url
https://download.pytorch.org/whl/cpu`` for torch)::

    python3.11 -m venv /work/imitation-venv
    /work/imitation-venv/bin/pip install torch==2.13.0 imitation==1.0.1 seals==0.2.1

and point ``--imitation-python`` at its interpreter (default ``/work/imitation-venv/bin/python``);
if it is missing the script runs deepirl only and says so. This file is also the worker both
subprocesses run (``--worker deepirl|imitation``); at module level it imports only the standard
library and NumPy, which both environments have.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "results" / "mce_speed.json"
DEFAULT_IMITATION_PYTHON = "/work/imitation-venv/bin/python"

DETERMINISM = 0.7
GRID_DISCOUNT = 0.99  # the grids' discount: deepirl's discounted objective
FH_DISCOUNT = 1.0  # the finite horizon's, in both libraries (module docstring)
HIDDEN = (32, 32)
NUM_ACTIONS = 5
MEMORY_FRACTION = 0.85  # largest share of MemAvailable the dense transitions may take
SINGLE_THREAD_ENV = {
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def peak_rss_mb() -> float:
    """This process's peak resident memory, MiB: ``VmHWM`` of ``/proc/self/status`` where there is one.

    ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` is not used for the tables: Linux carries it over
    ``fork`` and ``exec``, so a worker started from the parent reports at least the parent's peak
    at the fork (hundreds of MB of JAX). ``VmHWM`` belongs to the address space ``exec`` made.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return getrusage_peak_mb()


def getrusage_peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def mem_available_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


# --- data (parent, deepirl venv) -------------------------------------------------------------------


def grid_successors(side: int) -> np.ndarray:
    """Intended successor of each (state, action) ``[S, A]``, deepirl's action order (GridMDP.successor_table)."""
    rows, cols = np.divmod(np.arange(side * side), side)
    last = side - 1
    targets = [
        (rows, cols),
        (np.minimum(rows + 1, last), cols),
        (rows, np.minimum(cols + 1, last)),
        (np.maximum(rows - 1, 0), cols),
        (rows, np.maximum(cols - 1, 0)),
    ]
    return np.stack([r * side + c for r, c in targets], axis=1)


def move_probabilities() -> np.ndarray:
    """``[A, K]``: probability that action ``a`` makes move ``k`` (d intended, (1 − d)/4 each other)."""
    slip = (1.0 - DETERMINISM) / 4.0
    return np.where(np.eye(NUM_ACTIONS, dtype=bool), DETERMINISM, slip)


def dense_block(successors: np.ndarray, move_probs: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Rows ``lo:hi`` of ``P[s, a, s']`` (float64) from the moves' cells ``successors [S, K]`` and
    ``P(move k | action a)`` ``move_probs [A, K]``; repeated cells add up, as at the walls."""
    num_states = successors.shape[0]
    num_actions = move_probs.shape[0]
    block = np.zeros((hi - lo, num_actions, num_states))
    rows = np.arange(hi - lo)[:, None, None]
    acts = np.arange(num_actions)[None, :, None]
    targets = successors[lo:hi][:, None, :]  # [n, 1, K]: move k's cell, for every action
    rows, acts, targets = np.broadcast_arrays(rows, acts, targets)
    np.add.at(block, (rows, acts, targets), np.broadcast_to(move_probs, rows.shape))
    return block


def write_dense_transitions(path: Path, successors: np.ndarray, move_probs: np.ndarray, block_rows: int = 256) -> None:
    """``P[s, a, s']`` float64 as an ``.npy``, written in blocks of states (never whole in this process)."""
    num_states = successors.shape[0]
    shape = (num_states, move_probs.shape[0], num_states)
    header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float64)), "fortran_order": False, "shape": shape}
    with open(path, "wb") as f:
        np.lib.format.write_array_header_2_0(f, header)
        for lo in range(0, num_states, block_rows):
            f.write(dense_block(successors, move_probs, lo, min(lo + block_rows, num_states)).tobytes())


def scratch_directory() -> tuple[Path, str]:
    """A temporary directory for the data, in RAM (``/dev/shm``) where that is a tmpfs with room.

    The imitation workers memory-map the dense transitions from there: the pages stay resident
    between processes. From an ordinary disk, or built anew in each worker, every process faults
    10.7 GB in again — measured here at 25–200 s per process, more than the step it feeds — and the
    freeing afterwards slowed the next process on the core (a 32 × 32 deepirl step 8× slower).
    """
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        return Path(tempfile.mkdtemp(prefix="mce_speed_", dir=shm)), "tmpfs"
    return Path(tempfile.mkdtemp(prefix="mce_speed_")), "disk"


def sample_trajectories(policy: np.ndarray, side: int, num: int, rng: np.random.Generator):
    """``num`` trajectories of a time-indexed policy ``[H, S, A]`` from the uniform start: states
    ``[N, H + 1]`` (the last is where the last action led) and actions ``[N, H]``."""
    horizon, num_states, _ = policy.shape
    succ = grid_successors(side)
    move_p = move_probabilities()
    states = np.empty((num, horizon + 1), np.int64)
    actions = np.empty((num, horizon), np.int64)
    states[:, 0] = rng.integers(num_states, size=num)
    for t in range(horizon):
        s = states[:, t]
        p = policy[t, s]
        a = (rng.random((num, 1)) > np.cumsum(p, axis=1)[:, :-1]).sum(axis=1)
        k = (rng.random((num, 1)) > np.cumsum(move_p[a], axis=1)[:, :-1]).sum(axis=1)
        actions[:, t] = a
        states[:, t + 1] = succ[s, k]
    return states, actions


def prepare(side: int, horizon: int, args, directory: Path, dense: bool) -> dict:
    """Write one grid's shared data (and, when ``dense``, imitation's transitions); returns a summary."""
    import deepirl
    from deepirl.planning.finite_horizon import finite_horizon_soft_values

    start = time.perf_counter()
    num_states = side * side
    rng = np.random.default_rng([args.seed, side])
    features = rng.standard_normal((num_states, args.features)).astype(np.float32)
    weights = rng.standard_normal(args.features)
    reward = features.astype(np.float64) @ weights
    reward = reward / reward.std()  # a soft expert neither uniform nor greedy
    mdp = deepirl.grid_mdp(side, side, discount=GRID_DISCOUNT, determinism=DETERMINISM)
    assert np.array_equal(np.asarray(mdp.successor_table()), grid_successors(side))
    solution = finite_horizon_soft_values(mdp, reward.astype(np.float32), horizon, discount=FH_DISCOUNT)
    policy = np.asarray(solution.policy, np.float64)
    policy /= policy.sum(axis=2, keepdims=True)
    states, actions = sample_trajectories(policy, side, args.demos, rng)
    start_dist = np.full(num_states, 1.0 / num_states)
    np.savez(directory / "data.npz", features=features, states=states, actions=actions, start=start_dist)
    summary = {"side": side, "states": num_states, "horizon": horizon, "demos": args.demos, "features": args.features}
    if dense:
        successors, move_probs = grid_successors(side), move_probabilities()
        path = directory / "P.npy"
        write_dense_transitions(path, successors, move_probs)
        summary["dense_bytes"] = path.stat().st_size
        if num_states <= 1024:  # imitation's dense P against deepirl's own dense form, where that is cheap
            check = np.load(path)
            assert np.allclose(check, mdp.to_dense(), atol=1e-6), "dense transitions differ from deepirl's"
            assert np.allclose(check.sum(axis=2), 1.0)
            del check
    summary["prepare_s"] = time.perf_counter() - start
    return summary


# --- the deepirl worker ----------------------------------------------------------------------------


def deepirl_worker(args) -> dict:
    import dataclasses

    import jax
    import jax.numpy as jnp

    import deepirl
    from deepirl.mce import mce_gradient, mce_statistics, solve_mce
    from deepirl.train import ModelConfig, OptimiserConfig, TrainConfig, fit

    data = np.load(Path(args.data) / "data.npz")
    side, horizon, steps = args.side, args.horizon, args.steps
    mdp = deepirl.grid_mdp(side, side, discount=GRID_DISCOUNT, determinism=DETERMINISM)
    demos = deepirl.Demonstrations(data["states"][:, :horizon], data["actions"])
    problem = deepirl.Problem(mdp, data["features"], demos)
    model = ModelConfig(kind="mlp", hidden=HIDDEN)
    optimiser = OptimiserConfig()
    base = TrainConfig(iterations=steps, chunk=steps, patience=0)
    configs = {
        "finite": dataclasses.replace(base, horizon=horizon, horizon_start="initial", horizon_discount=FH_DISCOUNT),
        "discounted": base,
    }

    def one_fit(cfg):
        t0 = time.perf_counter()
        result = fit(problem, model, optimiser, cfg, progress=False)
        wall = time.perf_counter() - t0
        assert result.iterations == steps, result.iterations
        return result, wall

    out: dict = {}
    for name, cfg in configs.items():  # compile both programs first
        result, wall = one_fit(cfg)
        out[name] = {"first_fit_s": wall, "ms_per_step": [], "iterations_per_s": [], "sweeps_per_step": [],
                     "solver_converged": bool(result.solver_converged)}
    for _ in range(args.repeats):  # then alternate the timed fits
        for name, cfg in configs.items():
            result, wall = one_fit(cfg)
            rec = out[name]
            rec["ms_per_step"].append(1e3 * result.seconds / result.iterations)
            rec["iterations_per_s"].append(steps / wall)
            rec["sweeps_per_step"].append(float(np.mean(result.history["sweeps"])))
            rec["solver_converged"] &= bool(result.solver_converged)
    for rec in out.values():
        rec["ms_per_step_median"] = statistics.median(rec["ms_per_step"])
        rec["iterations_per_s_median"] = statistics.median(rec["iterations_per_s"])
        rec["sweeps_per_step_mean"] = float(np.mean(rec["sweeps_per_step"]))

    # The bare objective and gradient (no network), on precomputed statistics: per call of the public
    # deepirl.mce.mce_gradient (blocking, dispatch included), and as compute alone — ten gradients in
    # one jitted lax.map of deepirl.mce.solve_mce (the traceable form the trainer uses).
    stats = mce_statistics(mdp, demos, horizon, discount=FH_DISCOUNT, start="initial")
    reward = jnp.asarray(np.random.default_rng(0).standard_normal(mdp.num_states), stats.target.dtype)
    jax.block_until_ready(mce_gradient(mdp, reward, stats))
    per_call = []
    for _ in range(10):
        t0 = time.perf_counter()
        jax.block_until_ready(mce_gradient(mdp, reward, stats))
        per_call.append(1e3 * (time.perf_counter() - t0))
    batch = 10
    rewards = reward[None] + 0.01 * jnp.arange(batch, dtype=reward.dtype)[:, None]
    many = jax.jit(lambda rs: jax.lax.map(lambda r: solve_mce(mdp, r, stats).grad, rs))
    jax.block_until_ready(many(rewards))
    in_jit = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(many(rewards))
        in_jit.append(1e3 * (time.perf_counter() - t0) / batch)
    out["bare_mce_gradient_ms"] = statistics.median(in_jit)
    out["bare_mce_gradient_per_call_ms"] = statistics.median(per_call)

    out.update(
        library="deepirl",
        version=deepirl.__version__,
        source=source_fingerprint(Path(deepirl.__file__).parent),
        jax=jax.__version__,
        numpy=np.__version__,
        dtype=str(jnp.result_type(float)),
        devices=[str(d) for d in jax.devices()],
        affinity=sorted(os.sched_getaffinity(0)),
        peak_rss_mb=peak_rss_mb(),
        getrusage_maxrss_mb=getrusage_peak_mb(),
    )
    return out


def source_fingerprint(package: Path) -> dict:
    """Where deepirl was imported from and a hash of the finite-horizon code it ran (the working
    tree may differ from any commit; the JSON says which code these numbers are for)."""
    import hashlib

    files = ["mce.py", "planning/finite_horizon.py", "planning/common.py", "mdp.py", "train/step.py"]
    digest = hashlib.sha256()
    for name in files:
        digest.update((package / name).read_bytes())
    return {"path": str(package), "files": files, "sha256": digest.hexdigest()[:16]}


# --- the imitation worker --------------------------------------------------------------------------


def imitation_worker(args) -> dict:
    import gymnasium
    import imitation
    import seals
    import torch as th
    from imitation.algorithms import mce_irl
    from imitation.data import types
    from imitation.rewards import reward_nets
    from imitation.util import logger as imit_logger
    from imitation.util import networks
    from seals import base_envs

    th.set_num_threads(1)
    th.manual_seed(0)
    directory = Path(args.data)
    data = np.load(directory / "data.npz")
    t0 = time.perf_counter()
    # Read-only memory map of the parent's file (in RAM when that is a tmpfs, scratch_directory); the
    # sum maps every page in before any timing, and checks the rows.
    transitions = np.load(directory / "P.npy", mmap_mode="r")
    total = float(np.sum(transitions, dtype=np.float64))
    assert abs(total - transitions.shape[0] * transitions.shape[1]) < 1e-6 * total, total
    load_s = time.perf_counter() - t0
    rss_after_load = peak_rss_mb()
    features, states, actions = data["features"], data["states"], data["actions"]
    num_states = features.shape[0]
    env = base_envs.TabularModelPOMDP(
        transition_matrix=transitions,
        observation_matrix=features,
        reward_matrix=np.zeros(num_states),
        horizon=args.horizon,
        initial_state_dist=data["start"],
    )
    trajectories = [types.Trajectory(obs=states[i], acts=actions[i], infos=None, terminal=True) for i in range(len(states))]
    reward_net = reward_nets.BasicRewardNet(
        env.observation_space, env.action_space,
        use_state=True, use_action=False, use_next_state=False, use_done=False, hid_sizes=list(HIDDEN),
    )
    trainer = mce_irl.MCEIRL(
        trajectories, env, reward_net, rng=np.random.default_rng(0), discount=FH_DISCOUNT,
        linf_eps=0.0, grad_l2_eps=0.0, log_interval=None,
        custom_logger=imit_logger.configure(folder=directory / "imitation-log", format_strs=[]),
    )
    obs_mat = th.as_tensor(env.observation_matrix, dtype=reward_net.dtype, device=reward_net.device)

    def step() -> float:
        t = time.perf_counter()
        trainer._train_step(obs_mat)
        return time.perf_counter() - t

    half = args.imitation_budget / 2.0
    with networks.training(reward_net):
        first = step()
        more = min(args.steps, int(half // first))
        samples = [step() for _ in range(more)]
    note = []
    if not samples:
        samples = [first]
        note.append("one step only (the first, its warm-up included): the budget allows no more")
    median_step = statistics.median(samples)
    train_iters = min(args.steps, int(half // median_step) - 1)  # train(m) costs about m + 0.5 steps
    if train_iters >= 2:
        t = time.perf_counter()
        trainer.train(max_iter=train_iters)
        train_s = time.perf_counter() - t
        iterations_per_s, source = train_iters / train_s, f"train(max_iter={train_iters})"
    else:
        train_s, iterations_per_s, source = None, 1.0 / median_step, "1 / median step (no train run fits the budget)"
        note.append("iterations/s from the step time")
    occupancy = trainer.demo_state_om
    return {
        "library": "imitation",
        "version": imitation.__version__,
        "seals": getattr(seals, "__version__", None),
        "torch": th.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "dense_dtype": str(transitions.dtype),
        "dense_gb": transitions.nbytes / 1e9,
        "load_s": load_s,
        "first_step_s": first,
        "step_s": samples,
        "ms_per_step_median": 1e3 * median_step,
        "steps_timed": len(samples),
        "train_iterations": train_iters if train_iters >= 2 else 0,
        "train_s": train_s,
        "iterations_per_s": iterations_per_s,
        "iterations_per_s_source": source,
        "demo_occupancy_total": float(occupancy.sum()),  # H + 1 per trajectory (imitation counts the last state)
        "torch_threads": th.get_num_threads(),
        "affinity": sorted(os.sched_getaffinity(0)),
        "rss_after_load_mb": rss_after_load,
        "peak_rss_mb": peak_rss_mb(),
        "getrusage_maxrss_mb": getrusage_peak_mb(),
        "notes": note,
    }


def worker_main(args) -> None:
    real_stdout = sys.stdout
    sys.stdout = sys.stderr  # libraries' chatter goes to stderr; stdout carries the one JSON line
    result = deepirl_worker(args) if args.worker == "deepirl" else imitation_worker(args)
    real_stdout.write(json.dumps(result) + "\n")
    real_stdout.flush()


# --- the parent ------------------------------------------------------------------------------------


def run_worker(python: str, library: str, side: int, horizon: int, directory: Path, args) -> dict:
    command = [
        "taskset", "-c", str(args.cpu), python, str(Path(__file__).resolve()), "--worker", library,
        "--data", str(directory), "--side", str(side), "--horizon", str(horizon), "--steps", str(args.steps),
        "--repeats", str(args.repeats), "--imitation-budget", str(args.imitation_budget),
    ]
    env = dict(os.environ, **SINGLE_THREAD_ENV)
    if library == "deepirl":
        env["JAX_PLATFORMS"] = "cpu"
        if args.x64:
            env["JAX_ENABLE_X64"] = "1"
    t0 = time.perf_counter()
    proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=args.worker_timeout)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"library": library, "error": f"exit {proc.returncode}", "stderr_tail": proc.stderr[-3000:], "process_s": wall}
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["process_s"] = wall
    return result


def spread(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "rounds": values}


def summarise(side: int, horizon: int, deep: list[dict], imit: list[dict]) -> dict:
    row: dict = {"side": side, "states": side * side, "horizon": horizon}
    deep = [r for r in deep if "error" not in r]
    imit = [r for r in imit if "error" not in r]
    if deep:
        for name in ("finite", "discounted"):
            row[f"deepirl_{name}_ms"] = spread([r[name]["ms_per_step_median"] for r in deep])
            row[f"deepirl_{name}_it_s"] = spread([r[name]["iterations_per_s_median"] for r in deep])
            row[f"deepirl_{name}_sweeps"] = statistics.median([r[name]["sweeps_per_step_mean"] for r in deep])
            row[f"deepirl_{name}_first_fit_s"] = statistics.median([r[name]["first_fit_s"] for r in deep])
        row["deepirl_bare_mce_gradient_ms"] = spread([r["bare_mce_gradient_ms"] for r in deep])
        row["deepirl_bare_mce_gradient_per_call_ms"] = spread([r["bare_mce_gradient_per_call_ms"] for r in deep])
        row["deepirl_peak_rss_mb"] = max(r["peak_rss_mb"] for r in deep)
        row["deepirl_discounted_converged"] = all(r["discounted"]["solver_converged"] for r in deep)
        fh_ms, disc_ms = row["deepirl_finite_ms"]["median"], row["deepirl_discounted_ms"]["median"]
        fh_sweeps, disc_sweeps = 2 * horizon, row["deepirl_discounted_sweeps"]
        row["deepirl_finite_sweeps"] = fh_sweeps
        row["finite_us_per_sweep"] = 1e3 * fh_ms / fh_sweeps
        row["discounted_us_per_sweep"] = 1e3 * disc_ms / disc_sweeps
        row["finite_over_discounted_measured"] = fh_ms / disc_ms
        row["finite_over_discounted_predicted"] = fh_sweeps / disc_sweeps
    if imit:
        row["imitation_ms"] = spread([r["ms_per_step_median"] for r in imit])
        row["imitation_it_s"] = spread([r["iterations_per_s"] for r in imit])
        row["imitation_it_s_source"] = sorted({r["iterations_per_s_source"] for r in imit})
        row["imitation_peak_rss_mb"] = max(r["peak_rss_mb"] for r in imit)
        row["imitation_steps_timed"] = [r["steps_timed"] for r in imit]
        row["imitation_dense_dtype"] = imit[0]["dense_dtype"]
        row["imitation_dense_gb"] = imit[0]["dense_gb"]
        row["imitation_load_s"] = statistics.median([r["load_s"] for r in imit])
        if deep:
            row["imitation_over_deepirl"] = row["imitation_ms"]["median"] / row["deepirl_finite_ms"]["median"]
    return row


def fmt(x: float, digits: int = 3) -> str:
    """A number with about ``digits`` significant figures, no exponent for ordinary magnitudes."""
    if x is None:
        return "—"
    if x == 0:
        return "0"
    magnitude = int(np.floor(np.log10(abs(x))))
    decimals = max(0, digits - 1 - magnitude)
    return f"{x:,.{decimals}f}"


def markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        f"Finite-horizon MCE IRL, one training iteration (H = {meta['horizon_label']}, discount {FH_DISCOUNT}; "
        f"MLP {list(HIDDEN)}; {meta['demos']} demonstrations; {meta['features']} random features), "
        f"one core ({meta['cpu']}), median over {meta['rounds']} rounds.",
        "",
        "| grid | S | H | deepirl ms/step | imitation ms/step | imitation / deepirl | deepirl it/s | imitation it/s "
        "| imitation peak RSS | deepirl peak RSS | deepirl bare gradient ms (no network) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        imit = "imitation_ms" in r
        deep = "deepirl_finite_ms" in r
        lines.append(
            f"| {r['side']}×{r['side']} | {r['states']:,} | {r['horizon']} "
            f"| {fmt(r['deepirl_finite_ms']['median']) if deep else '—'} "
            f"| {fmt(r['imitation_ms']['median']) if imit else r.get('imitation_skipped', '—')} "
            f"| {fmt(r['imitation_over_deepirl']) + '×' if imit and deep else '—'} "
            f"| {fmt(r['deepirl_finite_it_s']['median']) if deep else '—'} "
            f"| {fmt(r['imitation_it_s']['median']) if imit else '—'} "
            f"| {fmt(r['imitation_peak_rss_mb'] / 1024) + ' GiB' if imit else '—'} "
            f"| {fmt(r['deepirl_peak_rss_mb'] / 1024) + ' GiB' if deep else '—'} "
            f"| {fmt(r['deepirl_bare_mce_gradient_ms']['median']) if deep else '—'} |"
        )
    lines += [
        "",
        f"deepirl: finite horizon (H, discount {FH_DISCOUNT}) against the discounted objective (γ = {GRID_DISCOUNT}, "
        "tol 1e-4 / 1e-5, warm-started), same grid, network and optimiser.",
        "",
        "| grid | finite ms/step | finite sweeps/step (2H) | finite µs/sweep | discounted ms/step "
        "| discounted sweeps/step | discounted µs/sweep | finite / discounted, measured | predicted 2H / discounted sweeps |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        if "deepirl_finite_ms" not in r:
            continue
        lines.append(
            f"| {r['side']}×{r['side']} | {fmt(r['deepirl_finite_ms']['median'])} | {r['deepirl_finite_sweeps']} "
            f"| {fmt(r['finite_us_per_sweep'])} | {fmt(r['deepirl_discounted_ms']['median'])} "
            f"| {fmt(r['deepirl_discounted_sweeps'])} | {fmt(r['discounted_us_per_sweep'])} "
            f"| {fmt(r['finite_over_discounted_measured'])} | {fmt(r['finite_over_discounted_predicted'])} |"
        )
    if meta["notes"]:
        lines += [""] + [f"* {n}" for n in meta["notes"]]
    return "\n".join(lines) + "\n"


def parent_main(args) -> None:
    t_start = time.perf_counter()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})  # the preparation too stays on the benchmark's core
    notes: list[str] = []
    python = args.imitation_python
    have_imitation = bool(python) and Path(python).exists()
    if not have_imitation:
        notes.append(f"imitation not run: no interpreter at {python!r} (deepirl only)")
        print(f"note: {notes[-1]}", file=sys.stderr)
    sizes = list(dict.fromkeys(args.sizes))
    horizons = {side: (2 * side if args.horizon == 0 else args.horizon) for side in sizes}
    # A SIGTERM raises SystemExit, so the finally below still deletes the temporary data (GBs at 128).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(f"terminated; removing {root}"))
    root, storage = scratch_directory()
    print(f"data in {root} ({storage})", file=sys.stderr)
    prepared, skipped = {}, {}
    runs: dict[int, dict[str, list]] = {side: {"deepirl": [], "imitation": []} for side in sizes}
    try:
        for side in sizes:
            directory = root / f"grid{side}"
            directory.mkdir()
            dense = have_imitation
            if dense and side > args.imitation_max_side:
                skipped[side] = f"side {side} > --imitation-max-side {args.imitation_max_side}"
                dense = False
            elif dense:
                need = (side * side) ** 2 * NUM_ACTIONS * 8
                available = mem_available_bytes()
                if available is not None and need > MEMORY_FRACTION * available:
                    skipped[side] = (f"dense P would take {need / 2**30:.1f} GiB, more than {MEMORY_FRACTION:.0%} of the "
                                     f"{available / 2**30:.1f} GiB available")
                    dense = False
            if side in skipped:
                notes.append(f"imitation skipped at {side}×{side}: {skipped[side]}")
                print(f"note: {notes[-1]}", file=sys.stderr)
            prepared[side] = prepare(side, horizons[side], args, directory, dense)
            print(f"prepared {side}×{side} in {prepared[side]['prepare_s']:.1f} s", file=sys.stderr)
        for round_index in range(args.rounds):
            for side in sizes:
                libraries = ["deepirl"] + (["imitation"] if have_imitation and side not in skipped else [])
                if round_index % 2:
                    libraries.reverse()
                for library in libraries:
                    exe = sys.executable if library == "deepirl" else python
                    result = run_worker(exe, library, side, horizons[side], root / f"grid{side}", args)
                    runs[side][library].append(result)
                    if "error" in result:
                        print(f"round {round_index + 1} {side}×{side} {library}: FAILED {result['error']}\n"
                              f"{result['stderr_tail']}", file=sys.stderr)
                    else:
                        ms = result["finite"]["ms_per_step_median"] if library == "deepirl" else result["ms_per_step_median"]
                        extra = f", mapping P {result['load_s']:.1f} s" if library == "imitation" else ""
                        print(f"round {round_index + 1} {side}×{side} {library}: {ms:.3f} ms/step "
                              f"(process {result['process_s']:.1f} s{extra}, peak RSS {result['peak_rss_mb']:.0f} MiB)",
                              file=sys.stderr)
    finally:
        shutil.rmtree(root, ignore_errors=True)

    rows = []
    for side in sizes:
        row = summarise(side, horizons[side], runs[side]["deepirl"], runs[side]["imitation"])
        if side in skipped:
            row["imitation_skipped"] = skipped[side]
        row["prepare"] = prepared[side]
        rows.append(row)
        for library in ("deepirl", "imitation"):
            failed = [r for r in runs[side][library] if "error" in r]
            if failed:
                notes.append(f"{library} at {side}×{side}: {len(failed)} of {len(runs[side][library])} runs failed")
        if not all(r.get("deepirl_discounted_converged", True) for r in [row]):
            notes.append(f"deepirl's discounted solves hit max_iter at {side}×{side}")
        if "imitation_it_s_source" in row and not all(s.startswith("train(") for s in row["imitation_it_s_source"]):
            notes.append(f"imitation it/s at {side}×{side} is 1 / step time in some rounds (no train() run fits --imitation-budget)")
        first_only = sum(1 for r in runs[side]["imitation"] if r.get("notes") and "error" not in r and r["steps_timed"] == 1
                         and r["step_s"] == [r["first_step_s"]])
        if first_only:
            notes.append(f"imitation at {side}×{side}: one step per process in {first_only} of {len(runs[side]['imitation'])} "
                         "rounds, its first (warm-up included)")
    total = time.perf_counter() - t_start
    meta = {
        "horizon_label": "2 × side" if args.horizon == 0 else str(args.horizon),
        "demos": args.demos, "features": args.features, "rounds": args.rounds, "cpu": f"taskset -c {args.cpu}",
        "notes": notes,
    }
    table = markdown(rows, meta)
    versions = {}
    for library in ("deepirl", "imitation"):
        ok = [r for side in sizes for r in runs[side][library] if "error" not in r]
        if ok:
            versions[library] = {k: ok[0].get(k) for k in ("version", "source", "jax", "torch", "seals", "gymnasium", "numpy", "dtype")
                                 if ok[0].get(k) is not None}
    document = {
        "benchmark": "mce_speed",
        "settings": {
            "sizes": sizes, "horizon": args.horizon, "horizons": horizons, "rounds": args.rounds, "steps": args.steps,
            "repeats": args.repeats, "demos": args.demos, "features": args.features, "seed": args.seed,
            "hidden": list(HIDDEN), "determinism": DETERMINISM, "grid_discount": GRID_DISCOUNT,
            "finite_horizon_discount": FH_DISCOUNT, "horizon_start": "initial", "cpu": args.cpu,
            "imitation_budget_s": args.imitation_budget, "imitation_max_side": args.imitation_max_side,
            "imitation_python": python if have_imitation else None, "x64": args.x64, "thread_env": SINGLE_THREAD_ENV,
            "dense_storage": f"{storage}: .npy memory-mapped read-only by the imitation workers",
        },
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count()},
        "versions": versions,
        "rows": rows,
        "runs": {str(side): runs[side] for side in sizes},
        "notes": notes,
        "total_s": total,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(document, indent=2) + "\n")
    out.with_suffix(".md").write_text(table)
    print(table)
    print(f"total {total:.0f} s; wrote {out} and {out.with_suffix('.md')}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128], help="grid sides")
    parser.add_argument("--horizon", type=int, default=64, help="decisions H (0: 2 × side)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds of one process per library and size")
    parser.add_argument("--steps", type=int, default=50,
                        help="iterations of each timed deepirl fit; at most this many timed imitation steps and train() iterations")
    parser.add_argument("--repeats", type=int, default=3, help="timed deepirl fits per objective per process (after one that compiles)")
    parser.add_argument("--imitation-python", default=DEFAULT_IMITATION_PYTHON)
    parser.add_argument("--imitation-max-side", type=int, default=128, help="largest side imitation runs at (its dense P takes 8 S² A bytes)")
    parser.add_argument("--imitation-budget", type=float, default=20.0,
                        help="seconds per imitation process for timed steps and the train() run, after the first step")
    parser.add_argument("--demos", type=int, default=64)
    parser.add_argument("--features", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cpu", type=int, default=0, help="the core every process is pinned to")
    parser.add_argument("--x64", action="store_true", help="deepirl in float64 (JAX_ENABLE_X64=1)")
    parser.add_argument("--worker-timeout", type=float, default=1800.0)
    parser.add_argument("--out", default=str(DEFAULT_OUT))
    parser.add_argument("--worker", choices=["deepirl", "imitation"], help=argparse.SUPPRESS)
    parser.add_argument("--data", help=argparse.SUPPRESS)
    parser.add_argument("--side", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker_main(args)
        return
    if args.rounds < 1 or args.steps < 1 or args.repeats < 1 or args.horizon < 0:
        parser.error("--rounds, --steps and --repeats must be positive, --horizon >= 0")
    parent_main(args)


if __name__ == "__main__":
    main()
