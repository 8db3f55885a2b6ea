# artiaug: every target sets up .venv on first use and reuses it after.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
CATEGORY ?= Scissors
SHARED ?= ../shared/partnet_mobility/dataset

.PHONY: venv test test-all lint bench demo clean

$(BIN)/artiaug: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@

venv: $(BIN)/artiaug

test: venv
	$(BIN)/python -m pytest -q

test-all: venv
	$(BIN)/python -m pytest -q -m "slow or not slow"

lint: venv
	$(BIN)/ruff check artiaug tests

bench: venv
	$(BIN)/python tests/benchmarks/bench_foundation.py --data $(SHARED) --out tests/benchmarks/results/foundation.json

demo: venv
	$(BIN)/artiaug demo-data work/demo/$(CATEGORY) --category $(CATEGORY) --force
	$(BIN)/artiaug validate work/demo/$(CATEGORY)/* --report work/demo/$(CATEGORY)-validate.json

clean:
	rm -rf work out .pytest_cache
