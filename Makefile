VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup verify test weights bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

verify: setup
	$(BIN)/visreach verify specs/taxinet-ideal.yaml

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python benchmarks/solver.py

clean:
	rm -rf runs .pytest_cache
