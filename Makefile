# Each target that runs code first creates or reuses .venv and installs the package with the pinned
# constraints, so `make test` and `make demo` are each the whole set-up on a fresh machine.
VENV ?= .venv
PYTHON := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
PIP := $(PYTHON) -m pip install --quiet --constraint constraints.txt

.PHONY: install test test-slow demo bench lint format baseline clean

$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(PYTHON) || python3 -m venv $(VENV)
	# torch first and exactly as pinned: an unpinned torch pulls a CUDA build of several GB
	$(PIP) torch
	# the zoo and study extras too, so that the rl-zoo3 route and the Ray Tune study runner are tested;
	# users may leave them out
	$(PIP) --editable ".[dev,zoo,study]"
	touch $(STAMP)

install: $(STAMP)

test: install
	$(PYTHON) -m pytest -m "not slow" -q

test-slow: install
	$(PYTHON) -m pytest -m slow -q

demo: install
	$(PYTHON) -m sb3_convection.experiments.demo --output demo_output

bench: install
	$(PYTHON) benchmarks/solver_speed.py
	$(PYTHON) benchmarks/env_speed.py
	$(PYTHON) benchmarks/td3_update_speed.py

baseline: install
	$(PYTHON) -m sb3_convection.physics.baseline
	$(PYTHON) -m sb3_convection.physics.baseline --nx 48 --ny 32

lint: install
	$(PYTHON) -m ruff check sb3_convection tests benchmarks
	$(PYTHON) -m ruff format --check sb3_convection tests benchmarks

format: install
	$(PYTHON) -m ruff format sb3_convection tests benchmarks
	$(PYTHON) -m ruff check --fix sb3_convection tests benchmarks

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .ruff_cache
