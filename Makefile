# vppsim — two commands from a clean clone: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
STUDY ?= studies/quick.yaml

.PHONY: run test test-slow bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $@

$(TEST_STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $@ $(STAMP)

run: $(STAMP)
	$(BIN)/vppsim run $(STUDY) --report

test: $(TEST_STAMP)
	$(BIN)/python -m pytest -m "not slow" -n 2 --dist loadgroup

test-slow: $(TEST_STAMP)
	$(BIN)/python -m pytest -m slow

bench: $(STAMP)
	$(BIN)/vppsim bench

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
