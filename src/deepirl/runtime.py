"""How many threads XLA's CPU runtime computes with — chosen once, before JAX starts its CPU backend.

The problems of this field are small for a CPU: a 32×32 world's training step is a chain of a few
hundred kernels on 1,024-element arrays. With one worker thread per core (JAX's default) those
kernels are handed between threads on different cores at every step, and the hand-offs cost more
than the work. Measured on the project's 2-core CPU (a DeepIRL step, hidden (64, 64), continuous
Objectworld features; docs/performance.md), one thread against the default:

====== ============== ==============
side   one thread ms  default ms
====== ============== ==============
32     1.40           2.29
64     5.8            10.5
128    22             38
256    102            112
512    645            470
1024   2093           1815
====== ============== ==============

so up to 256×256 one thread is faster, and from 512×512 on the second core pays
(:data:`SINGLE_THREAD_MAX_STATES`). That holds for work that is one long compiled loop. Work that
calls small jitted functions many times from Python — finite differences, scoring on several
worlds, short fits made of several jitted runs (GPIRL's starts and restarts) — is 2–3× *slower* with
one thread (each call is handed from the Python thread to the pool's thread on the other core). So
``deepirl train --algo deepirl`` applies the rule by itself (``--cpu-threads auto``), every other
command keeps JAX's default, and library users who train DeepIRL models on small maps call
:func:`set_cpu_threads` first thing.

JAX has no setting for its CPU thread pool: XLA sizes the pool from the process's CPU affinity
when JAX creates the backend (at the first computation or device query). :func:`set_cpu_threads`
narrows the affinity to ``threads`` cores for that moment and restores it at once, so the rest of
the process (NumPy, the Python threads) keeps every core. Linux only (``os.sched_setaffinity``).
"""

from __future__ import annotations

import os

from .errors import InputError

#: Largest problem (states) for which ``--cpu-threads auto`` uses one thread (measured, table above).
SINGLE_THREAD_MAX_STATES = 256 * 256


def can_set_threads() -> bool:
    """Whether this platform lets the process choose its CPU affinity (Linux)."""
    return hasattr(os, "sched_setaffinity") and hasattr(os, "sched_getaffinity")


def available_cores() -> int:
    """Cores this process may run on (its affinity), or ``os.cpu_count()`` where that is unknown."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def backend_started() -> bool:
    """Whether JAX has created its backends (after which the thread pool can no longer change)."""
    from jax._src import xla_bridge  # JAX has no public equivalent

    initialised = getattr(xla_bridge, "backends_are_initialized", None)
    if initialised is not None:
        return bool(initialised())
    return bool(getattr(xla_bridge, "_backends", {}))


def set_cpu_threads(threads: int) -> None:
    """Start JAX's CPU backend with a pool of ``threads`` worker threads.

    Must be called before anything computes with JAX (or asks for its devices): the pool is fixed
    when the backend starts. Raises ``RuntimeError`` if it has started already, ``ValueError`` if
    ``threads`` is not between 1 and :func:`available_cores`, and ``NotImplementedError`` where the
    platform cannot set a CPU affinity.
    """
    cores = available_cores()
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= cores:
        raise InputError(f"threads must be an integer from 1 to {cores} (this process's cores), got {threads!r}")
    if not can_set_threads():
        raise NotImplementedError("set_cpu_threads needs os.sched_setaffinity, which this platform lacks")
    if backend_started():
        raise RuntimeError(
            "JAX's backend is already running, so its CPU thread pool is fixed: call set_cpu_threads "
            "before the first JAX computation (or start a new process)"
        )
    import jax

    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, sorted(affinity)[:threads])
    try:
        jax.devices()  # creates the backends; the CPU pool takes its size from the affinity now
    finally:
        os.sched_setaffinity(0, affinity)


def automatic_threads(num_states: int | None) -> int | None:
    """The thread count ``--cpu-threads auto`` picks: 1 up to :data:`SINGLE_THREAD_MAX_STATES`
    states (or when the size is unknown), ``None`` (JAX's default, one per core) above."""
    if num_states is not None and num_states > SINGLE_THREAD_MAX_STATES:
        return None
    return 1
