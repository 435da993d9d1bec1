# mfswarm — two commands set everything up on a fresh machine with Python 3.11+:
#   make demo   runs the main job on the built-in defaults
#   make test   creates the venv, installs everything and passes the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo demo-trace test lint bench clean venv numba-cache

# numba's cache checks each compiled function against its own file only, not the files whose
# functions it inlined (onboard/fastmath.py into pdoa, the controller and the kernel): after a
# pull that changes fastmath.py alone, the old inlined code would still run. So the cache is
# kept per state of the numerical sources; an edit anywhere compiles afresh (once), and the
# directories of earlier states are removed.
NUMBA_KEY   := $(shell find onboard sim mfbase repertoires -name '*.py' 2>/dev/null | LC_ALL=C sort | xargs cat 2>/dev/null | cksum | cut -d' ' -f1)
NUMBA_CACHE := $(CURDIR)/.numba_cache/$(NUMBA_KEY)

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "mfswarm needs Python 3.11+"'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# The main job: the MAVLink simulator (10 vehicles), their onboard nodes and the terminal ground
# station, on the built-in defaults (repertoires/default.npz). Quitting stops every process.
demo: $(STAMP) numba-cache
	NUMBA_CACHE_DIR=$(NUMBA_CACHE) $(BIN)/mfswarm demo

# Batch-simulate a published primitive and draw its trace figure (no terminal UI needed).
demo-trace: $(STAMP) numba-cache
	mkdir -p out
	NUMBA_CACHE_DIR=$(NUMBA_CACHE) $(BIN)/mfswarm simulate --published 4,7,60 --runs 10 \
		--trace out/demo-trace.npz --plot out/demo-trace.png

lint: $(STAMP)
	$(BIN)/ruff check .

# The suite on pytest-xdist workers, one per core of the 2-core machines it is planned for (many
# tests wait on simulator and onboard-node processes or loopback sockets, so two workers also
# help on one busy core). --dist loadgroup: tests sharing an expensive module fixture stay on one
# worker; tests/conftest.py groups them, deals the longest modules first and fills numba's cache
# once before the workers start. TEST_WORKERS=0 runs it in one process.
TEST_WORKERS ?= 2

test: $(STAMP) numba-cache
	$(BIN)/ruff check .
	NUMBA_CACHE_DIR=$(NUMBA_CACHE) $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

numba-cache:
	mkdir -p $(NUMBA_CACHE)
	find $(CURDIR)/.numba_cache -mindepth 1 -maxdepth 1 ! -name '$(NUMBA_KEY)' -exec rm -rf {} +

bench: $(STAMP)
	$(BIN)/mfswarm bench sim

clean:
	rm -rf $(VENV) .numba_cache .pytest_cache build *.egg-info
