# One-command install and run. `make reproduce` runs the main job, `make test` the tests.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# every optional group, so that the tests exercise the code that needs them
EXTRAS := dev,bench,server,gym,ray,sysid
# the tested version of every package (pyproject.toml keeps ranges); `make constraints` rewrites it
CONSTRAINTS := constraints.txt
# pytest workers: three on two cores. A worker waits for its subprocesses (a lockstep server, spawned
# pools, Ray) about a quarter of its time; a third worker fills those waits.
WORKERS ?= 3

.PHONY: install reproduce test lint format bench constraints clean

$(STAMP): pyproject.toml $(CONSTRAINTS)
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, at its tested version: an unconstrained torch pulls a multi-GB CUDA build.
	$(BIN)/pip install --quiet -c $(CONSTRAINTS) torch
	$(BIN)/pip install --quiet -c $(CONSTRAINTS) -e '.[$(EXTRAS)]'
	# compile the numba kernels once into numba's cache (about a minute), not in the first command or test run
	$(BIN)/python -m pamarm.precompile
	touch $(STAMP)

install: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/pamarm reproduce --out results/reproduce

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	# numba's cache up to date with the kernels' source (seconds when it is; make install filled it)
	$(BIN)/python -m pamarm.precompile
	# bytecode written while testing even where PYTHONDONTWRITEBYTECODE is set: else each of the suite's
	# processes compiles the project's modules again, and each worker rewrites every test file (6 s)
	PYTHONDONTWRITEBYTECODE= $(BIN)/pytest -n $(WORKERS) --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# The installed versions (less pamarm itself, local build tags such as +cpu dropped) as the
# tested set: run after installing or upgrading a package into .venv, and commit the file.
constraints:
	{ echo "# Tested versions: make and .ci/run install with pip -c $(CONSTRAINTS). Regenerate: make constraints"; \
	  $(BIN)/pip list --format=freeze --exclude-editable --exclude pamarm --exclude pip | sed -E 's/\+[A-Za-z0-9.]+$$//'; } > $(CONSTRAINTS)

clean:
	rm -rf $(VENV) results
