VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup verify test weights bench schema clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

verify: setup
	$(BIN)/visreach verify specs/taxinet-ideal.yaml

test: setup
	$(BIN)/python -m pytest -q
	$(BIN)/python -c "import setuptools" 2>/dev/null || $(BIN)/python -m pip install -q --disable-pip-version-check "setuptools>=68"
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e examples/visreach-pendulum
	$(BIN)/python -m pytest -q examples/visreach-pendulum

bench: setup
	$(BIN)/python benchmarks/solver.py
	$(BIN)/python benchmarks/startup.py

# The JSON Schema the shipped specs point to; tests/core/test_cli.py checks it is current.
schema: setup
	VISREACH_PLUGINS= $(BIN)/visreach schema --out docs   # the built-ins only

clean:
	rm -rf runs .pytest_cache
