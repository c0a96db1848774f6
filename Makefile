# make test       -- bootstrap .venv on first use, then run the test suite
# make reproduce  -- bootstrap .venv on first use, then regenerate every result and report
# The bootstrap installs the optional extras too: the sb3-contrib peer rows of Table I (peers)
# and the Ray backend, which the tests compare with the local one (ray).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: test reproduce lint bench clean-venv

$(BIN)/dppt: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,peers,ray]'
	touch $(BIN)/dppt

test: $(BIN)/dppt
	$(BIN)/ruff check dppt tests
	$(BIN)/python -m pytest

reproduce: $(BIN)/dppt
	$(BIN)/dppt reproduce --profile paper

bench: $(BIN)/dppt
	$(BIN)/dppt bench --out results/bench.json

lint: $(BIN)/dppt
	$(BIN)/ruff check dppt tests

clean-venv:
	rm -rf $(VENV)
