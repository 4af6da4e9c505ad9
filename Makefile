# Two commands: `make repro` (default pipeline) and `make test` (the test suite).
# Both set everything up from nothing first (scripts/setup.sh is idempotent).
.PHONY: setup repro test tiny bench serve mlflow-ui lock clean

setup:
	@bash scripts/setup.sh

repro: setup
	@.venv/bin/reconbench run

tiny: setup
	@.venv/bin/reconbench run --profile tiny

# pytest-xdist: one worker per core (TEST_WORKERS=0: all in this process), a test file per worker at a time so
# its module fixtures are built once, in collection order (tests/conftest.py collects the minutes-long files
# first; xdist would otherwise start with the files that have the most tests).
TEST_WORKERS ?= auto
test: setup
	@.venv/bin/python -m pytest tests -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder $(PYTEST_ARGS)

bench: setup
	@for b in benchmarks/*.py; do .venv/bin/python $$b; done

serve: setup
	@.venv/bin/reconbench serve

mlflow-ui: setup
	@.venv/bin/mlflow ui --backend-store-uri sqlite:///mlflow.db

# Exact versions of every dependency, resolved from pyproject.toml (torch comes from the local CPU wheel).
lock: setup
	@.venv/bin/pip-compile --quiet --extra test --strip-extras --no-emit-index-url --no-emit-find-links \
	  -o requirements.lock pyproject.toml
