# mfswarm — two commands set everything up on a fresh machine with Python 3.11+:
#   make demo   runs the main job on the built-in defaults
#   make test   creates the venv, installs everything and passes the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean venv

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "mfswarm needs Python 3.11+"'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# Until the ground station lands: simulate the published primitive in cell (4,7,60) (an HM7-type
# behaviour: high exploration, medium network, mid-high localization spread) ten times and draw
# the trace figure of one run.
demo: $(STAMP)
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
