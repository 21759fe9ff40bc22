"""deepirl: Maximum Entropy Deep Inverse Reinforcement Learning in JAX.

Public names are re-exported here; everything else is internal. Conventions (axes, state indexing,
action order, reward and discount) are fixed in docs/conventions.md.
"""

from .baselines import GPIRLConfig as GPIRLConfig
from .baselines import GPIRLResult as GPIRLResult
from .baselines import LinearMaxEntConfig as LinearMaxEntConfig
from .baselines import LinearMaxEntResult as LinearMaxEntResult
from .baselines import NPBFIRLConfig as NPBFIRLConfig
from .baselines import NPBFIRLResult as NPBFIRLResult
from .baselines import fit_gpirl as fit_gpirl
from .baselines import fit_linear_maxent as fit_linear_maxent
from .baselines import fit_npbfirl as fit_npbfirl
from .benchmarks import Binaryworld as Binaryworld
from .benchmarks import BinaryworldConfig as BinaryworldConfig
from .benchmarks import Objectworld as Objectworld
from .benchmarks import ObjectworldConfig as ObjectworldConfig
from .benchmarks import make as make
from .demos import Demonstrations as Demonstrations
from .errors import DeepIRLError as DeepIRLError
from .errors import DeepIRLWarning as DeepIRLWarning
from .errors import DivergedError as DivergedError
from .errors import InputError as InputError
from .maxent import MaxEntGradient as MaxEntGradient
from .maxent import MaxEntStatistics as MaxEntStatistics
from .maxent import maxent_gradient as maxent_gradient
from .maxent import maxent_log_likelihood as maxent_log_likelihood
from .maxent import maxent_statistics as maxent_statistics
from .metrics import expected_value_difference as expected_value_difference
from .metrics import score_reward as score_reward
from .mdp import GRID_ACTIONS as GRID_ACTIONS
from .mdp import MDP as MDP
from .mdp import GridMDP as GridMDP
from .mdp import TabularMDP as TabularMDP
from .mdp import grid_mdp as grid_mdp
from .planning import HardSolution as HardSolution
from .errors import NotConvergedWarning as NotConvergedWarning
from .planning import SoftSolution as SoftSolution
from .planning import Visitation as Visitation
from .planning import goal_policy_propagation as goal_policy_propagation
from .planning import goal_soft_value_iteration as goal_soft_value_iteration
from .planning import policy_evaluation as policy_evaluation
from .planning import policy_iteration as policy_iteration
from .planning import soft_value_iteration as soft_value_iteration
from .planning import state_visitation as state_visitation
from .planning import value_iteration as value_iteration
from .rewards import ConvReward as ConvReward
from .rewards import FeatureScaler as FeatureScaler
from .rewards import LinearReward as LinearReward
from .rewards import MLPReward as MLPReward
from .rewards import StandardisedReward as StandardisedReward
from .rewards import weight_decay_penalty as weight_decay_penalty
from .saved import load_model as load_model
from .saved import predict as predict
from .saved import save_model as save_model
from .sampling import expert_policy as expert_policy
from .train import FitResult as FitResult
from .train import ModelConfig as ModelConfig
from .train import OptimiserConfig as OptimiserConfig
from .train import Problem as Problem
from .train import TrainConfig as TrainConfig
from .train import fit as fit
from .train import fit_many as fit_many
from .sampling import sample_demonstrations as sample_demonstrations

__version__ = "0.1.0"
