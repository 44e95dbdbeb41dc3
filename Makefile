# The two commands of the README: `make run` (set up + the main job) and `make test`.
VENV := .venv
BIN := $(VENV)/bin
OUT ?= results/quick

.PHONY: setup run test lint bench figures clean

setup: $(VENV)/.skylane-installed

$(VENV)/.skylane-installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $@

run: setup
	$(BIN)/skylane reproduce --quick --out $(OUT)

test: setup
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools
	$(BIN)/pytest

lint: setup
	$(BIN)/ruff check src tests benchmarks tools && $(BIN)/ruff format --check src tests benchmarks tools

bench: setup
	$(BIN)/skylane bench

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
