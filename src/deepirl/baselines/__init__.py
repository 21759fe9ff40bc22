"""Baselines the paper compares DeepIRL with, scored by the same metrics (SPEC §6–8).

* :func:`fit_linear_maxent` — linear MaxEnt IRL (Ziebart 2008) as in the IRL toolkit, L-BFGS on
  ``r = F w`` with an optional Laplace prior ("MaxEnt" / "MaxEnt/Lp", SPEC §6).
"""

from .linear_maxent import LinearMaxEntConfig as LinearMaxEntConfig
from .linear_maxent import LinearMaxEntObjective as LinearMaxEntObjective
from .linear_maxent import LinearMaxEntResult as LinearMaxEntResult
from .linear_maxent import fit_linear_maxent as fit_linear_maxent
from .linear_maxent import linear_maxent_objective as linear_maxent_objective
