# The README's two commands are `make demo` and `make test`; each sets up .venv from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-long lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/bayeslog demo -o runs/demo

# Two test processes, numba single-threaded in each: on 2 cores the tests' small parallel loops
# spend more on threads than they gain (7.9 min against 13).
TEST_WORKERS ?= 2

test: $(STAMP)
	NUMBA_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m "not long" tests

# The tests marked long (real-log regressions of particular starts, the Makefile batch: 4-5 min
# on 2 cores), kept out of `make test` to hold it well under 10 minutes; CI runs both (.ci/run).
test-long: $(STAMP)
	NUMBA_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m long tests

lint: $(STAMP)
	$(BIN)/ruff check cli pipeline tests bench
	$(BIN)/mypy cli pipeline
	$(BIN)/vulture cli pipeline tests bench .ci/vulture_whitelist.py --min-confidence 60 --exclude .venv

bench: $(STAMP)
	$(BIN)/python bench/ingest.py
	$(BIN)/python bench/motion.py
	$(BIN)/python bench/sensors.py
	$(BIN)/python bench/filter.py
	$(BIN)/python bench/accuracy.py
	$(BIN)/python bench/review.py
	$(BIN)/python bench/pipeline_run.py

clean:
	rm -rf runs .pytest_cache .mypy_cache .ruff_cache
