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

# '.[dev]' is every extra of pyproject.toml (fleet, ros, flight, report, lab) and the test tools: make's targets need them all.
$(STAMP): pyproject.toml constraints.txt
	@echo "==> creating $(VENV) with pinned versions (constraints.txt)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	$(PY) -m gyrolab._warmup
	chmod a-w $(RAW)/*  # raw logs are immutable (git does not keep the mode)
	@touch $@

venv: $(STAMP) ## create the virtual environment (.venv) from constraints.txt

test: $(STAMP) ## run the whole test suite (this is what CI runs)
	$(PY) -m pytest

bench: $(STAMP) ## benchmarks against filterpy, allantools and papermill, ratios measured in one run
	$(PY) -m bench

validate: $(STAMP) ## noise-term estimator over many seeds: covariance vs Monte Carlo, coverage table (minutes)
	$(PY) -m validate

BASE ?= HEAD
same-outputs: $(STAMP) ## a refactor's check: the working tree's outputs against BASE's (default HEAD), bit for bit (~1 min)
	$(PY) -m validate.same_outputs --base $(BASE)

# ---------------------------------------------------------------------------
# The report: one papermill run per notebook, a file-based graph.
# Each notebook's outputs (executed .ipynb, .html, figures, values file) land in
# reports/<name>/ only when it succeeds; index.html is written from the values
# files. A notebook re-runs when it, a raw log it reads, the tuning it reads, or
# the package changes. The tuning node (notebooks/tuning.ipynb) computes the long
# static log's Allan deviation, noise terms and the filter's Q, R once; the
# notebooks that filter read its values file (their `tuning` parameter). The
# graph here and gyrolab.report.REPORT_NOTEBOOKS say the same (tests/test_makefile.py).
REPORT_DIR := reports
PKG_SRC := $(wildcard gyrolab/*.py gyrolab/*/*.py)
RAW := data/raw
LOG_static_short := $(RAW)/static_short.csv $(RAW)/static_short.meta.json
LOG_static_long := $(RAW)/static_long.csv $(RAW)/static_long.meta.json
LOG_ratetable := $(RAW)/ratetable.csv $(RAW)/ratetable.meta.json $(RAW)/ratetable.reference.csv
LOG_thermal := $(RAW)/thermal.csv $(RAW)/thermal.meta.json
TUNING := $(REPORT_DIR)/tuning/tuning.values.json
USES_TUNING := -p tuning $(TUNING)

# name, notebook file, what it reads (its parameters' defaults: raw logs, the tuning), fixed parameters
define notebook_rule
$(REPORT_DIR)/$(1)/$(1).values.json: notebooks/$(2) $(3) $(PKG_SRC) $(STAMP)
	@echo "==> $(1): executing notebooks/$(2)"
	@$(PY) -m gyrolab.report run notebooks/$(2) $(REPORT_DIR)/$(1) --no-progress $(4)
REPORT_VALUES += $(REPORT_DIR)/$(1)/$(1).values.json
endef
$(eval $(call notebook_rule,tuning,tuning.ipynb,$(LOG_static_long)))
$(eval $(call notebook_rule,walkthrough,00-walkthrough.ipynb,$(LOG_static_short) $(LOG_static_long) $(LOG_ratetable) $(LOG_thermal) $(TUNING),$(USES_TUNING)))
$(eval $(call notebook_rule,fig1,fig1_random_before.ipynb,$(LOG_static_short)))
$(eval $(call notebook_rule,fig2,fig2_random_after.ipynb,$(LOG_static_short) $(TUNING),$(USES_TUNING)))
$(eval $(call notebook_rule,fig3,fig3_allan.ipynb,$(LOG_static_short) $(TUNING),$(USES_TUNING)))
$(eval $(call notebook_rule,fig4,rate_table.ipynb,$(LOG_static_short) $(LOG_ratetable) $(TUNING),$(USES_TUNING) -p phase ramp))
$(eval $(call notebook_rule,fig5,rate_table.ipynb,$(LOG_static_short) $(LOG_ratetable) $(TUNING),$(USES_TUNING) -p phase constant))
$(eval $(call notebook_rule,thermal,thermal.ipynb,$(LOG_thermal)))

$(REPORT_DIR)/index.html: $(REPORT_VALUES) gyrolab/report.py gyrolab/report_index.py gyrolab/page.py
	@$(PY) -m gyrolab.report index $(REPORT_DIR)
	@echo "==> report ready: $(REPORT_DIR)/index.html"

# Notebooks run in parallel, one per core, unless the caller chose -j itself.
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
# A second `make report` in the same clone waits for the first (the report folder's build lock,
# gyrolab.outputs.build_lock), then finds everything up to date.
report: $(STAMP) ## execute the notebooks and build reports/index.html (only what changed, one notebook per core)
	@$(PY) -m gyrolab.report locked $(REPORT_DIR) -- \
	  $(MAKE) --no-print-directory $(if $(filter -j% --jobserver%,$(MAKEFLAGS)),,-j$(JOBS)) $(REPORT_DIR)/index.html

data: $(STAMP) ## regenerate the raw logs from data/params into build/data and check them byte for byte against data/SHA256SUMS
	rm -rf build/data
	$(PY) -m gyrolab.experiments regenerate build/data
	$(PY) -m gyrolab.experiments verify build/data

data-verify: $(STAMP) ## check data/raw against data/SHA256SUMS
	$(PY) -m gyrolab.experiments verify

# JupyterLab works on copies in lab/ (ignored by git, left alone by `make clean`): autosave and Run All write
# there, so notebooks/ stays as committed. A copy is made once; one older than its notebook is kept (it holds
# the reader's edits and outputs) with a note saying how to take the new one.
LAB_DIR := lab
lab: $(STAMP) $(TUNING) ## open copies of the notebooks (in lab/, ignored by git) in JupyterLab; the tuning node is built first
	@mkdir -p $(LAB_DIR)
	@for nb in notebooks/*.ipynb; do \
	  copy=$(LAB_DIR)/$${nb#notebooks/}; \
	  if [ ! -e "$$copy" ]; then cp "$$nb" "$$copy"; \
	  elif [ "$$nb" -nt "$$copy" ] && ! cmp -s "$$nb" "$$copy"; then \
	    echo "note: $$copy is older than $$nb and kept (your edits); delete it to start from the new one"; fi; \
	done
	@echo "==> JupyterLab on copies of notebooks/ in $(LAB_DIR)/ (the walkthrough: 00-walkthrough.ipynb)"
	@# Jupyter refuses to run as root unless told; on 127.0.0.1 (its default) that is the only difference
	$(VENV)/bin/jupyter lab --ip 127.0.0.1 $$([ "$$(id -u)" = 0 ] && echo --allow-root) $(LAB_DIR)/

lock: ## re-resolve dependencies and rewrite constraints.txt (needs the network)
	rm -rf build/lockenv
	$(PYTHON) -m venv build/lockenv
	build/lockenv/bin/pip install --quiet --upgrade pip
	build/lockenv/bin/pip install --quiet -e '.[dev]'
	{ echo "# Pinned versions for every package gyrolab's environment installs (Python 3.11)."; \
	  echo "# Regenerate with 'make lock' after changing dependencies in pyproject.toml."; \
	  build/lockenv/bin/pip freeze --exclude-editable | grep -vE '^(pip|setuptools|wheel)=='; } > constraints.txt

clean: ## remove build products and the report (keeps .venv and data/)
	rm -rf build $(REPORT_DIR)

.PHONY: help venv test bench validate same-outputs lock clean report data data-verify lab
