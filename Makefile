# Two commands do everything from a fresh clone:
#   make bench   set up .venv (the package installed as a user would) and run the default benchmark
#   make test    set up .venv the same way and run lint + the test suite against that install
# Small dense algebra (2x2 Riccati solves, 4x4 expm) is slower with threaded BLAS on 2 cores,
# hence OPENBLAS_NUM_THREADS=1.
# `make dev` gives an editable install for working on the code.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# torch==2.13.0 (CPU build) is pinned here: a looser pin pulls a multi-gigabyte CUDA build.
PIP_INSTALL := $(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt

.PHONY: bench test install dev lint perf clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade pip setuptools wheel

install: $(BIN)/python
	$(PIP_INSTALL) ".[dev,clients]"
	$(PIP_INSTALL) --no-deps --force-reinstall --no-build-isolation .

dev: $(BIN)/python
	$(PIP_INSTALL) -e ".[dev,clients]"

bench: install
	OPENBLAS_NUM_THREADS=1 MPLBACKEND=Agg $(BIN)/hri-games bench

lint: $(BIN)/python
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: install lint
	HRI_GAMES_TEST_INSTALLED=1 MPLBACKEND=Agg OPENBLAS_NUM_THREADS=1 $(BIN)/pytest -n 2 --dist loadfile

perf: install
	OPENBLAS_NUM_THREADS=1 $(BIN)/hri-games perf

clean:
	rm -rf build dist *.egg-info results
