"""The baselines' L-BFGS driver: ``optax.lbfgs`` in one ``lax.while_loop`` with minFunc's stopping tests.

Linear MaxEnt (:mod:`.linear_maxent`) and GPIRL (:mod:`.gpirl`) minimise a smooth objective whose
value and gradient come from one soft value iteration and one visitation solve; :func:`minimise` is
their optimisation loop, traced inside each method's jitted fit, so a fit is one compiled function.

* **Stopping** follows minFunc (the IRL toolkit's optimiser): at most ``max_iterations`` iterations;
  stop when the gradient's L1 norm ``Σ|∇J|`` (over every leaf of the parameters) is at most
  ``tolerance``, or when a step moves no parameter by ``progress_tolerance`` (``max|Δ|``; a failed
  line search gives a zero step). minFunc's ``|ΔJ| < progTol`` test is left out (docs/linear_maxent.md:
  in float32 ``J`` rounds to the same number on a plateau while the parameters still move), and its
  ``MaxFunEvals`` is not counted. ``converged`` says the run stopped on the gradient or the step test,
  not on ``max_iterations``, at a finite ``J``.
* **Warm starts.** ``objective(params, init_v, init_d)`` returns the value, the gradient and the
  solver state at ``params`` (soft values ``v``, visitation ``visitation``); each iteration starts its
  solves from the previous iterate's, and the line search's trial points
  (``line_search_value(init_v, init_d)``, differentiated by optax with ``jax.grad``) from the current
  iterate's. The first evaluation starts cold (``None, None``).
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

import equinox as eqx
import jax
import jax.numpy as jnp
import optax

__all__ = ["LBFGSResult", "Objective", "gradient_l1", "max_change", "minimise"]


class Objective(Protocol):
    """What an objective evaluation returns: ``J``, ``∇J`` (a pytree like the parameters), warm starts."""

    value: jax.Array
    grad: Any
    v: jax.Array  # soft values [S]
    visitation: jax.Array  # D [S]


class LBFGSResult(eqx.Module):
    """How a run ended: the last iterate, its objective evaluation and the stopping tests' outcome."""

    params: Any
    iterations: jax.Array
    objective: Any  # the Objective at params
    gradient_norm: jax.Array  # Σ|∇J| at params
    converged: jax.Array


class _LoopState(eqx.Module):
    iteration: jax.Array
    params: Any
    optimiser: Any
    objective: Any
    progress: jax.Array  # False once a step's max|Δ| fell below progress_tolerance


def gradient_l1(grad: Any) -> jax.Array:
    """``Σ|g|`` over every leaf of the pytree ``grad``."""
    norms = [jnp.sum(jnp.abs(g)) for g in jax.tree_util.tree_leaves(grad)]
    return norms[0] if len(norms) == 1 else sum(norms)


def max_change(new: Any, old: Any) -> jax.Array:
    """``max|new − old|`` over every leaf of two pytrees of the same structure."""
    changes = jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda a, b: jnp.max(jnp.abs(a - b)), new, old))
    return changes[0] if len(changes) == 1 else jnp.max(jnp.stack(changes))


def minimise(
    objective: Callable[[Any, Any, Any], Objective],
    line_search_value: Callable[[Any, Any], Callable[[Any], jax.Array]],
    start: Any,
    *,
    max_iterations: jax.Array,
    tolerance: jax.Array,
    progress_tolerance: jax.Array,
    memory_size: int,
) -> LBFGSResult:
    """One L-BFGS run from ``start`` (fresh memory) until a stopping test (module docstring); traceable.

    ``objective(params, init_v, init_d)`` evaluates ``J`` and ``∇J``; ``line_search_value(init_v,
    init_d)`` is ``params ↦ J`` for optax's line search, warm-started there. ``memory_size`` (the
    corrections kept) must be static under ``jit``.
    """
    optimiser = optax.lbfgs(memory_size=memory_size)
    first = objective(start, None, None)

    def keep_going(state):
        return (state.iteration < max_iterations) & (gradient_l1(state.objective.grad) > tolerance) & state.progress

    def step(state):
        obj = state.objective
        updates, opt_state = optimiser.update(
            obj.grad, state.optimiser, state.params, value=obj.value, grad=obj.grad,
            value_fn=line_search_value(obj.v, obj.visitation),
        )
        params = optax.apply_updates(state.params, updates)
        new = objective(params, obj.v, obj.visitation)
        progress = max_change(params, state.params) >= progress_tolerance
        return _LoopState(state.iteration + 1, params, opt_state, new, progress)

    state = _LoopState(jnp.asarray(0, jnp.int32), start, optimiser.init(start), first, jnp.asarray(True))
    final = jax.lax.while_loop(keep_going, step, state)
    norm = gradient_l1(final.objective.grad)
    converged = ((norm <= tolerance) | ~final.progress) & jnp.isfinite(final.objective.value)
    return LBFGSResult(final.params, final.iteration, final.objective, norm, converged)
