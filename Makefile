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

# two tiers (CONTRIBUTING.md): test-fast = unit tests (-m "not system"); test = both tiers, the system tests
# (Ray, trainings, subprocesses) with the unit tests, in one run
PYTEST := $(BIN)/python -m pytest -q -p no:cacheprovider
# TEST_WORKERS processes (pytest-xdist; 2: this project's boxes have 2 cores). test-fast: 761 tests in 198 s
# against 431 s in one (2026-12-25). test: the system tests are scheduled first and the unit tests fill the
# cores while they wait on Ray and subprocesses (worksteal): 866 tests in 941 s, against 188 s + 1270 s for the
# tiers one after the other (2026-12-25 pm, CONTRIBUTING.md)
TEST_WORKERS ?= 2

test-fast: $(STAMP)
	$(PYTEST) -n $(TEST_WORKERS) -m "not system" tests

test: $(STAMP)
	$(PYTEST) -n $(TEST_WORKERS) --dist worksteal tests

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_env.py

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) demo_out .pytest_cache
