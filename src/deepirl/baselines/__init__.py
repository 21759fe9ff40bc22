"""Baselines the paper compares DeepIRL with, scored by the same metrics (SPEC §6–8).

* :func:`fit_gpirl` — GPIRL (Levine et al. 2011) as in the IRL toolkit: a sparse GP reward with
  the ARD (or, for continuous features, warped) kernel, L-BFGS with restarts (SPEC §7).
* :func:`fit_npbfirl` — NPB-FIRL (Choi & Kim 2013) as in Choi's code: conjunctions of binary features
  under an Indian buffet process prior, sampled by MCMC with a BIRL likelihood (SPEC §8).
* :func:`fit_linear_maxent` — linear MaxEnt IRL (Ziebart 2008) as in the IRL toolkit, L-BFGS on
  ``r = F w`` with an optional Laplace prior ("MaxEnt" / "MaxEnt/Lp", SPEC §6).

Shared by them: :mod:`.lbfgs`, the L-BFGS loop of linear MaxEnt and GPIRL, and :mod:`.features`, the
check of a world's features.
"""

from .linear_maxent import LinearMaxEntConfig as LinearMaxEntConfig
from .linear_maxent import LinearMaxEntObjective as LinearMaxEntObjective
from .linear_maxent import LinearMaxEntResult as LinearMaxEntResult
from .linear_maxent import fit_linear_maxent as fit_linear_maxent
from .linear_maxent import linear_maxent_objective as linear_maxent_objective
from .gpirl import GPIRLConfig as GPIRLConfig
from .gpirl import GPIRLObjective as GPIRLObjective
from .gpirl import GPIRLParams as GPIRLParams
from .gpirl import GPIRLResult as GPIRLResult
from .gpirl import fit_gpirl as fit_gpirl
from .gpirl import gpirl_objective as gpirl_objective
from .npbfirl import NPBFIRLConfig as NPBFIRLConfig
from .npbfirl import NPBFIRLResult as NPBFIRLResult
from .npbfirl import fit_npbfirl as fit_npbfirl
