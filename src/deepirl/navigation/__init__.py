"""Own maps and demonstrated paths: the goal-conditioned navigation model (SPEC §14, docs/own-data.md).

It plans with the goal-conditioned planner on grid maps (:mod:`deepirl.planning.goal`: the moves,
the soft values, the policy, expected visitation). The modules, from the bottom:
:mod:`.path_likelihood` (the paths' likelihood of one goal and its gradient), :mod:`.paths` (count
maps; most likely and sampled paths; the modified Hausdorff distance), :mod:`.maps` (map files),
:mod:`.data` (the Dataset and its checks; building one from Python) and :mod:`.datadir` (the DATA/
directory: maps/, paths.csv, channels.txt), :mod:`.network` (cost networks c >= 0), :mod:`.batches`
(buckets and batches), :mod:`.fit` (the fit), :mod:`.fit_checkpoints`, :mod:`.scores`,
:mod:`.cost_figures`, :mod:`.town` and :mod:`.example` (the synthetic towns that ship).

The names a user needs are here::

    import deepirl
    from deepirl import navigation
    data = navigation.load_dataset("DATA")                  # or navigation.dataset_from_arrays(maps, paths)
    train, val = data.split(0.2, seed=0)                    # whole maps held out
    result = navigation.fit_navigation(train, val, navigation.NavigationConfig())
    cost = result.network(data.maps["street"])              # [H, W], >= 0; the reward is -cost
    deepirl.save_model(result.network, "RUN/model")         # a saved model like the reward models'; deepirl.load_model
"""

from .data import Dataset, dataset_from_arrays
from .demo_paths import DemoPath
from .datadir import load_dataset, write_dataset
from .maps import load_map
from .scores import evaluate_dataset, path_scores
from .example import town_dataset
from .paths import modified_hausdorff, most_likely_path, sample_paths
from .config import NavigationConfig
from .fit import NavigationResult, fit_navigation

__all__ = [
    "Dataset", "DemoPath", "dataset_from_arrays", "load_dataset", "load_map", "write_dataset",
    "NavigationConfig", "NavigationResult", "fit_navigation", "evaluate_dataset", "path_scores",
    "most_likely_path",
    "sample_paths", "modified_hausdorff", "town_dataset",
]
