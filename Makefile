# Two commands do all the set-up on a fresh machine (see README "Quick start"):
#   make demo   create .venv if needed, install, start the server on the default scenario
#   make test   create .venv if needed, install with the test and docs extras, run ruff, mypy
#               (strict, on sar_viz/, configured in pyproject.toml), the layer contract
#               (lint-imports), build the docs (strict, into a scratch directory) and the full
#               test suite: the tests without a browser on two pytest-xdist workers (a file's
#               tests stay on one worker), then the browser tests alone (they time a real
#               Chromium against real servers, and must not share the two cores)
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
	$(PY) -m pytest -q -ra -n 2 --dist loadfile -m "not browser" --durations=15
	$(PY) -m pytest -q -ra -m browser --durations=10

bench: $(STAMP)
	$(VENV)/bin/sar-viz bench

run: $(STAMP)
	$(VENV)/bin/sar-viz run --scenario paper_default --out runs/paper_default

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
