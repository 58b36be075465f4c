# `make demo` installs muav alone into .venv and flies the demo; `make test` (and lint,
# typecheck) also installs its test extras. Each target creates .venv when it is absent.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test

.PHONY: demo test lint typecheck bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install -q -e '.[test]'
	$(BIN)/python -m pip install -q --no-deps 'mavproxy>=1.8'  # test client; its deps pull GUI stacks
	touch $(TEST_STAMP)

demo: $(STAMP)
	$(BIN)/muav demo --out out/demo

test: $(TEST_STAMP)
	$(BIN)/ruff check muav_core ground_station sim_vehicles muav tests
	$(BIN)/mypy
	$(BIN)/python -m pytest -q --durations=25

lint: $(TEST_STAMP)
	$(BIN)/ruff check muav_core ground_station sim_vehicles muav tests

typecheck: $(TEST_STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/muav bench

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
