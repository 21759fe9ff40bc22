"""Scores of a cost model on demonstrated paths (SPEC §14 "Metrics"; docs/own-data.md).

* **NLL per move** — ``-log P(path) / T`` under the model's goal-conditioned soft policy, the total
  over all paths divided by all their moves (every move counts once).
* **Modified Hausdorff distance** (Dubuisson & Jain 1994), in cells, between each demonstrated path
  and (a) the model's most likely path from its start to its goal (``argmax_a pi(a|s)``, at most
  ``4 (H + W)`` moves) and (b) ``samples`` paths sampled from the policy (their mean); averaged over
  the paths. ``reached`` is the fraction of most likely paths that reach the goal.

Each score is reported for the learned cost and for the best constant cost side by side
(:func:`evaluate_dataset`), the yardstick a learned cost map must beat.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .data import Dataset
from .paths import follow_policy, modified_hausdorff, sample_from_policy
from ..planning.goal.grid_policy import goal_policy
from .batches import prepare_maps
from .config import NavigationConfig
from .likelihood import ConstantCost, negative_log_likelihood

__all__ = ["path_scores", "evaluate_dataset"]


def path_scores(cost_model: Any, dataset: Dataset, config: NavigationConfig, *, samples: int = 16,
                seed: int = 0) -> dict[str, Any]:
    """NLL per move and the modified Hausdorff distances of ``cost_model`` on ``dataset``'s paths.

    Args:
        cost_model: callable taking features ``[H, W, C]`` to costs ``[H, W]`` (a cost network or
            :class:`~deepirl.navigation.likelihood.ConstantCost`); the reward is ``-cost``.
        dataset: the maps and the paths scored.
        config: the solve settings (``connectivity``, ``discount``, ``tol``, ``max_iter``, ``bucket``, ...).
        samples: paths sampled from the policy per demonstrated path.
        seed: the seed of the ``jax.random`` key of the samples.

    Returns:
        A dict: ``nll_per_move`` (float), ``moves`` and ``paths`` (ints), ``hausdorff_most_likely`` and
        ``hausdorff_sampled`` (cells, averaged over the paths), ``most_likely_reached_goal`` (fraction)
        and ``converged`` (bool: every likelihood solve met its tolerance).
    """
    nll, moves, converged = negative_log_likelihood(cost_model, prepare_maps(dataset, config.bucket), config)
    settings = {"connectivity": config.connectivity, "discount": config.discount, "tol": config.tol,
                "max_iter": config.max_iter}
    key = jax.random.key(seed)
    likely, sampled, reached = [], [], 0
    for name, features in dataset.maps.items():
        paths = dataset.paths_on(name)
        if not paths:
            continue
        reward = -jnp.asarray(cost_model(jnp.asarray(features)))
        valid = jnp.ones(reward.shape, bool)
        for path in paths:
            log_pi, _ = goal_policy(reward, valid, path.goal, **settings)  # one solve for both walks
            walk = {"connectivity": config.connectivity}
            cells, arrived = follow_policy(log_pi, path.start, path.goal, **walk)
            likely.append(modified_hausdorff(path.cells, cells))
            reached += bool(arrived)
            key, draw = jax.random.split(key)
            drawn = sample_from_policy(draw, log_pi, path.start, path.goal, samples, **walk)
            sampled.append(float(np.mean([modified_hausdorff(path.cells, other) for other in drawn])))
    return {
        "nll_per_move": nll,
        "moves": moves,
        "paths": len(likely),
        "hausdorff_most_likely": float(np.mean(likely)),
        "hausdorff_sampled": float(np.mean(sampled)),
        "most_likely_reached_goal": reached / max(len(likely), 1),
        "converged": converged,
    }


def evaluate_dataset(network: Any, constant_cost: float, dataset: Dataset, config: NavigationConfig, *,
                     samples: int = 16, seed: int = 0) -> dict[str, Any]:
    """:func:`path_scores` of the learned ``network`` and of the constant ``constant_cost``, side by side.

    Args:
        network: the learned cost network (its ``dtype`` is the constant's).
        constant_cost: the constant cost per cell compared with (e.g. ``NavigationResult.constant_cost``).
        dataset, config, samples, seed: as for :func:`path_scores`.

    Returns:
        ``{"learned": scores, "constant": {"cost": constant_cost, **scores}, "samples": samples}``,
        each ``scores`` a :func:`path_scores` dict.
    """
    constant = ConstantCost(jnp.asarray(constant_cost, network.dtype))
    return {
        "learned": path_scores(network, dataset, config, samples=samples, seed=seed),
        "constant": {"cost": float(constant_cost), **path_scores(constant, dataset, config, samples=samples, seed=seed)},
        "samples": samples,
    }
