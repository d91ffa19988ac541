# Two commands work on a fresh machine with Python 3.11+ and make: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-peers lint bench crosscheck clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)


$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sitl demo

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -m "not slow and not peer"

# real third-party peers (MAVProxy) against `sitl run`; not part of the default run
test-peers: $(STAMP)
	$(BIN)/python -m pip install --quiet mavproxy
	$(BIN)/python -m pytest -q -m peer

lint: $(STAMP)
	$(BIN)/ruff check companion sitl tests
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/sitl bench

crosscheck: $(STAMP)
	$(BIN)/sitl crosscheck

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info
