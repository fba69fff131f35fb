# Two commands do all the set-up on a fresh machine (see README "Quick start"):
#   make demo   create .venv if needed, install, start the server on the default scenario
#   make test   create .venv if needed, install with the test and docs extras, run ruff, mypy
#               (strict, on sar_viz/, configured in pyproject.toml), the layer contract
#               (lint-imports), build the docs (strict, into a scratch directory) and the full
#               test suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench run clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,docs]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/sar-viz serve --scenario paper_default

test: $(STAMP)
	$(VENV)/bin/ruff check sar_viz tests
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports --no-logo
	d="$$(mktemp -d)" && trap 'rm -rf "$$d"' EXIT && NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir "$$d"
	$(PY) -m pytest -q -ra

bench: $(STAMP)
	$(VENV)/bin/sar-viz bench

run: $(STAMP)
	$(VENV)/bin/sar-viz run --scenario paper_default --out runs/paper_default

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
