# mfswarm — two commands set everything up on a fresh machine with Python 3.11+:
#   make demo   runs the main job on the built-in defaults
#   make test   creates the venv, installs everything and passes the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo demo-trace test lint bench clean venv

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "mfswarm needs Python 3.11+"'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# The main job: the MAVLink simulator (10 vehicles), their onboard nodes and the terminal ground
# station, on the built-in defaults (repertoires/default.npz). Quitting stops every process.
demo: $(STAMP)
	NUMBA_CACHE_DIR=$(CURDIR)/.numba_cache $(BIN)/mfswarm demo

# Batch-simulate a published primitive and draw its trace figure (no terminal UI needed).
demo-trace: $(STAMP)
	mkdir -p out
	NUMBA_CACHE_DIR=$(CURDIR)/.numba_cache $(BIN)/mfswarm simulate --published 4,7,60 --runs 10 \
		--trace out/demo-trace.npz --plot out/demo-trace.png

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	NUMBA_CACHE_DIR=$(CURDIR)/.numba_cache $(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/mfswarm bench sim

clean:
	rm -rf $(VENV) .numba_cache .pytest_cache build *.egg-info
