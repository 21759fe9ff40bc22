"""``deepirl forecast``: where a walker from START to GOAL goes on a map, under a cost model.

``deepirl forecast --model RUN/model --map FILE --start R C --goal R C --out F.png`` draws the
forecast distribution (the expected visits of the goal-conditioned soft policy from the start, the
goal absorbing; Algorithm 3) and the most likely path over the model's cost map, the start and goal
marked (and the most likely path's end apart, when it stops short of the goal); ``--npy`` also writes
the distribution ``[H, W]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "forecast",
        help="draw where a walker from START to GOAL goes under a cost model of deepirl train --data",
        description=(
            "For your own maps: draw the forecast distribution (expected visits from START, GOAL absorbing) and the "
            "most likely path over the cost map a model of deepirl train --data predicts for a map file, START and "
            "GOAL marked. Own-data cost models only; benchmark models have no map to forecast on."
        ),
    )
    parser.add_argument("--model", required=True, type=Path, help="a cost model directory (RUN/model of train --data)")
    parser.add_argument("--map", required=True, type=Path, metavar="FILE", help="a map file (.npy, .npz, .png, .tif)")
    parser.add_argument("--start", required=True, type=int, nargs=2, metavar=("ROW", "COL"), help="start cell (row 0 is the top)")
    parser.add_argument("--goal", required=True, type=int, nargs=2, metavar=("ROW", "COL"), help="goal cell")
    parser.add_argument("--out", required=True, type=Path, help="the picture to write (e.g. F.png)")
    parser.add_argument("--npy", type=Path, default=None, help="also write the forecast distribution [H, W] here")
    parser.add_argument("--cell", type=int, default=None, metavar="PIXELS",
                        help="pool the map's pixels into cells of PIXELS x PIXELS, as deepirl train --cell (default: the map's "
                        "NAME.transform.json cell, else 1); --start and --goal are cells of that grid")
    parser.set_defaults(run=run)


def _check_cell(cell: list[int], shape: tuple[int, int], what: str) -> tuple[int, int]:
    row, col = cell
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):
        raise InputError(f"--{what} ({row}, {col}) is off the map of {shape[0]} x {shape[1]} cells")
    return row, col


def run(args: argparse.Namespace) -> int:
    import jax.numpy as jnp

    from ..figures import save_figure
    from ..navigation.maps import load_map
    from ..navigation.cost_figures import path_figure
    from ..navigation.paths import most_likely_path
    from ..planning.goal.grid_policy import expected_visitation
    from ..planning.goal.grid_values import check_solution
    from .files import save_array
    from .cost_model import base_arguments, load_navigation_model, model_cell

    network, metadata, config = load_navigation_model(args.model, "deepirl forecast needs a cost network of deepirl train --data")
    features = load_map(args.map, model_cell(args.cell, metadata))
    cost = np.asarray(network(features))
    start = _check_cell(args.start, cost.shape, "start")
    goal = _check_cell(args.goal, cost.shape, "goal")
    if start == goal:
        raise InputError(f"--start and --goal are the same cell {start}")
    settings = {"connectivity": config.connectivity, "discount": config.discount, "tol": config.tol, "max_iter": config.max_iter}
    reward, valid = -jnp.asarray(cost), jnp.ones(cost.shape, bool)
    visits, status = expected_visitation(reward, valid, start, goal, **settings)
    converged = check_solution(status.converged, status.diverged, "the forecast's solve")
    likely, reached = most_likely_path(reward, valid, start, goal, **settings)
    figure = path_figure(cost, likely=likely, forecast=np.asarray(visits), start=start, goal=goal,
                         **base_arguments(features, metadata.get("channels")), title=f"{args.map.name}: {start} -> {goal}")
    save_figure(figure, args.out)
    if args.npy is not None:
        save_array(args.npy, np.asarray(visits, np.float64))
    notes = [] if reached else ["the most likely path did not reach the goal within 4 (H + W) moves"]
    notes += [] if converged else ["a solve stopped at its sweep cap before converging"]
    note = f" — WARNING: {'; '.join(notes)}" if notes else ""
    print(f"forecast {start} -> {goal}: {float(np.sum(visits)):.1f} expected visits, most likely path "
          f"{len(likely) - 1} moves{note} -> {args.out}")
    return 0
