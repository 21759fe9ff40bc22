# The two set-up commands of the README: `make run` and `make test`. Each creates .venv when needed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# Two cores: give XLA and BLAS exactly what the machine has, explicitly.
export OMP_NUM_THREADS ?= 2
export OPENBLAS_NUM_THREADS ?= 2
export MKL_NUM_THREADS ?= 2

.PHONY: run test test-fast bench bench-navigation demo install install-test clean

# --no-compile: pip would byte-compile every installed module (jax, scipy, ray, ...: a third of the
# install's time, 54 -> 37 s here); Python compiles the few a run imports on first use instead.
PIP_INSTALL := $(PY) -m pip install --quiet --no-compile

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP_INSTALL) --upgrade pip
	$(PIP_INSTALL) -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP_INSTALL) -e '.[test]'
	touch $@

install: $(VENV)/.installed
install-test: $(VENV)/.installed-test

# The main job: DeepIRL on 32x32 Objectworld, continuous features, N = 64, seed 0. With --overwrite
# it always trains afresh, whatever an earlier run or version left in runs/default.
run: install
	$(VENV)/bin/deepirl train --env objectworld --features continuous --algo deepirl --demos 64 --seed 0 --out runs/default --overwrite

# Two test processes, one per core (pytest-xdist), whole modules to each so compiled programs are reused.
test: install-test
	$(PY) -m pytest -q -n 2 --dist loadfile

# While iterating: everything but the tests marked slow.
test-fast: install-test
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not slow"

bench: install
	$(PY) bench/bench_planning.py

# Own maps and paths: one training epoch, 1000 paths on 250 maps of 64x64, beside a per-path loop (docs/performance.md; measured there pinned to one core with taskset).
bench-navigation: install
	$(PY) bench/navigation_speed.py --headline-only

# Planning on a 32x32 grid with solver timings: the foundation at a glance.
demo: install
	$(PY) bench/demo_planners.py

clean:
	rm -rf $(VENV) build src/*.egg-info
