# Quick start: `make compare` and `make test`. Both create .venv if missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= runs/compare
# comparison cells run at once (results never depend on it)
WORKERS ?= 2

.PHONY: compare test bench wheel-check install docs docs-html clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install torch==2.13.0
	$(BIN)/pip install -e '.[test]'
	touch $(STAMP)

DOCS_STAMP := $(VENV)/.docs-installed

$(DOCS_STAMP): $(STAMP)
	$(BIN)/pip install -e '.[docs]'
	touch $(DOCS_STAMP)

install: $(STAMP)

compare: $(STAMP)
	$(BIN)/python -m studies.compare --out $(OUT) --worlds ideal realistic --workers $(WORKERS)

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q

# the package as users install it: the wheel in a fresh venv, run from another folder (.ci/wheel-check)
wheel-check: $(STAMP)
	$(BIN)/python .ci/wheel-check

# the documentation site, warnings as errors, into docs/_build/html (open docs/_build/html/index.html);
# the gallery and the notebooks are executed at a small scale
docs: $(DOCS_STAMP)
	$(MAKE) docs-html

docs-html:
	$(BIN)/python -m sphinx -W --keep-going -b html -j 1 docs docs/_build/html

bench: $(STAMP)
	$(BIN)/python -m vsadyn.bench
	$(BIN)/python -m observers.bench
	$(BIN)/python -m learned.bench

clean:
	rm -rf runs .pytest_cache docs/_build docs/api/generated docs/auto_examples docs/sg_execution_times.rst \
		docs/notebooks/*.ipynb $(filter-out docs/api/index.rst,$(wildcard docs/api/*.rst))
