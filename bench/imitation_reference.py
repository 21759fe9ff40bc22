"""Reference outputs from imitation's finite-horizon MCE IRL, written as a test fixture.

This script is the *producer* of ``tests/fixtures/imitation_mce.npz`` and
``tests/fixtures/imitation_mce.json``. It runs imitation's own code
(``imitation.algorithms.mce_irl``: ``mce_partition_fh``, ``mce_occupancy_measures``,
``TabularPolicy``, ``MCEIRL``; ``imitation.data.rollout``; ``imitation.rewards.reward_nets``)
on two small problems and stores the inputs and outputs, so that deepirl's tests can compare
deepirl's solver and trainer against an independent implementation.

Requirements: imitation is *not* a dependency of deepirl and is not installed by the project.
Make a separate virtual environment (it needs neither deepirl nor JAX)::

    python3.11 -m venv /tmp/imitation-venv
    /tmp/imitation-venv/bin/pip install torch==2.13.0 imitation==1.0.1 seals==0.2.1
    /tmp/imitation-venv/bin/python bench/imitation_reference.py --out tests/fixtures

(a CPU-only torch build is enough, e.g. ``--index-url https://download.pytorch.org/whl/cpu``).

``make test`` never runs this script: the tests read only the committed fixture files. Rerun
it only to regenerate the fixture (e.g. after changing a setting here); it is deterministic
(fixed numpy / environment / torch seeds, one torch thread), so rerunning with the same package
versions reproduces the arrays bit for bit.

Problems (float64 throughout):

* ``cliff``: seals' ``CliffWorldEnv(width=7, height=4, horizon=8, use_xy_obs=False)``
  (one-hot observations), discount 1.0 (imitation's default); the solver outputs at discount
  0.9 are recorded too, under ``cliff/discounted/``.
* ``random``: a seeded random ``TabularModelPOMDP`` with 20 states, 3 actions, 5 Gaussian
  observation features, sparse-ish Dirichlet transition rows, a Dirichlet initial
  distribution, reward = observation_matrix @ w (so a linear reward can represent it),
  horizon 10, discount 0.9.

For each problem ``P`` the npz holds (keys ``P/...``): the MDP; ``V, Q, pi`` from
``mce_partition_fh`` and ``D, Dcum`` from ``mce_occupancy_measures`` at the true reward;
expert demonstrations sampled with imitation's rollout utilities from the soft-optimal
``TabularPolicy``; and the result of ``MCEIRL.train`` with a linear ``BasicRewardNet`` on the
observation matrix (``P/learned/...``), including the solver outputs at the learned reward.
The JSON holds versions, settings, the trainer's results and a description of every key.

Usage: ``python bench/imitation_reference.py [--out DIR]`` (default ``tests/fixtures``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import warnings
from pathlib import Path

import gymnasium
import imitation
import numpy as np
import seals
import torch as th
from imitation.algorithms import mce_irl
from imitation.data import rollout
from imitation.rewards import reward_nets
from imitation.util import util as imitation_util
from seals import base_envs
from seals.diagnostics.cliff_world import CliffWorldEnv
from stable_baselines3.common.vec_env import DummyVecEnv

NPZ_NAME = "imitation_mce.npz"
JSON_NAME = "imitation_mce.json"

TORCH_SEED = 0
DEMO_RNG_SEED = 0  # np.random.default_rng seed for the expert policy's sampling + rollout shuffle
ENV_SEED = 0  # venv.seed(ENV_SEED): initial-state and transition sampling of the demo env
TRAINER_RNG_SEED = 0  # MCEIRL's rng (not used by its training loop)
RANDOM_MDP_SEED = 0

LINF_EPS = 1e-3  # imitation's defaults
GRAD_L2_EPS = 1e-4
LR = 0.05
MAX_ITER = 2000

CLIFF = dict(width=7, height=4, horizon=8, use_xy_obs=False)
CLIFF_DISCOUNT = 1.0
CLIFF_EXTRA_DISCOUNT = 0.9
CLIFF_M = 50

RANDOM = dict(n_states=20, n_actions=3, n_features=5, horizon=10, zero_prob=0.3)
RANDOM_DISCOUNT = 0.9
RANDOM_M = 100


# --------------------------------------------------------------------------------------------
# Problems


def make_cliff() -> base_envs.TabularModelPOMDP:
    return CliffWorldEnv(**CLIFF)


def random_mdp_arrays(seed: int = RANDOM_MDP_SEED) -> dict[str, np.ndarray]:
    """The random POMDP's arrays, from one numpy Generator."""
    rng = np.random.default_rng(seed)
    s, a, d = RANDOM["n_states"], RANDOM["n_actions"], RANDOM["n_features"]
    support = rng.random((s, a, s)) >= RANDOM["zero_prob"]
    # every row needs a nonempty support: put back one random successor where it is empty
    empty = ~support.any(axis=-1)
    for i, j in zip(*np.nonzero(empty)):
        support[i, j, rng.integers(s)] = True
    transition = np.zeros((s, a, s))
    for i in range(s):
        for j in range(a):
            idx = np.flatnonzero(support[i, j])
            transition[i, j, idx] = rng.dirichlet(np.ones(len(idx)))
    observation = rng.normal(size=(s, d))
    weights = rng.normal(size=d)
    reward = observation @ weights
    init = rng.dirichlet(np.ones(s))
    return dict(
        transition_matrix=transition,
        observation_matrix=observation,
        reward_matrix=reward,
        initial_state_dist=init,
        true_weights=weights,
    )


def make_random() -> base_envs.TabularModelPOMDP:
    arr = random_mdp_arrays()
    return base_envs.TabularModelPOMDP(
        transition_matrix=arr["transition_matrix"],
        observation_matrix=arr["observation_matrix"],
        reward_matrix=arr["reward_matrix"],
        horizon=RANDOM["horizon"],
        initial_state_dist=arr["initial_state_dist"],
    )


# --------------------------------------------------------------------------------------------
# imitation calls


def solve(env, reward: np.ndarray, discount: float) -> dict[str, np.ndarray]:
    """V, Q, pi (mce_partition_fh) and D, Dcum (mce_occupancy_measures of that pi)."""
    V, Q, pi = mce_irl.mce_partition_fh(env, reward=reward, discount=discount)
    D, Dcum = mce_irl.mce_occupancy_measures(env, reward=reward, pi=pi, discount=discount)
    out = dict(V=V, Q=Q, pi=pi, D=D, Dcum=Dcum)
    for k, v in out.items():
        assert v.dtype == np.float64, (k, v.dtype)
    return out


def sample_demos(make_env, pi: np.ndarray, n_traj: int):
    """Trajectories of the TabularPolicy ``pi`` from imitation's rollout utilities."""
    rng = np.random.default_rng(DEMO_RNG_SEED)
    venv = DummyVecEnv([lambda: base_envs.ExposePOMDPStateWrapper(make_env())])
    venv.seed(ENV_SEED)
    single = make_env()
    expert = mce_irl.TabularPolicy(
        state_space=single.state_space,
        action_space=single.action_space,
        pi=pi,
        rng=rng,
    )
    with warnings.catch_warnings():
        # Discrete (state) observations: imitation warns that it cannot wrap them as a DictObs
        warnings.filterwarnings("ignore", message="tried to wrap", category=UserWarning)
        trajs = rollout.generate_trajectories(
            expert,
            venv,
            sample_until=rollout.make_min_episodes(n_traj),
            rng=rng,
        )
    venv.close()
    assert len(trajs) == n_traj, len(trajs)  # one env: exactly n_traj episodes
    horizon = single.horizon
    for t in trajs:
        assert len(t.acts) == horizon and len(t.obs) == horizon + 1, (len(t.acts), len(t.obs))
        assert t.terminal
    obs = np.stack([np.asarray(t.obs, dtype=np.int64) for t in trajs])
    acts = np.stack([np.asarray(t.acts, dtype=np.int64) for t in trajs])
    return trajs, obs, acts


class RecordingMCEIRL(mce_irl.MCEIRL):
    """imitation's MCEIRL, unchanged, except that it remembers what each step computed."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.step_rewards: list[np.ndarray] = []
        self.step_linf: list[float] = []

    def _train_step(self, obs_mat):
        predicted_r_np, visitations = super()._train_step(obs_mat)
        assert predicted_r_np.dtype == np.float64, predicted_r_np.dtype
        self.step_rewards.append(predicted_r_np.copy())
        self.step_linf.append(float(np.max(np.abs(self.demo_state_om - visitations))))
        return predicted_r_np, visitations


def linear_reward_net(env) -> reward_nets.BasicRewardNet:
    net = reward_nets.BasicRewardNet(
        env.observation_space,
        env.action_space,
        use_state=True,
        use_action=False,
        use_next_state=False,
        use_done=False,
        hid_sizes=[],
    ).double()
    layers = [m for m in net.mlp.children() if type(m).__name__ != "SqueezeLayer"]
    assert len(layers) == 1 and type(layers[0]) is th.nn.Linear, layers  # linear + bias only
    assert len(list(net.parameters())) == 2
    assert layers[0].in_features == env.observation_matrix.shape[1] and layers[0].out_features == 1
    assert layers[0].bias is not None
    assert net.dtype == th.float64
    return net


def net_params(net) -> tuple[np.ndarray, np.ndarray]:
    (layer,) = [m for m in net.mlp.children() if isinstance(m, th.nn.Linear)]
    w = layer.weight.detach().cpu().numpy()[0].copy()
    b = layer.bias.detach().cpu().numpy().copy()
    return w, b


def net_reward(net, obs_mat: np.ndarray) -> np.ndarray:
    with th.no_grad():
        r = net(th.as_tensor(obs_mat, dtype=th.float64), None, None, None)
    r = mce_irl.squeeze_r(r).cpu().numpy()
    assert r.dtype == np.float64
    return r


def train_mce(env, trajs, discount: float, obs_f64: np.ndarray, demo_obs: np.ndarray):
    th.manual_seed(TORCH_SEED)
    net = linear_reward_net(env)
    w0, b0 = net_params(net)
    # the net is linear + bias: check on the observation matrix
    assert np.allclose(net_reward(net, obs_f64), obs_f64 @ w0 + b0[0], rtol=0, atol=1e-12)
    trainer = RecordingMCEIRL(
        trajs,
        env,
        net,
        rng=np.random.default_rng(TRAINER_RNG_SEED),
        optimizer_cls=th.optim.Adam,
        optimizer_kwargs=dict(lr=LR),
        discount=discount,
        linf_eps=LINF_EPS,
        grad_l2_eps=GRAD_L2_EPS,
        log_interval=None,
    )
    demo_om = np.asarray(trainer.demo_state_om, dtype=np.float64).copy()
    # the trainer's demo occupancy: sum_t gamma^t 1[obs_t = s] over all H+1 obs, / #trajectories
    mine = np.zeros(env.state_dim)
    for row in demo_obs:
        np.add.at(mine, row, discount ** np.arange(len(row)))
    mine /= len(demo_obs)
    assert np.allclose(demo_om, mine, rtol=0, atol=1e-12)

    final_om = np.asarray(trainer.train(max_iter=MAX_ITER), dtype=np.float64)
    iterations = len(trainer.step_rewards)
    grad_norm = imitation_util.tensor_iter_norm([p.grad for p in net.parameters()]).item()
    linf = float(np.max(np.abs(final_om - demo_om)))
    assert linf == trainer.step_linf[-1]
    if linf <= LINF_EPS:
        stop = "linf_eps"
    elif grad_norm <= GRAD_L2_EPS:
        stop = "grad_l2_eps"
    else:
        assert iterations == MAX_ITER
        stop = "max_iter"

    w, b = net_params(net)
    reward = net_reward(net, obs_f64)
    assert np.allclose(reward, obs_f64 @ w + b[0], rtol=0, atol=1e-12)
    last_step_reward = trainer.step_rewards[-1]
    # train() returns the occupancy of the reward *before* its last optimizer step, computed by
    # mce_occupancy_measures with pi=None -- i.e. the policy of mce_partition_fh's default
    # discount 1.0, then discounted with `discount`.
    _, check = mce_irl.mce_occupancy_measures(env, reward=last_step_reward, discount=discount)
    assert np.array_equal(check, final_om)
    _, trainer_conv = mce_irl.mce_occupancy_measures(env, reward=reward, discount=discount)

    arrays = dict(
        demo_state_om=demo_om,
        reward=reward,
        weight=w,
        bias=b,
        init_weight=w0,
        init_bias=b0,
        trainer_Dcum=final_om,
        last_step_reward=last_step_reward,
        linf_history=np.asarray(trainer.step_linf),
        Dcum_trainer_convention=trainer_conv,
    )
    for k, v in solve(env, reward, discount).items():
        arrays[k] = v
    info = dict(
        iterations=iterations,
        max_iter=MAX_ITER,
        stop_reason=stop,
        final_linf_gap=linf,
        final_grad_l2=grad_norm,
        final_linf_gap_at_final_reward=float(np.max(np.abs(arrays["Dcum"] - demo_om))),
    )
    return arrays, info


# --------------------------------------------------------------------------------------------
# Problems end to end


def mdp_arrays(env, discount: float) -> dict[str, np.ndarray]:
    return dict(
        transition_matrix=np.asarray(env.transition_matrix, dtype=np.float64),
        observation_matrix=np.asarray(env.observation_matrix, dtype=np.float64),
        reward_matrix=np.asarray(env.reward_matrix, dtype=np.float64),
        initial_state_dist=np.asarray(env.initial_state_dist, dtype=np.float64),
        horizon=np.asarray(env.horizon, dtype=np.int64),
        discount=np.asarray(discount, dtype=np.float64),
    )


def run_problem(make_env, discount: float, n_traj: int, extra_discounts=()):
    env = make_env()
    arrays = mdp_arrays(env, discount)
    # the float cast is exact (CliffWorld's observation matrix is float32 one-hot)
    assert np.array_equal(arrays["observation_matrix"], env.observation_matrix)
    reward = arrays["reward_matrix"]
    true = solve(env, reward, discount)
    arrays.update(true)
    for name, g in extra_discounts:
        for k, v in solve(env, reward, g).items():
            arrays[f"{name}/{k}"] = v
        arrays[f"{name}/discount"] = np.asarray(g, dtype=np.float64)
    _, arrays["Dcum_trainer_convention"] = mce_irl.mce_occupancy_measures(
        env, reward=reward, discount=discount
    )
    trajs, obs, acts = sample_demos(make_env, true["pi"], n_traj)
    arrays["demo_obs"] = obs
    arrays["demo_acts"] = acts
    learned, info = train_mce(env, trajs, discount, arrays["observation_matrix"], obs)
    for k, v in learned.items():
        arrays[f"learned/{k}"] = v
    meta = dict(
        observation_dtype_in_env=str(env.observation_matrix.dtype),
        n_states=int(env.state_dim),
        n_actions=int(env.action_dim),
        n_features=int(env.observation_matrix.shape[1]),
        horizon=int(env.horizon),
        discount=discount,
        n_demos=n_traj,
        trainer=info,
    )
    return arrays, meta


DESCRIPTIONS = {
    "transition_matrix": "[S,A,S] P(s'|s,a) of the env",
    "observation_matrix": "[S,F] observation features per state (float64; reward net input)",
    "reward_matrix": "[S] true state reward of the env",
    "initial_state_dist": "[S] initial state distribution",
    "horizon": "scalar int H (number of actions per episode; H+1 observations)",
    "discount": "scalar discount used for this problem's solver / trainer outputs",
    "true_weights": "[F] random-problem weights w, reward_matrix = observation_matrix @ w",
    "V": "[H,S] mce_partition_fh soft value at the true reward",
    "Q": "[H,S,A] mce_partition_fh soft Q at the true reward (Q[H-1] = r, no continuation)",
    "pi": "[H,S,A] mce_partition_fh policy exp(Q - V) at the true reward",
    "D": "[H+1,S] mce_occupancy_measures state distribution per time step, policy = pi above",
    "Dcum": "[S] sum_t discount^t D[t] over t = 0..H, policy = pi above",
    "Dcum_trainer_convention": (
        "[S] mce_occupancy_measures(env, reward, discount) with pi=None, as MCEIRL calls it: "
        "pi from mce_partition_fh's default discount 1.0, then discounted occupancy"
    ),
    "discounted/V": "cliff only: [H,S] V at the true reward with discount 0.9",
    "discounted/Q": "cliff only: [H,S,A] Q with discount 0.9",
    "discounted/pi": "cliff only: [H,S,A] pi with discount 0.9",
    "discounted/D": "cliff only: [H+1,S] D of that pi",
    "discounted/Dcum": "cliff only: [S] Dcum of that pi, discounted with 0.9",
    "discounted/discount": "cliff only: scalar 0.9",
    "demo_obs": "[M,H+1] int64 states of the expert trajectories (TabularPolicy of pi)",
    "demo_acts": "[M,H] int64 actions of the expert trajectories",
    "learned/demo_state_om": (
        "[S] MCEIRL.demo_state_om: sum over trajectories and t=0..H of discount^t 1[obs_t=s], "
        "divided by the number of trajectories"
    ),
    "learned/reward": "[S] final reward net applied to observation_matrix (after the last Adam step)",
    "learned/weight": "[F] final linear weight of the reward net",
    "learned/bias": "[1] final bias of the reward net",
    "learned/init_weight": "[F] reward net weight at initialisation (torch seed 0)",
    "learned/init_bias": "[1] reward net bias at initialisation",
    "learned/trainer_Dcum": (
        "[S] what MCEIRL.train() returned: occupancy at last_step_reward (the reward *before* "
        "the last Adam step), with the trainer's pi=None convention"
    ),
    "learned/last_step_reward": "[S] reward predicted in the trainer's last step",
    "learned/linf_history": "[iterations] |visitations - demo_state_om|_inf at each trainer step",
    "learned/Dcum_trainer_convention": "[S] trainer-convention occupancy at learned/reward",
    "learned/V": "[H,S] mce_partition_fh at learned/reward with the problem's discount",
    "learned/Q": "[H,S,A] same, Q",
    "learned/pi": "[H,S,A] same, pi",
    "learned/D": "[H+1,S] mce_occupancy_measures of learned/pi",
    "learned/Dcum": "[S] discounted Dcum of learned/pi",
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("tests/fixtures"))
    args = parser.parse_args(argv)

    th.set_num_threads(1)
    th.manual_seed(TORCH_SEED)

    arrays: dict[str, np.ndarray] = {}
    problems = {}
    cliff, problems["cliff"] = run_problem(
        make_cliff, CLIFF_DISCOUNT, CLIFF_M, extra_discounts=[("discounted", CLIFF_EXTRA_DISCOUNT)]
    )
    rand, problems["random"] = run_problem(make_random, RANDOM_DISCOUNT, RANDOM_M)
    rand["true_weights"] = random_mdp_arrays()["true_weights"]
    for prefix, d in (("cliff", cliff), ("random", rand)):
        for k, v in d.items():
            arrays[f"{prefix}/{k}"] = v

    args.out.mkdir(parents=True, exist_ok=True)
    npz = args.out / NPZ_NAME
    np.savez_compressed(npz, **arrays)
    with np.load(npz) as f:
        assert sorted(f.files) == sorted(arrays)
        for k in f.files:
            assert np.array_equal(f[k], arrays[k]) and f[k].dtype == arrays[k].dtype, k

    keys = {}
    for k, v in arrays.items():
        sub = k.split("/", 1)[1]
        keys[k] = dict(shape=list(v.shape), dtype=str(v.dtype), description=DESCRIPTIONS[sub])
    meta = dict(
        description=(
            "Reference outputs of imitation's finite-horizon MCE IRL (mce_partition_fh, "
            "mce_occupancy_measures, TabularPolicy rollouts, MCEIRL with a linear BasicRewardNet) "
            "on seals CliffWorld and a random TabularModelPOMDP; produced by "
            "bench/imitation_reference.py"
        ),
        versions=dict(
            imitation=imitation.__version__,
            seals=seals.__version__,
            gymnasium=gymnasium.__version__,
            torch=th.__version__,
            numpy=np.__version__,
            python=platform.python_version(),
        ),
        settings=dict(
            cliff_env=CLIFF,
            cliff_discount=CLIFF_DISCOUNT,
            cliff_extra_discount=CLIFF_EXTRA_DISCOUNT,
            cliff_n_demos=CLIFF_M,
            random_env=dict(RANDOM, seed=RANDOM_MDP_SEED, transitions="per (s,a): support "
                            "where uniform >= zero_prob (nonempty), Dirichlet(1) on it; "
                            "observation N(0,1); w N(0,1); reward = obs @ w; init Dirichlet(1)"),
            random_discount=RANDOM_DISCOUNT,
            random_n_demos=RANDOM_M,
            reward_net="BasicRewardNet(use_state=True, use_action=False, use_next_state=False, "
            "use_done=False, hid_sizes=[]).double(): one nn.Linear(F, 1) with bias",
            optimizer="torch.optim.Adam",
            lr=LR,
            linf_eps=LINF_EPS,
            grad_l2_eps=GRAD_L2_EPS,
            max_iter=MAX_ITER,
            torch_seed=TORCH_SEED,
            torch_num_threads=1,
            demo_rng_seed=DEMO_RNG_SEED,
            demo_env_seed=ENV_SEED,
            demo_n_envs=1,
            trainer_rng_seed=TRAINER_RNG_SEED,
            dtype="float64",
        ),
        problems=problems,
        conventions=[
            "mce_partition_fh: Q[H-1] = r (no continuation), V[t] = logsumexp_a Q[t], "
            "pi = exp(Q - V); with a state-only reward pi[H-1] is uniform.",
            "mce_occupancy_measures: D has H+1 rows (D[0] = initial_state_dist, D[H] is the "
            "state after the last action), Dcum = sum_{t=0}^{H} discount^t D[t]; so the final "
            "state's reward enters the MCE gradient although V/Q never count it.",
            "mce_occupancy_measures(pi=None) computes pi with discount 1.0 whatever `discount` "
            "is; MCEIRL._train_step relies on this, so for discount < 1 the trainer matches the "
            "discounted occupancy of the *undiscounted* soft-optimal policy "
            "(Dcum_trainer_convention); the policy it stores at the end uses `discount`.",
            "MCEIRL.demo_state_om from trajectories: sum_t discount^t 1[obs_t = s] over all "
            "H+1 observations of each trajectory, divided by the number of trajectories "
            "(total mass sum_{t=0}^{H} discount^t).",
            "MCEIRL.train returns the occupancy at the reward of its last step, computed "
            "*before* that step's optimizer update; the reward net's final parameters are one "
            "Adam step further (learned/reward vs learned/last_step_reward).",
        ],
        keys=keys,
    )
    (args.out / JSON_NAME).write_text(json.dumps(meta, indent=2) + "\n")
    size = npz.stat().st_size
    assert size < 500_000, size
    for name, p in problems.items():
        t = p["trainer"]
        print(f"{name}: {t['iterations']} iterations, stop={t['stop_reason']}, "
              f"linf gap {t['final_linf_gap']:.3g}, grad {t['final_grad_l2']:.3g}")
    print(f"wrote {npz} ({size} bytes) and {args.out / JSON_NAME}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
