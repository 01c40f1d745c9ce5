# fcsim — quick start: `make sitl` (the SITL service) and `make test`; `make paper` prints the paper's table.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# The per-tick functions compiled ahead of time (python -m fcsim.aot, firmware_py/jit.py): rebuilt when a source
# changes; without a C compiler the build says so and numba's JIT stays in use.
AOT    := $(VENV)/.aot-built
SOURCES := $(shell find firmware_py fcsim -name '*.py')
# The modules with real-time tests (run alone after the rest): collecting only them saves collecting the suite again.
REALTIME_TESTS := $(shell grep -l 'mark.realtime' tests/test_*.py)
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1
export MPLBACKEND := Agg

.PHONY: setup sitl paper test lint bench docker-test clean

setup: $(AOT)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	$(BIN)/pip install --quiet --no-deps 'MAVProxy>=1.8'
	touch $(STAMP)

$(AOT): $(STAMP) $(SOURCES)
	$(BIN)/python -m fcsim.aot || true
	touch $(AOT)

sitl: $(AOT)
	$(BIN)/fcsim sitl

paper: $(AOT)
	$(BIN)/fcsim paper

# Two pytest workers (pytest-xdist, a test file per worker at a time, the longest files first: tests/conftest.py):
# most tests wait on flights and processes, and the two cores overlap them. Real-time tests (marker `realtime`) then run alone: their loop's deadlines must
# not share the cores with another test's flights; they skip themselves, loudly, when the host steals CPU.
test: $(AOT)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n 2 --dist loadfile --no-loadscope-reorder -m "not realtime" --durations=15 --durations-min=5
	$(BIN)/python -m pytest -m realtime $(REALTIME_TESTS)

# ruff, the layering contracts (pyproject.toml [tool.importlinter]; the suite checks them too), the Dockerfile.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/hadolint docker/Dockerfile

# Docker end-to-end (docker/test.sh): starts a daemon if none runs, builds a local base image and the image,
# flies the compose fleet, MAVSDK from the host, docker stop and the health check; removes what it started.
# Status 77 (no daemon can be started at all: SKIPPED, printed loudly) passes.
docker-test: $(STAMP)
	PYTHON=$(BIN)/python docker/test.sh || { status=$$?; [ $$status = 77 ] || exit $$status; }

bench: $(AOT)
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
