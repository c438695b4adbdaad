# drogon-sim bootstrap. `make demo` and `make test` do all set-up on a fresh machine.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
EXTRAS ?= dev
OUT ?= demo_out
PYTEST_ARGS ?=

.PHONY: setup demo test test-all lint format bench clean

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

lint: setup
	$(BIN)/ruff check scenarios sim drogon envs tests bench

format: setup
	$(BIN)/ruff format scenarios sim drogon envs tests bench

bench: setup
	$(BIN)/python bench/bench_scenarios.py --count 200 --seed 0
	$(BIN)/python bench/bench_record.py --repeats 3 --seconds 120 --hid --workers 2
	$(BIN)/python bench/bench_lidar.py --frames 40 --repeats 5 --analytic
	$(BIN)/python bench/bench_inference.py --ckpt checkpoints/drogon-small/model.safetensors --repeats 10 --threads 1 --json bench/results/bench_inference.json
	$(BIN)/python bench/bench_env.py
	$(BIN)/python bench/bench_ethucy.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
