# Quick start: `make demo` (runs the paper's reproduction), `make test` (runs the tests).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test test-all test-slow bench fuzz docs clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@ $(VENV)/.installed

# the demo compiles only the kernels the reproduction calls (the simulator in a second
# process while the baselines are tuned), and says so on one line when the cache is
# empty (measured on a fresh copy: 24-26 s cold against 80-100 s for the warm-up of
# every kernel, which the tests need and run below)
demo: $(VENV)/.installed
	$(BIN)/cmmsd reproduce --out results/

# `make test`: everything but the tests marked slow (budget: 10 min on an idle 2-core
# machine, install included); `make test-all`: all of them; CI runs both halves
test: $(VENV)/.installed-test
	$(BIN)/python -m cmmsd.sim.warmup
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: $(VENV)/.installed-test
	$(BIN)/python -m cmmsd.sim.warmup
	$(BIN)/python -m pytest -q -m slow

test-all: $(VENV)/.installed-test
	$(BIN)/python -m cmmsd.sim.warmup
	$(BIN)/python -m pytest -q

$(VENV)/.installed-bench: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test,peers]'
	touch $@ $(VENV)/.installed-test $(VENV)/.installed

bench: $(VENV)/.installed-bench
	$(BIN)/python bench/run.py
	$(BIN)/python bench/sweep.py
	$(BIN)/python bench/guard.py
	$(BIN)/python bench/cli_startup.py
	$(BIN)/python bench/cold_start.py
	$(BIN)/python bench/export_step.py
	$(BIN)/python bench/learning_point.py
	$(BIN)/python bench/anchor.py
	$(BIN)/python bench/lockstep_fused.py
	$(BIN)/python bench/jax_peer.py
	$(BIN)/python bench/batch_overhead.py
	$(BIN)/python bench/long_chains.py
	$(BIN)/python bench/calibration_objectives.py

$(VENV)/.installed-docs: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[docs]'
	touch $@ $(VENV)/.installed

# the API reference, generated from the docstrings into build/docs/ (open index.html);
# every warning is an error, and CI runs it
docs: $(VENV)/.installed-docs
	rm -rf docs/api/generated build/docs
	$(BIN)/python -m sphinx -W --keep-going -q -b html docs/api build/docs
	@echo "wrote build/docs/index.html"

fuzz: $(VENV)/.installed-test
	$(BIN)/python bench/fuzz.py

clean:
	rm -rf $(VENV) results build docs/api/generated src/*.egg-info
