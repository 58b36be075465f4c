# Every target creates .venv when absent and installs the project with its test extras.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	$(BIN)/python -m pip install -q --no-deps 'mavproxy>=1.8'  # test client; its deps pull GUI stacks
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/muav demo --out out/demo

test: $(STAMP)
	$(BIN)/ruff check muav_core ground_station sim_vehicles tests
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check muav_core ground_station sim_vehicles tests

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/muav bench

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
