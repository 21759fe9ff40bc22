"""deepirl: Maximum Entropy Deep Inverse Reinforcement Learning in JAX.

The names a user needs are exported here (the README lists them); everything else lives in its
submodule — reward networks in :mod:`deepirl.rewards`, solver result types and the other planners in
:mod:`deepirl.planning`, the MDP classes in :mod:`deepirl.mdp` and :mod:`deepirl.grid`, the baselines' configs and results in
:mod:`deepirl.baselines`, the benchmark classes in :mod:`deepirl.paper.benchmarks`, the method registry in
:mod:`deepirl.methods`, own maps and paths in :mod:`deepirl.navigation` (docs/architecture.md). Conventions (axes, state indexing, action order,
reward, discount, stopping rules) are fixed in docs/conventions.md.
"""

from .baselines import fit_gpirl as fit_gpirl
from .baselines import fit_linear_maxent as fit_linear_maxent
from .baselines import fit_npbfirl as fit_npbfirl
from .paper.benchmarks import make as make
from .demos import Demonstrations as Demonstrations
from .errors import DeepIRLWarning as DeepIRLWarning
from .errors import DivergedError as DivergedError
from .errors import InputError as InputError
from .errors import NotConvergedWarning as NotConvergedWarning
from .errors import NotBetterThanConstantWarning as NotBetterThanConstantWarning
from .maxent import maxent_gradient as maxent_gradient
from .maxent import maxent_log_likelihood as maxent_log_likelihood
from .mdp import TabularMDP as TabularMDP
from .grid import grid_mdp as grid_mdp
from .metrics import expected_value_difference as expected_value_difference
from .planning import soft_value_iteration as soft_value_iteration
from .planning import state_visitation as state_visitation
from .planning import value_iteration as value_iteration
from .problem import Problem as Problem
from .sampling import sample_demonstrations as sample_demonstrations
from .saved import load_model as load_model
from .saved import predict as predict
from .saved import save_model as save_model
from .selection import select_configs as select_configs
from .train import ModelConfig as ModelConfig
from .train import OptimiserConfig as OptimiserConfig
from .train import TrainConfig as TrainConfig
from .train import fit as fit

# The own-data cost networks are saved models beside the reward models: registered here, above both,
# so that save_model and load_model know them while neither deepirl.saved nor deepirl.navigation
# imports the other (docs/architecture.md); by name, imported on the first save or load, so that
# importing deepirl does not import the own-data package.
from .saved import register_model_module as _register_model_module

_register_model_module("deepirl.navigation.network", "COST_NETWORK_CLASSES")

__all__ = [
    "make", "grid_mdp", "TabularMDP", "Demonstrations", "sample_demonstrations", "Problem",
    "soft_value_iteration", "value_iteration", "state_visitation", "maxent_log_likelihood", "maxent_gradient",
    "ModelConfig", "OptimiserConfig", "TrainConfig", "fit", "select_configs", "fit_linear_maxent", "fit_gpirl", "fit_npbfirl",
    "expected_value_difference", "save_model", "load_model", "predict",
    "InputError", "DivergedError", "DeepIRLWarning", "NotConvergedWarning", "NotBetterThanConstantWarning",
]

__version__ = "0.1.0"
