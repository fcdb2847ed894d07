# Two commands do everything from a fresh clone:
#   make bench   set up .venv (the package installed as a user would) and run the default benchmark
#   make test    set up .venv the same way and run lint + the test suite against that install, then
#                the Ray/RLlib tests in a second venv, .venv-rllib (ray[rllib] pins an older
#                gymnasium than the newest the base install gets, so they cannot share one)
# Small dense algebra (2x2 Riccati solves, 4x4 expm) is slower with threaded BLAS on 2 cores,
# hence OPENBLAS_NUM_THREADS=1.
# `make dev` gives an editable install for working on the code.
# `make lint` checks style (ruff), the layer contract (import-linter) and types (mypy); the last two
# run on the package laid out as installed (build/layout, a `pip install --target` of the
# checkout), since the folders envs/, agents/, benchmarks/ become hri_games.* only there.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
ABS_BIN := $(abspath $(BIN))
LAYOUT := build/layout
# torch==2.13.0 (CPU build) is pinned here: a looser pin pulls a multi-gigabyte CUDA build.
PIP_INSTALL := $(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt
RLLIB_VENV ?= .venv-rllib
RLLIB_BIN := $(RLLIB_VENV)/bin
RLLIB_PIP := $(RLLIB_BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt
# NUMBA_BOUNDSCHECK=1: the tests run the compiled loops with index checks (an out-of-bounds
# access raises IndexError instead of reading memory); the arithmetic is the same. Their
# compiled code is cached in a folder of its own: numba's cache key does not include the
# bounds-check flag, so a shared cache would give `make perf` and `make bench` the checked
# builds afterwards (1.2-1.3x slower, measured) and the tests any unchecked ones from before.
TEST_ENV := HRI_GAMES_TEST_INSTALLED=1 MPLBACKEND=Agg OPENBLAS_NUM_THREADS=1 NUMBA_BOUNDSCHECK=1 \
	NUMBA_CACHE_DIR=$(CURDIR)/build/numba-boundscheck

.PHONY: bench test install install-rllib dev lint perf clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade pip setuptools wheel

# The dependencies are installed once and redone only when pyproject.toml or constraints.txt
# change (the stamp); the package itself is reinstalled every time (seconds). build/lib is
# removed first: setuptools reuses it, so a module deleted from the tree would otherwise come
# back in the install.
$(VENV)/.deps-stamp: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP_INSTALL) ".[dev,clients,peers]"
	touch $@

install: $(VENV)/.deps-stamp
	rm -rf build/lib
	$(PIP_INSTALL) --no-deps --force-reinstall --no-build-isolation .

# The second venv's dependencies (about 3.5 minutes fresh) are redone only when pyproject.toml or
# constraints.txt change (the stamp); the package itself is reinstalled every time (seconds).
$(RLLIB_VENV)/.deps-stamp: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade pip setuptools wheel
	$(RLLIB_PIP) ".[dev,clients,rllib,ray]"
	touch $@

install-rllib: $(RLLIB_VENV)/.deps-stamp
	$(RLLIB_PIP) --no-deps --force-reinstall --no-build-isolation .

dev: $(BIN)/python
	$(PIP_INSTALL) -e ".[dev,clients,peers]"

# The dev tools (ruff, import-linter, mypy), installed once if `make install`/`make dev` has not.
$(BIN)/lint-imports: | $(BIN)/python
	$(PIP_INSTALL) ".[dev]"

bench: install
	OPENBLAS_NUM_THREADS=1 MPLBACKEND=Agg $(BIN)/hri-games bench

lint: $(BIN)/lint-imports
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	rm -rf $(LAYOUT) build/lib
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps \
		--no-build-isolation --target $(LAYOUT) .
	cd $(LAYOUT) && $(ABS_BIN)/lint-imports $(CURDIR)/pyproject.toml
	cd $(LAYOUT) && $(ABS_BIN)/mypy --config-file $(CURDIR)/pyproject.toml \
		--cache-dir $(CURDIR)/build/mypy_cache -p hri_games

test: install lint install-rllib
	$(TEST_ENV) $(BIN)/pytest -n 2 --dist loadfile -m "not (rllib or ray)"
	$(TEST_ENV) $(RLLIB_BIN)/pytest -m "rllib or ray"

perf: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/hri-games perf

clean:
	rm -rf build dist *.egg-info results
