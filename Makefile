# The README's two commands. Both create .venv with the project's own files.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup reproduce docs-report docs test test-slow test-all clean

$(BIN)/ehaarm: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(BIN)/ehaarm

setup: $(BIN)/ehaarm

# The main job: the paper reproduction into out/.
reproduce: setup
	$(BIN)/ehaarm reproduce --out out

# docs/reproduction.md and its figures, from a fresh reproduction (nothing edited by hand).
docs-report: reproduce
	mkdir -p docs/reproduction
	cp out/*.png docs/reproduction/
	sed 's#^- `\(.*\.png\)`#- [`\1`](reproduction/\1)#' out/REPORT.md > docs/reproduction.md

# The documentation site, built strictly (any warning fails) into site/.
$(BIN)/mkdocs: $(BIN)/ehaarm
	$(BIN)/pip install --quiet -e ".[docs]"
	touch $(BIN)/mkdocs

docs: $(BIN)/mkdocs
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# The test suite (slow tests excluded; `make test-all` runs them too).
test: setup
	$(BIN)/python -m pytest -q -n 2 -m "not slow"

# The slow tests alone (CI runs them after the default suite).
test-slow: setup
	$(BIN)/python -m pytest -q -n 2 -m slow

test-all: setup
	$(BIN)/python -m pytest -q -n 2

clean:
	rm -rf $(VENV) out .pytest_cache site
