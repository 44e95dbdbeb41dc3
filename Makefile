# The two commands of the README: `make run` (set up + the main job) and `make test`.
VENV := .venv
BIN := $(VENV)/bin
OUT ?= results/quick

.PHONY: setup run test lint docs bench figures clean constraints

setup: $(VENV)/.skylane-installed

$(VENV)/.skylane-installed: pyproject.toml constraints.txt scripts/setup.sh
	bash scripts/setup.sh
	touch $@

run: setup
	$(BIN)/skylane reproduce --quick --out $(OUT)

test: setup
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools
	$(MAKE) docs
	$(BIN)/pytest

lint: setup
	$(BIN)/ruff check src tests benchmarks tools && $(BIN)/ruff format --check src tests benchmarks tools

docs: setup  # the site of docs/ (mkdocs.yml), strictly: a broken link, anchor or API page fails; built to a temporary folder
	@site=$$(mktemp -d) && $(BIN)/mkdocs build --strict --site-dir "$$site"; rc=$$?; rm -rf "$$site"; exit $$rc

bench: setup
	$(BIN)/skylane bench

constraints: setup  # pin what the venv holds now (after the tests pass with it)
	{ sed -n '1,4p' constraints.txt; $(BIN)/pip freeze --exclude-editable | grep -v -i -E '^(torch==|torchvision==|nvidia|triton)'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
