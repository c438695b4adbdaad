# drogon-sim bootstrap. `make demo` and `make test` do all set-up on a fresh machine.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
EXTRAS ?= dev
OUT ?= demo_out
PYTEST_ARGS ?=

.PHONY: setup demo test test-all test-timing lint format bench docs docs-check clean

$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -c constraints.txt torch==2.13.0
	$(BIN)/pip install -q -c constraints.txt -e '.[$(EXTRAS)]'
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(BIN)/drogon-sim demo --out $(OUT)

test: setup
	$(BIN)/pytest -q -n 2 -m "not slow" $(PYTEST_ARGS)

test-all: setup
	$(BIN)/pytest -q -n 2 $(PYTEST_ARGS)

# wall-clock asserts (skipped by the other targets); meant for a quiet machine
test-timing: setup
	$(BIN)/pytest -q -n 1 -m timing $(PYTEST_ARGS)

lint: setup
	$(BIN)/ruff check scenarios sim drogon envs app tests bench

format: setup
	$(BIN)/ruff format scenarios sim drogon envs app tests bench

bench: setup
	$(BIN)/drogon-sim bench --out bench/results/bench.md --json bench/results/bench.json

# README.md and docs/*.md tables from bench/results/*.json (bench/make_docs.py)
docs: setup
	$(BIN)/python bench/make_docs.py

docs-check: setup
	$(BIN)/python bench/make_docs.py --check

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
