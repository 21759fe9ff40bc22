"""Plain dense NumPy references for every solver, written for clarity, not speed (float64)."""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp


def soft_value_iteration(p, reward, discount, terminal=None, sweeps=3000):
    """Fixed point of V = log Σ_a exp(r + γ P V), V = 0 at terminal states; returns V, Q, log π."""
    num_states, num_actions, _ = p.shape
    terminal = np.zeros(num_states, bool) if terminal is None else terminal
    v = np.zeros(num_states)
    for _ in range(sweeps):
        q = reward[:, None] + discount * np.einsum("sat,t->sa", p, v)
        v, previous = np.where(terminal, 0.0, logsumexp(q, axis=1)), v
        if np.max(np.abs(v - previous)) < 1e-14:
            break
    q = reward[:, None] + discount * np.einsum("sat,t->sa", p, v)
    q[terminal] = -np.log(num_actions)
    v = logsumexp(q, axis=1)
    return v, q, q - v[:, None]


def value_iteration(p, reward, discount, terminal=None, sweeps=3000):
    num_states = p.shape[0]
    terminal = np.zeros(num_states, bool) if terminal is None else terminal
    v = np.zeros(num_states)
    for _ in range(sweeps):
        q = reward[:, None] + discount * np.einsum("sat,t->sa", p, v)
        v, previous = np.where(terminal, 0.0, q.max(axis=1)), v
        if np.max(np.abs(v - previous)) < 1e-14:
            break
    q = reward[:, None] + discount * np.einsum("sat,t->sa", p, v)
    return v, q


def policy_matrix(p, policy, terminal=None):
    """P_π[s, s'] = Σ_a π(a|s) P(s'|s,a), with rows of terminal states zeroed (absorbing, value 0)."""
    p_pi = np.einsum("sa,sat->st", policy, p)
    if terminal is not None:
        p_pi[terminal] = 0.0
    return p_pi


def policy_evaluation(p, reward, policy, discount, terminal=None):
    num_states = p.shape[0]
    p_pi = policy_matrix(p, policy, terminal)
    r = reward.copy()
    if terminal is not None:
        r[terminal] = 0.0
    return np.linalg.solve(np.eye(num_states) - discount * p_pi, r)


def policy_iteration(p, reward, discount, terminal):
    """Howard's policy iteration with dense exact solves: V*, Q* and the optimal actions."""
    num_states, num_actions, _ = p.shape
    actions = np.zeros(num_states, int)
    for _ in range(1000):
        policy = np.eye(num_actions)[actions]
        v = policy_evaluation(p, reward, policy, discount, terminal)
        q = reward[:, None] + discount * np.einsum("sat,t->sa", p, v)
        best = np.argmax(q, axis=1)
        better = (q[np.arange(num_states), best] > q[np.arange(num_states), actions] + 1e-13) & ~terminal
        if not better.any():
            return v, q
        actions = np.where(better, best, actions)
    raise AssertionError("the oracle's policy iteration did not stop")


def state_visitation(p, policy, init, discount, terminal=None):
    """Solves D = init + γ P_πᵀ D with D = 0 at terminal states."""
    num_states = p.shape[0]
    p_pi = policy_matrix(p, policy, terminal)
    keep = np.ones(num_states) if terminal is None else (~terminal).astype(float)
    # D = K (init + γ P_πᵀ D), K = diag(keep)
    a = np.eye(num_states) - discount * keep[:, None] * p_pi.T
    return np.linalg.solve(a, keep * init)


def log_likelihood(p, reward, discount, states, actions, terminal=None):
    _, _, log_pi = soft_value_iteration(p, reward, discount, terminal)
    return float(log_pi[states, actions].sum())


def grid_dense(height, width, determinism):
    """Dense P[s, a, s'] of the 5-action grid, built cell by cell from the definition."""
    moves = [(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1)]  # stay, down, right, up, left as (drow, dcol)
    num_states = height * width
    p = np.zeros((num_states, 5, num_states))
    for row in range(height):
        for col in range(width):
            s = row * width + col
            for a in range(5):
                for b, (dr, dc) in enumerate(moves):
                    r2, c2 = row + dr, col + dc
                    if not (0 <= r2 < height and 0 <= c2 < width):
                        r2, c2 = row, col
                    prob = determinism if a == b else (1 - determinism) / 4
                    p[s, a, r2 * width + c2] += prob
    return p
