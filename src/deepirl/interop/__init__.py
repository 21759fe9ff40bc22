"""MDPs and demonstrations from other libraries: Gymnasium, seals and imitation (docs/interop.md).

* :func:`mdp_from_gymnasium` — a toy-text environment's transition table (FrozenLake, CliffWalking,
  Taxi) as an :class:`ImportedMDP`;
* :func:`mdp_from_seals` — a seals ``TabularModelPOMDP`` / ``TabularModelMDP``;
* :func:`demonstrations_from_trajectories`, :func:`final_states` — imitation's trajectories;
* :func:`rollout_demonstrations` — demonstrations sampled from a policy in a Gymnasium environment.

Importing this package needs neither Gymnasium nor seals (``pip install 'deepirl[gym]'``); the
functions that use Gymnasium import it when called, and imitation is never imported.
"""

from .imported import ImportedMDP as ImportedMDP
from .gymnasium import mdp_from_gymnasium as mdp_from_gymnasium
from .seals import mdp_from_seals as mdp_from_seals
from .imitation import demonstrations_from_trajectories as demonstrations_from_trajectories
from .imitation import final_states as final_states
from .imitation import rollout_demonstrations as rollout_demonstrations

__all__ = [
    "ImportedMDP",
    "mdp_from_gymnasium",
    "mdp_from_seals",
    "demonstrations_from_trajectories",
    "final_states",
    "rollout_demonstrations",
]
