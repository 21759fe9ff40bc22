"""deepirl.interop: MDPs from Gymnasium toy-text tables and seals models; demonstrations from
imitation-like trajectories and from rollouts. Run on the real environments."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import deepirl  # noqa: E402
from deepirl.interop import (  # noqa: E402
    ImportedMDP,
    demonstrations_from_trajectories,
    final_states,
    mdp_from_gymnasium,
    mdp_from_seals,
    rollout_demonstrations,
)


def _raises(match: str):
    return pytest.raises(deepirl.InputError, match=re.escape(match))


def table_dense(env) -> np.ndarray:
    """The oracle: ``P[s, a, s']`` summed straight from the toy-text table, every row as given."""
    table = env.unwrapped.P
    num_states, num_actions = env.observation_space.n, env.action_space.n
    p = np.zeros((num_states, num_actions, num_states))
    for s in range(num_states):
        for a in range(num_actions):
            for prob, s2, _, _ in table[s][a]:
                p[s, a, s2] += prob
    return p


def check_dynamics(imported: ImportedMDP, source_dense: np.ndarray, start: np.ndarray, terminal: np.ndarray) -> None:
    """Non-terminal rows are the source's, terminal rows self-loops; start and terminal flags equal."""
    dense = imported.mdp.to_dense()
    np.testing.assert_array_equal(np.asarray(imported.mdp.terminal), terminal)
    np.testing.assert_allclose(dense[~terminal], source_dense[~terminal], atol=1e-6)
    for t in np.flatnonzero(terminal):
        np.testing.assert_allclose(dense[t, :, t], 1.0)
    np.testing.assert_allclose(np.asarray(imported.mdp.start), start, atol=1e-7)
    num_states = source_dense.shape[0]
    assert imported.features.shape[0] == num_states and imported.features.dtype == np.float64
    assert imported.transition_reward.shape == source_dense.shape


# --- Gymnasium toy text ---------------------------------------------------------------------------


def test_slippery_frozen_lake_terminates_in_holes_and_goal():
    env = gym.make("FrozenLake-v1", is_slippery=True)
    imported = mdp_from_gymnasium(env)
    letters = env.unwrapped.desc.ravel()
    terminal = np.isin(letters, [b"H", b"G"])
    check_dynamics(imported, table_dense(env), env.unwrapped.initial_state_distrib, terminal)
    assert imported.name == "FrozenLake-v1" and imported.horizon == 100
    np.testing.assert_array_equal(imported.features, np.eye(16))
    # Slipping at an edge lists one next state twice (corner 0, LEFT: stay, stay, down): summed.
    assert sum(prob for prob, s2, _, _ in env.unwrapped.P[0][0] if s2 == 0) == pytest.approx(2 / 3)
    np.testing.assert_allclose(imported.mdp.to_dense()[0, 0, 0], 2 / 3, atol=1e-6)
    # The goal pays on entering it: no state reward, but the transition reward is kept.
    assert imported.reward is None
    assert imported.transition_reward[14, 2, 15] == 1.0 and imported.transition_reward[14, 2, 10] == 0.0
    assert float(imported.mdp.discount) == pytest.approx(0.99)


def test_cliff_walking_goal_is_terminal_though_its_table_row_moves_on():
    env = gym.make("CliffWalking-v1")
    imported = mdp_from_gymnasium(env, discount=1.0, horizon=50)
    terminal = np.zeros(48, bool)
    terminal[47] = True
    check_dynamics(imported, table_dense(env), env.unwrapped.initial_state_distrib, terminal)
    assert env.unwrapped.P[47][0][0][1] == 35  # the table moves out of the goal
    assert imported.horizon == 50 and imported.name == "CliffWalking-v1"
    assert mdp_from_gymnasium(env).horizon is None  # CliffWalking-v1 registers no time limit
    # Falling off the cliff returns to the start (36) with -100 and does not terminate.
    assert imported.transition_reward[36, 1, 36] == -100.0 and imported.transition_reward[24, 1, 25] == -1.0
    assert imported.reward is None
    assert float(imported.mdp.discount) == 1.0


def test_taxi_terminal_states_are_the_deliveries():
    env = gym.make("Taxi-v4")
    imported = mdp_from_gymnasium(env)
    taxi = env.unwrapped
    delivered = np.array([p == d and taxi.locs[p] == (r, c) for r, c, p, d in map(taxi.decode, range(500))])
    assert delivered.sum() == 4
    check_dynamics(imported, table_dense(env), taxi.initial_state_distrib, delivered)
    assert imported.horizon == 200 and imported.reward is None
    # The table also moves the taxi among passenger-at-destination states no episode reaches, flagged
    # terminated=False; they stay ordinary (unreachable) states.
    assert not np.asarray(imported.mdp.terminal)[taxi.encode(2, 2, 0, 0)]
    assert imported.transition_reward[taxi.encode(0, 0, 4, 0), 5, taxi.encode(0, 0, 0, 0)] == 20.0


def test_a_fickle_passenger_is_not_in_the_table():
    with _raises("Taxi-v4: Taxi with fickle_passenger=True changes the destination inside step()"):
        mdp_from_gymnasium(gym.make("Taxi-v4", fickle_passenger=True))


def test_a_wrapped_table_reads_the_unwrapped_environment():
    env = gym.wrappers.TimeLimit(gym.make("FrozenLake-v1", is_slippery=False), max_episode_steps=7)
    imported = mdp_from_gymnasium(env, horizon=9)
    assert imported.horizon == 9
    assert imported.mdp.successors.shape[2] == 1  # deterministic


# A hand-made toy-text environment, to reach the cases the registered ones do not.


class TableEnv(gym.Env):
    def __init__(self, table, num_states, num_actions, start=None):
        self.P = table
        self.observation_space = gym.spaces.Discrete(num_states)
        self.action_space = gym.spaces.Discrete(num_actions)
        if start is not None:
            self.initial_state_distrib = np.asarray(start, float)


def test_a_reward_of_the_source_state_is_a_state_reward():
    # State 0 pays 2 whatever happens, state 1 pays -1; state 2 ends the episode (entered terminated).
    table = {
        0: {0: [(0.5, 1, 2.0, False), (0.5, 2, 2.0, True)], 1: [(1.0, 0, 2.0, False)]},
        1: {0: [(1.0, 2, -1.0, True)], 1: [(0.25, 0, -1.0, False), (0.75, 1, -1.0, False)]},
        2: {0: [(1.0, 0, 5.0, False)], 1: [(1.0, 2, 5.0, False)]},
    }
    imported = mdp_from_gymnasium(TableEnv(table, 3, 2, start=[1, 0, 0]), discount=1.0)
    np.testing.assert_array_equal(np.asarray(imported.mdp.terminal), [False, False, True])
    np.testing.assert_array_equal(imported.reward, [2.0, -1.0, 0.0])  # a terminal state's is never collected
    assert imported.name == "TableEnv" and imported.horizon is None
    np.testing.assert_allclose(imported.mdp.to_dense()[2], [[0, 0, 1], [0, 0, 1]])  # its row: self-loops
    assert not imported.transition_reward[2].any()


def test_a_state_entered_with_and_without_termination_is_an_error():
    table = {
        0: {0: [(1.0, 1, 0.0, True)], 1: [(1.0, 2, 0.0, False)]},
        1: {0: [(1.0, 1, 0.0, True)], 1: [(1.0, 1, 0.0, True)]},
        2: {0: [(1.0, 1, 0.0, False)], 1: [(1.0, 0, 0.0, False)]},
    }
    with _raises("state 1 is entered with terminated=True (from (s=0, a=0)) and with terminated=False (from (s=2, a=0))"):
        mdp_from_gymnasium(TableEnv(table, 3, 2, start=[1, 0, 0]))
    table[2][0] = [(1.0, 0, 0.0, True)]  # entering the start state must not end an episode
    with _raises("state 0 is entered with terminated=True (from (s=2, a=0)) and with terminated=False (as a start state)"):
        mdp_from_gymnasium(TableEnv(table, 3, 2, start=[1, 0, 0]))


def test_table_errors_name_the_state_action_pair():
    table = {0: {0: [(0.5, 0, 0.0, False), (0.25, 1, 0.0, True)]}, 1: {0: [(1.0, 1, 0.0, True)]}}
    with _raises("the transition probabilities of (s=0, a=0) in the table P sum to 0.75, not 1"):
        mdp_from_gymnasium(TableEnv(table, 2, 1, start=[1, 0]))
    with _raises("P[0][0] entry 1: next state 5 is not a state index in 0..1"):
        mdp_from_gymnasium(TableEnv({0: {0: [(0.5, 0, 0, False), (0.5, 5, 0, True)]}, 1: {0: []}}, 2, 1, start=[1, 0]))
    with _raises("the transition table P has no entry for (s=1, a=0)"):
        mdp_from_gymnasium(TableEnv({0: {0: [(1.0, 1, 0, True)]}, 1: {}}, 2, 1, start=[1, 0]))
    with _raises("found no start distribution (looked for initial_state_distrib and isd on env.unwrapped)"):
        mdp_from_gymnasium(TableEnv({0: {0: [(1.0, 1, 0, True)]}, 1: {0: [(1.0, 1, 0, True)]}}, 2, 1))
    with _raises("horizon must be a positive number of steps or None, got 0"):
        mdp_from_gymnasium(gym.make("FrozenLake-v1"), horizon=0)


def test_discount_one_without_terminal_states_is_refused():
    table = {0: {0: [(1.0, 1, 0.0, False)]}, 1: {0: [(1.0, 0, 0.0, False)]}}
    with _raises("TableEnv: a discount of 1 needs terminal states, and this MDP has none (no transition ends an episode)"):
        mdp_from_gymnasium(TableEnv(table, 2, 1, start=[1, 0]), discount=1.0)


def test_environments_without_a_table_are_refused():
    with pytest.raises(deepirl.InputError, match=r"CartPole-v1: the observation space is Box\(.*\) of type Box, not Discrete"):
        mdp_from_gymnasium(gym.make("CartPole-v1"))
    with _raises("of type Tuple, not Discrete"):
        mdp_from_gymnasium(gym.make("Blackjack-v1"))
    with _raises("TableEnv: the environment (TableEnv) has no transition table P"):
        mdp_from_gymnasium(TableEnv(None, 2, 1))


# --- seals ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def seals_envs():
    return pytest.importorskip("seals.base_envs")


def cliff_world(use_xy_obs: bool):
    cliff = pytest.importorskip("seals.diagnostics.cliff_world")
    return cliff.CliffWorldEnv(width=7, height=4, horizon=8, use_xy_obs=use_xy_obs)


@pytest.mark.parametrize("use_xy_obs", [False, True])
def test_seals_cliff_world(use_xy_obs):
    env = cliff_world(use_xy_obs)
    imported = mdp_from_seals(env, discount=0.9)
    check_dynamics(imported, env.transition_matrix, env.initial_state_dist, np.zeros(28, bool))
    np.testing.assert_array_equal(imported.features, env.observation_matrix)
    assert imported.features.shape == ((28, 2) if use_xy_obs else (28, 28))
    np.testing.assert_array_equal(imported.reward, env.reward_matrix)  # 1-D: collected on leaving s
    np.testing.assert_array_equal(imported.transition_reward, np.broadcast_to(env.reward_matrix[:, None, None], (28, 4, 28)))
    assert imported.horizon == 8 and imported.name == "CliffWorldEnv"


def test_seals_random_pomdp_and_mdp(seals_envs):
    rng = np.random.default_rng(0)
    num_states, num_actions = 6, 3
    transitions = rng.random((num_states, num_actions, num_states)) ** 3
    transitions /= transitions.sum(axis=2, keepdims=True)
    reward = rng.normal(size=(num_states, num_actions, num_states))
    observations = rng.normal(size=(num_states, 4)).astype(np.float32)
    start = rng.dirichlet(np.ones(num_states))
    pomdp = seals_envs.TabularModelPOMDP(
        transition_matrix=transitions, observation_matrix=observations, reward_matrix=reward, horizon=5,
        initial_state_dist=start,
    )
    imported = mdp_from_seals(gym.Wrapper(pomdp), discount=0.5)  # a wrapper reaches the model
    check_dynamics(imported, transitions, start, np.zeros(num_states, bool))
    np.testing.assert_array_equal(imported.features, observations.astype(np.float64))
    assert imported.reward is None  # depends on (a, s')
    np.testing.assert_array_equal(imported.transition_reward, reward)
    assert imported.horizon == 5

    state_action = np.repeat(rng.normal(size=(num_states, 1)), num_actions, axis=1)  # [S, A], constant in a
    mdp = seals_envs.TabularModelMDP(transition_matrix=transitions, reward_matrix=state_action, horizon=None)
    imported = mdp_from_seals(mdp, discount=0.5)
    np.testing.assert_array_equal(imported.features, np.eye(num_states))
    np.testing.assert_allclose(imported.reward, state_action[:, 0])
    np.testing.assert_array_equal(np.asarray(imported.mdp.start), np.eye(num_states)[0])  # seals' default
    assert imported.horizon is None


def test_seals_from_the_registry():
    pytest.importorskip("seals")
    imported = mdp_from_seals(gym.make("seals/CliffWorld7x4-v0"), discount=0.99)
    assert imported.name == "seals/CliffWorld7x4-v0" and imported.mdp.num_states == 28


def test_seals_errors():
    env = cliff_world(False)
    with _raises("CliffWorldEnv: a discount of 1 needs terminal states, and this MDP has none (its episodes end after horizon=8 steps)"):
        mdp_from_seals(env, discount=1.0)  # an infinite-horizon MDP; the finite horizon takes its own discount
    with _raises("mdp_from_seals expects a seals TabularModelPOMDP or TabularModelMDP"):
        mdp_from_seals(object())
    with _raises("has no transition_matrix; for a toy-text environment with a transition table P use mdp_from_gymnasium"):
        mdp_from_seals(gym.make("FrozenLake-v1"))


# --- imitation-like trajectories ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Trajectory:  # the fields of imitation.data.types.Trajectory
    obs: np.ndarray
    acts: np.ndarray
    infos: object = None
    terminal: bool = True


def test_trajectories_give_pairs_without_the_final_observation():
    trajectories = [Trajectory(np.array([0, 4, 8, 9]), np.array([1, 1, 2])), Trajectory([3, 2], [0], terminal=False)]
    demos = demonstrations_from_trajectories(trajectories)
    np.testing.assert_array_equal(np.asarray(demos.states), [[0, 4, 8], [3, 0, 0]])
    np.testing.assert_array_equal(np.asarray(demos.actions), [[1, 1, 2], [0, 0, 0]])
    np.testing.assert_array_equal(np.asarray(demos.mask), [[True, True, True], [True, False, False]])
    np.testing.assert_array_equal(final_states(trajectories), [9, 2])
    assert final_states(trajectories).dtype == np.int64
    # Integer-valued floats are states too.
    demos = demonstrations_from_trajectories([Trajectory(np.array([1.0, 2.0]), np.array([3]))])
    assert int(demos.states[0, 0]) == 1


def test_vector_observations_map_back_to_states():
    env = cliff_world(True)
    imported = mdp_from_seals(env, discount=0.99)
    states = np.array([0, 7, 8, 15, 16])
    trajectory = Trajectory(env.observation_matrix[states], np.array([3, 3, 3, 3]))
    demos = demonstrations_from_trajectories([trajectory], observation_matrix=env.observation_matrix)
    np.testing.assert_array_equal(np.asarray(demos.states)[0], states[:-1])
    np.testing.assert_array_equal(final_states([trajectory], observation_matrix=imported.features), [16])


def test_trajectory_errors_name_the_trajectory_and_step():
    good = Trajectory(np.array([0, 1]), np.array([0]))
    with _raises("trajectory 1, step 2: observation 1.5 is not a state index (a non-negative integer)"):
        demonstrations_from_trajectories([good, Trajectory(np.array([0, 1, 1.5]), np.array([0, 0]))])
    with _raises("trajectory 0 has 2 observations and 2 actions: an imitation trajectory has one more observation than actions"):
        demonstrations_from_trajectories([Trajectory(np.array([0, 1]), np.array([0, 1]))])
    with _raises("trajectory 1 is empty: it has no action, so no (state, action) pair"):
        demonstrations_from_trajectories([good, Trajectory(np.array([3]), np.zeros(0, int))])
    with _raises("trajectory 0, step 0: action 0.5 is not an integer"):
        demonstrations_from_trajectories([Trajectory(np.array([0, 1]), np.array([0.5]))])
    with _raises("trajectory 0: expected an imitation Trajectory (with obs and acts), got tuple"):
        demonstrations_from_trajectories([([0, 1], [0])])
    with _raises("no trajectories given"):
        demonstrations_from_trajectories([])
    with _raises("trajectory 0: observations have shape (2, 2), not one state index per step; for vector observations pass observation_matrix="):
        demonstrations_from_trajectories([Trajectory(np.eye(2), np.array([0]))])


def test_observations_that_name_no_state_or_several_are_errors():
    matrix = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    ok = demonstrations_from_trajectories([Trajectory(matrix[[0, 3, 0]], np.array([1, 1]))], observation_matrix=matrix)
    np.testing.assert_array_equal(np.asarray(ok.states)[0], [0, 3])  # -0.0 == 0.0
    with _raises("trajectory 0, step 1: observation [1. 0.] is the observation of states [1, 2] (identical rows of observation_matrix)"):
        demonstrations_from_trajectories([Trajectory(matrix[[0, 1]], np.array([1]))], observation_matrix=matrix)
    with _raises("trajectory 0, step 1: observation [0.5 0. ] matches no row of observation_matrix"):
        demonstrations_from_trajectories([Trajectory(np.array([[0.0, 0], [0.5, 0]]), np.array([1]))], observation_matrix=matrix)
    with _raises("trajectory 0: observations have shape (2,) and dtype int64, expected [T + 1, 2] vectors"):
        demonstrations_from_trajectories([Trajectory(np.array([0, 1]), np.array([1]))], observation_matrix=matrix)


# --- rollouts -------------------------------------------------------------------------------------


def test_rollouts_round_trip_through_the_imported_mdp():
    env = gym.make("FrozenLake-v1", is_slippery=True)
    imported = mdp_from_gymnasium(env)
    demos = rollout_demonstrations(env, np.full((16, 4), 0.25), 30, seed=1)
    demos.validate(imported.mdp)  # possible moves only, and no action in a hole or the goal
    assert demos.num_trajectories == 30
    # Episodes end on entering a hole or the goal: the last pair's move leads into a terminal state.
    assert int(demos.mask.sum(axis=1).max()) <= 100


def test_rollouts_are_reproducible():
    env = gym.make("FrozenLake-v1", is_slippery=True)
    policy = np.random.default_rng(0).dirichlet(np.ones(4), size=16)
    first = rollout_demonstrations(env, policy, 12, seed=7)
    again = rollout_demonstrations(gym.make("FrozenLake-v1", is_slippery=True), policy, 12, seed=7)
    other = rollout_demonstrations(env, policy, 12, seed=8)
    for name in ("states", "actions", "mask"):
        np.testing.assert_array_equal(np.asarray(getattr(first, name)), np.asarray(getattr(again, name)))
    assert not np.array_equal(np.asarray(first.actions), np.asarray(other.actions))


def test_time_indexed_policies_and_max_steps():
    env = gym.make("CliffWalking-v1")
    imported = mdp_from_gymnasium(env)
    # Row t: go up at t = 0, then right: from the start (36), 24, 25, 26, ... never the cliff.
    policy = np.zeros((5, 48, 4))
    policy[0, :, 0] = 1.0
    policy[1:, :, 1] = 1.0
    demos = rollout_demonstrations(env, policy, 2, seed=0)  # cut after H = 5 steps
    np.testing.assert_array_equal(np.asarray(demos.states), [[36, 24, 25, 26, 27]] * 2)
    np.testing.assert_array_equal(np.asarray(demos.actions), [[0, 1, 1, 1, 1]] * 2)
    demos.validate(imported.mdp)
    assert rollout_demonstrations(env, policy, 1, seed=0, max_steps=3).states.shape == (1, 3)

    seen = []

    def policy_function(state, t, rng):
        seen.append((state, t))
        return int(rng.integers(4))

    demos = rollout_demonstrations(env, policy_function, 3, seed=2, max_steps=6)
    assert demos.states.shape == (3, 6) and seen[:2] == [(36, 0), (int(demos.states[0, 1]), 1)]
    demos.validate(imported.mdp)


def test_rollout_errors():
    env = gym.make("FrozenLake-v1")
    with _raises("policy has shape (16, 3), expected [S, A] = (16, 4) or [H, 16, 4] action probabilities"):
        rollout_demonstrations(env, np.full((16, 3), 1 / 3), 1, seed=0)
    bad = np.full((2, 16, 4), 0.25)
    bad[1, 5] = [0.5, 0.5, 0.5, -0.5]
    with _raises("policy(t=1, s=5) is [ 0.5  0.5  0.5 -0.5]: action probabilities must be finite, non-negative and sum to 1"):
        rollout_demonstrations(env, bad, 1, seed=0)
    with _raises("episode 0, step 0: the policy returned 4, not an action in 0..3"):
        rollout_demonstrations(env, lambda state, t, rng: 4, 1, seed=0)
    with _raises("episodes must be a positive integer, got 0"):
        rollout_demonstrations(env, np.full((16, 4), 0.25), 0, seed=0)
    with pytest.raises(deepirl.InputError, match=r"CartPole-v1: the observation space is Box\(.*\) of type Box"):
        rollout_demonstrations(gym.make("CartPole-v1"), lambda state, t, rng: 0, 1, seed=0)


def test_seals_rollouts_through_the_state_wrapper(seals_envs):
    env = cliff_world(True)
    imported = mdp_from_seals(env, discount=0.99)
    demos = rollout_demonstrations(seals_envs.ExposePOMDPStateWrapper(env), np.full((28, 4), 0.25), 5, seed=3)
    assert demos.states.shape == (5, 8)  # seals ends each episode at its horizon (flagged terminated)
    demos.validate(imported.mdp)


# --- optional dependencies ------------------------------------------------------------------------


def test_the_package_imports_without_gymnasium_and_says_how_to_install_it():
    code = (
        "import sys; sys.modules['gymnasium'] = None; sys.modules['seals'] = None\n"
        "import deepirl, deepirl.interop\n"
        "try:\n"
        "    deepirl.interop.mdp_from_gymnasium(None)\n"
        "except deepirl.InputError as error:\n"
        "    print(error)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "mdp_from_gymnasium needs Gymnasium: pip install 'deepirl[gym]'"


def test_rollouts_without_gymnasium(monkeypatch):
    monkeypatch.setitem(sys.modules, "gymnasium", None)
    with _raises("rollout_demonstrations needs Gymnasium: pip install 'deepirl[gym]'"):
        rollout_demonstrations(object(), np.ones((1, 1)), 1, seed=0)
