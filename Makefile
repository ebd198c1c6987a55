# Two entry points (see README): `make paper` runs the paper's evaluation, `make test` the tests.
# Both create .venv and install the pinned versions of requirements/constraints.txt first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= results/paper
PIP_INSTALL := $(BIN)/python -m pip install --quiet --disable-pip-version-check -c requirements/constraints.txt

.PHONY: install paper test test-fast lint format clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# torch goes in first, on its own, so that the CPU build pinned in the constraints is the one taken.
# Then the kernels of `nlink-eval paper` and of the envs are compiled into numba's cache
# (baselines/evaluation/precompile.py; the envs' through chain_env.warmup, which marks the cache
# warm), in this process (NLINKCHAIN_COMPILE=foreground: no background compiler), so that
# neither the first `make paper` nor the first env step of a test or a user runs interpreted
# or compiles. After a plain `pip install`: `python -m chain_env.warmup`.
$(VENV)/.installed: $(BIN)/python pyproject.toml requirements/constraints.txt
	$(PIP_INSTALL) "torch==2.13.0"
	$(PIP_INSTALL) -e ".[train,test,bench,scale,stats,zoo]"
	OPENBLAS_NUM_THREADS=1 NLINKCHAIN_COMPILE=foreground $(BIN)/python -m baselines.evaluation.precompile
	touch $@

install: $(VENV)/.installed

paper: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/nlink-eval paper --out $(OUT)

# Two pytest-xdist workers (this machine's 2 cores); a shared fixture's tests stay in one worker
# (tests/conftest.py). Plain `pytest` still runs the suite in one process.
test: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadgroup

# The developer's loop (under a minute): every test but the expensive kinds (markers in
# pyproject.toml); tests/house/test_fast_coverage.py checks that it still imports every module.
FAST := not (subprocess or training or ray or pool or slow)
test-fast: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "$(FAST)"

lint: install
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

format: install
	$(BIN)/ruff format . && $(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .hypothesis
