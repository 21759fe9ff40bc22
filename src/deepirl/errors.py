"""The exceptions and warnings deepirl raises for problems a user can cause.

* :class:`InputError` — bad input (a shape, a value, a file, a setting): the message names what is
  wrong and where (which state, which step, which file and line). It is a ``ValueError``, so code
  that catches ``ValueError`` keeps working. The command line prints it as one line, without a
  traceback; any other exception is a bug in deepirl and shows its traceback.
* :class:`DivergedError` — training stopped because the solves ran away (values without bound,
  NaN); the message names the iteration and the likely cause. Also one line on the command line.
* :class:`DeepIRLWarning` — the category of every warning deepirl issues; filter it, or turn it into
  an error, with ``warnings.simplefilter("error", deepirl.DeepIRLWarning)``.
  :class:`NotConvergedWarning` — a solve stopped at its sweep cap before meeting its tolerance.
  :class:`NotBetterThanConstantWarning` — a learned cost map is not better than the best constant
  cost on the paths it is judged on: the user would do better without it.
"""

from __future__ import annotations

__all__ = ["DeepIRLError", "InputError", "DivergedError", "DeepIRLWarning", "NotConvergedWarning",
           "NotBetterThanConstantWarning"]


class DeepIRLError(Exception):
    """Base of the errors a user can cause; the command line reports them in one line."""


class InputError(DeepIRLError, ValueError):
    """Bad input: the message names what is wrong and where."""


class DivergedError(DeepIRLError, RuntimeError):
    """A fit stopped because its solves diverged; the message names the iteration and the likely cause."""


class DeepIRLWarning(UserWarning):
    """The category of every deepirl warning."""


class NotConvergedWarning(DeepIRLWarning, RuntimeWarning):
    """A fixed-point iteration or a fit's solves stopped at ``max_iter`` before reaching the tolerance."""


class NotBetterThanConstantWarning(DeepIRLWarning):
    """A learned cost map's NLL is not below the best constant cost's on the paths it is judged on."""
