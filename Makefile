# Targets only; what each tuning run searches lives in firmware_params/tuning/*.toml and what the
# searches found lives in docs/research-log.md. `make help` lists the targets.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
T ?= out/tune

.PHONY: help demo demo-ardupilot test test-peers lint docs docs-serve examples bench crosscheck \
        tune tune-rates tune-torque lock clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | expand -t 18

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# exact versions from the lock file, then the package itself without resolving anything again
$(STAMP): $(BIN)/python $(LOCK) pyproject.toml
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r $(LOCK)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP) ## the main job: the SITL flies the companion over MAVLink through a rotor fault
	$(BIN)/sitl demo

demo-ardupilot: $(STAMP) ## the same flights on the SITL's ArduCopter personality (GUIDED_NOGPS)
	$(BIN)/sitl demo --autopilot ardupilot

test: $(STAMP) lint docs examples ## lint, build the docs strictly, run the examples and the test suite
	$(BIN)/python -m pytest -q -m "not slow and not peer"

test-peers: $(STAMP) ## real third-party peers (MAVProxy) against `sitl run`; not in the default run
	$(BIN)/python -m pip install --quiet mavproxy
	$(BIN)/python -m pytest -q -m peer

lint: $(STAMP) ## ruff and mypy
	$(BIN)/ruff check companion sitl tests examples
	$(BIN)/mypy

docs: $(STAMP) ## build the documentation site into site/ (fails on a dangling link)
	$(BIN)/mkdocs build --strict --quiet --site-dir site

docs-serve: $(STAMP) ## serve the documentation on 127.0.0.1:8000
	$(BIN)/mkdocs serve --dev-addr 127.0.0.1:8000

examples: $(STAMP) ## run every script in examples/ in its quick form
	$(BIN)/python examples/run_all.py --quick

bench: $(STAMP) ## benchmarks: plant, controllers, campaign engines, lockstep
	$(BIN)/sitl bench

crosscheck: $(STAMP) ## our rigid body against JSBSim on one rotor-force history
	$(BIN)/sitl crosscheck

tune: tune-rates tune-torque ## every search and gate behind the shipped tuned gain files, into T=out/tune

tune-rates: $(STAMP) ## the rates-path plan (firmware_params/tuning/rates.toml)
	$(BIN)/sitl campaign tune --plan firmware_params/tuning/rates.toml --out $(T) --quiet

tune-torque: $(STAMP) ## the torque-path plan (firmware_params/tuning/torque.toml)
	$(BIN)/sitl campaign tune --plan firmware_params/tuning/torque.toml --out $(T) --quiet

lock: ## refresh requirements.lock from the newest releases that pyproject.toml's ranges admit
	rm -rf .venv-lock
	$(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install --quiet --disable-pip-version-check --upgrade setuptools wheel
	.venv-lock/bin/python -m pip install --quiet --disable-pip-version-check '.[dev]'
	{ sed -n '1,/^# Refresh/p' $(LOCK); .venv-lock/bin/python -m pip freeze --all --exclude-editable \
	  | grep -v -E '^(pip|aerial-manipulator-ftc)[=@ ]'; } > $(LOCK).new
	mv $(LOCK).new $(LOCK)
	rm -rf .venv-lock

clean: ## remove the venv, caches and the built site
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info site
