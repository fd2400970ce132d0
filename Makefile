# calib — every target sets up what it needs first (scripts/setup.sh is idempotent and fast once done).
VENV := .venv/bin
CALIB := $(VENV)/calib
OUT ?= out

.PHONY: setup engine example test test-fast bench bench-engine bench-runner paper-ci paper clean

setup:
	@bash scripts/setup.sh

engine: setup
	$(VENV)/python -m calib.engine

## The built-in example: a tiny straw cut end to end (about 10 s after set-up).
example: setup
	$(CALIB) run campaigns/tiny.toml --out $(OUT)/example --vtk

## The whole test suite on the real engine.
test: setup
	$(VENV)/python -m pytest -q

test-fast: setup
	$(VENV)/python -m pytest -q -m "not slow"

bench: bench-engine bench-runner

bench-engine: setup
	$(VENV)/python bench/bench_engine.py

bench-runner: setup
	$(VENV)/python bench/bench_runner.py --jobs 2

clean:
	rm -rf $(OUT) engine/build .pytest_cache
