# Two entry points (see README): `make demo` runs the main job, `make test` runs the tests
# (`make test-fast`: the unit tests alone).
# Both create .venv on first use and install the project with the pinned constraints.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-fast bench lint clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e ".[test]"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/depoint demo --out demo_out --overwrite

# two tiers (CONTRIBUTING.md): test-fast = unit tests (-m "not system"); test = the fast tier, then the
# system tests (Ray, trainings, subprocesses)
PYTEST := $(BIN)/python -m pytest -q -p no:cacheprovider
# the fast tier runs on TEST_WORKERS processes (pytest-xdist; 2: this project's boxes have 2 cores; 761 tests in
# 198 s against 431 s in one, 2026-12-25); the system tier in one (its Ray sessions and subprocess trainings
# take the cores themselves)
TEST_WORKERS ?= 2

test-fast: $(STAMP)
	$(PYTEST) -n $(TEST_WORKERS) -m "not system" tests

test: test-fast
	$(PYTEST) -m system tests

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_env.py

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) demo_out .pytest_cache
