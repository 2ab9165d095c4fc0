# gyrolab: every target sets up its own environment from the pinned versions in constraints.txt.
# `make` alone lists the targets.

.DEFAULT_GOAL := help
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DELETE_ON_ERROR:

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

help: ## list the targets
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | \
	  awk 'BEGIN {FS = ":.*## "}; {printf "  make %-12s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml constraints.txt
	@echo "==> creating $(VENV) with pinned versions (constraints.txt)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	$(PY) -m gyrolab._warmup
	@touch $@

venv: $(STAMP) ## create the virtual environment (.venv) from constraints.txt

test: $(STAMP) ## run the whole test suite (this is what CI runs)
	$(PY) -m pytest

bench: $(STAMP) ## benchmarks against filterpy and allantools, ratios measured in one run
	$(PY) -m bench

lock: ## re-resolve dependencies and rewrite constraints.txt (needs the network)
	rm -rf build/lockenv
	$(PYTHON) -m venv build/lockenv
	build/lockenv/bin/pip install --quiet --upgrade pip
	build/lockenv/bin/pip install --quiet -e '.[dev]'
	{ echo "# Pinned versions for every package gyrolab's environment installs (Python 3.11)."; \
	  echo "# Regenerate with 'make lock' after changing dependencies in pyproject.toml."; \
	  build/lockenv/bin/pip freeze --exclude-editable | grep -vE '^(pip|setuptools|wheel)=='; } > constraints.txt

clean: ## remove build products (keeps .venv and data/)
	rm -rf build reports

.PHONY: help venv test bench lock clean
