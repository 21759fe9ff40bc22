"""The CPU thread-pool choice: set before JAX starts, affinity restored, bad values refused.

Each check runs in a fresh interpreter: in this process JAX's backend has long been started.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from deepirl import runtime
from deepirl.cli import main

needs_affinity = pytest.mark.skipif(not runtime.can_set_threads(), reason="needs os.sched_setaffinity (Linux)")


def _run(code: str) -> dict:
    completed = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120, check=True
    )
    return json.loads(completed.stdout.strip().splitlines()[-1])


_THREADS_AFTER_START = """
    import json, os
    from deepirl import runtime
    before = sorted(os.sched_getaffinity(0))
    started_before = runtime.backend_started()
    {setup}
    import jax, jax.numpy as jnp
    (jnp.ones((256, 256)) @ jnp.ones((256, 256))).block_until_ready()
    print(json.dumps({{"before": before, "after": sorted(os.sched_getaffinity(0)),
                      "started_before": started_before, "started": runtime.backend_started(),
                      "threads": len(os.listdir("/proc/self/task"))}}))
"""


@needs_affinity
def test_set_cpu_threads_starts_the_backend_and_restores_the_affinity():
    one = _run(_THREADS_AFTER_START.format(setup="runtime.set_cpu_threads(1)"))
    assert not one["started_before"] and one["started"]
    assert one["after"] == one["before"]  # the rest of the process keeps every core
    if len(one["before"]) >= 2:
        default = _run(_THREADS_AFTER_START.format(setup="pass"))
        # The pool is sized from the affinity at start-up: one worker instead of one per core.
        assert one["threads"] < default["threads"]


@needs_affinity
def test_set_cpu_threads_after_the_backend_started_is_an_error():
    result = _run("""
        import json
        import jax
        from deepirl import runtime
        jax.numpy.zeros(3).block_until_ready()
        try:
            runtime.set_cpu_threads(1)
        except RuntimeError as error:
            print(json.dumps({"error": str(error)}))
    """)
    assert "already running" in result["error"]


@pytest.mark.parametrize("threads", [0, -1, 1.5, True, "2", os.cpu_count() + 64])
def test_set_cpu_threads_refuses_bad_counts(threads):
    with pytest.raises(ValueError, match="threads must be an integer"):
        runtime.set_cpu_threads(threads)


def test_automatic_threads_follows_the_measured_rule():
    assert runtime.automatic_threads(32 * 32) == 1
    assert runtime.automatic_threads(runtime.SINGLE_THREAD_MAX_STATES) == 1
    assert runtime.automatic_threads(runtime.SINGLE_THREAD_MAX_STATES + 1) is None
    assert runtime.automatic_threads(None) == 1


def test_cli_refuses_a_bad_thread_count(capsys):
    assert main(["world", "--env", "objectworld", "--seed", "0", "--out", "unused", "--cpu-threads", "0"]) == 2
    assert "--cpu-threads" in capsys.readouterr().err
    too_many = str(runtime.available_cores() + 1)
    assert main(["world", "--env", "objectworld", "--seed", "0", "--out", "unused", "--cpu-threads", too_many]) == 1
    assert "--cpu-threads" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, threads",
    [
        (["train", "--env", "objectworld", "--features", "continuous", "--demos", "8", "--seed", "0", "--out", "o"], 1),
        (["train", "--env", "objectworld", "--features", "continuous", "--demos", "8", "--seed", "0", "--out", "o",
          "--size", "256"], 1),
        (["train", "--env", "objectworld", "--features", "continuous", "--demos", "8", "--seed", "0", "--out", "o",
          "--size", "257"], None),
        (["train", "--env", "objectworld", "--features", "continuous", "--algo", "gpirl", "--demos", "8", "--seed", "0",
          "--out", "o"], None),
        (["world", "--env", "objectworld", "--seed", "0", "--out", "o"], None),
    ],
)
def test_cli_auto_uses_one_thread_for_deepirl_training_on_small_maps_only(argv, threads):
    from deepirl.cli import build_parser
    from deepirl.cli.arguments import _automatic_cpu_threads

    assert _automatic_cpu_threads(build_parser().parse_args(argv)) == threads
