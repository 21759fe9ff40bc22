"""Every IRL method behind one interface: configs for a setting, then a fit on one world.

The command line (``deepirl train``) and the experiment sweeps (``deepirl reproduce``) both go
through here, so a method is added in one place:

* :func:`default_configs` — the configs a method uses for a feature kind and a number of
  demonstrations (DeepIRL: :func:`deepirl.train.recommended_configs`; the baselines: their config
  classes with the pairings of the IRL toolkit), with the method's RNG seeded by ``seed``.
* :func:`fit_method` — fits those configs on ``(mdp, features, demos)`` and returns the learned
  reward model (anything :func:`deepirl.saved.predict` and :func:`deepirl.saved.save_model` accept)
  with a JSON-ready summary of how the fit ended.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

from .errors import InputError

__all__ = ["METHODS", "default_configs", "fit_method"]

#: The method names, in the order the paper's figures list them.
METHODS = ("deepirl", "maxent", "gpirl", "npbfirl")


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")


def default_configs(method: str, feature_kind: str, num_demos: int, *, seed: int = 0) -> dict[str, Any]:
    """The named configs of ``method`` for this setting, as ``{name: frozen dataclass}``.

    DeepIRL's three configs are called ``model``, ``optimiser`` and ``train``; each baseline has one,
    called by the method's name. Replace fields with :func:`dataclasses.replace` before fitting.
    """
    _check_method(method)
    if method == "deepirl":
        from .train import recommended_configs

        model, optimiser, train = recommended_configs(feature_kind, num_demos)
        return {"model": model, "optimiser": optimiser, "train": dataclasses.replace(train, seed=seed)}
    if method == "npbfirl":
        from .baselines import NPBFIRLConfig

        # Conjunctions of atomic binary features (SPEC §8.1): the toolkit runs FIRL on discrete features only.
        if feature_kind == "continuous":
            raise InputError(
                "npbfirl needs binary features (conjunctions of 0/1 features, SPEC 8.1); "
                "use --features discrete on objectworld or neighbourhood on binaryworld, not continuous"
            )
        return {"npbfirl": NPBFIRLConfig(seed=seed)}
    if method == "gpirl":
        from .baselines import GPIRLConfig

        # The toolkit pairs continuous features with the warped kernel, discrete with plain ARD (SPEC §2.3).
        return {"gpirl": GPIRLConfig(warp=feature_kind == "continuous", seed=seed)}
    from .baselines import LinearMaxEntConfig

    return {"maxent": LinearMaxEntConfig(seed=seed)}


def fit_method(
    method: str,
    mdp: Any,
    features: Any,
    demos: Any,
    configs: dict[str, Any],
    *,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
) -> tuple[Any, dict[str, Any]]:
    """Fit ``method`` with ``configs`` (from :func:`default_configs`); the model and a summary.

    ``checkpoint_dir`` applies to DeepIRL (:func:`deepirl.fit`), ``progress`` to DeepIRL and NPB-FIRL
    (whose MCMC reports each sweep); the other baselines' fits are single jitted L-BFGS runs.
    """
    _check_method(method)
    import jax

    if method == "deepirl":
        from .train import Problem, fit

        result = fit(
            Problem(mdp, features, demos), configs["model"], configs["optimiser"], configs["train"],
            checkpoint_dir=checkpoint_dir, progress=progress,
        )
        summary = {
            "objective": result.objective,
            "iterations": result.iterations,
            "stopped_early": result.stopped_early,
            "solver_converged": result.solver_converged,
            "unconverged_iterations": result.unconverged_iterations,
        }
        return result.model, summary
    from .baselines import fit_gpirl, fit_linear_maxent, fit_npbfirl

    config = configs[method]
    if method == "npbfirl" and progress is not None:
        config = dataclasses.replace(config, progress=progress)
    fit_baseline = {"maxent": fit_linear_maxent, "gpirl": fit_gpirl, "npbfirl": fit_npbfirl}[method]
    result = jax.block_until_ready(fit_baseline(mdp, features, demos, config))
    summary = {"objective": float(result.objective), "iterations": int(result.iterations), "converged": bool(result.converged)}
    return result, summary
