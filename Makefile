# Bellmanian Bandit Network reproduction.  `make` lists the targets.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-from-environment.txt
export MPLBACKEND := Agg
export PYTHONHASHSEED := 0

.DEFAULT_GOAL := help
.PHONY: help venv figures data test bench bench-figures lab clean clean-data

help: ## list the targets
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z_-]+:.*## / {printf "  make %-12s %s\n", $$1, $$2}' $(MAKEFILE_LIST)

# NO_VENV=1 (with PY=...) uses an existing interpreter instead of .venv (the pipeline test and bench-figures).
ifdef NO_VENV
ENV :=
else
ENV := $(STAMP)
endif

$(STAMP): environment.txt pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r environment.txt
	@touch $@

venv: $(ENV) ## create .venv from environment.txt (automatic for every target below)

# The main job is a DAG: `data` computes every dataset through the CLI (cached), then the notebooks
# only load, analyse and plot.  QUICK=1 runs the quick preset; OUT=DIR writes DIR/data, DIR/figures and
# DIR/notebooks instead of the project's folders (QUICK=1 without OUT: build/quick).
QUICK ?=
OUT ?=
JOBS ?= 2
ROOT_OUT := $(or $(OUT),$(if $(QUICK),build/quick))
DATA_DIR := $(if $(ROOT_OUT),$(ROOT_OUT)/data,data)
FIG_DIR := $(if $(ROOT_OUT),$(ROOT_OUT)/figures,figures)
FLAGS := $(if $(QUICK),--quick) $(if $(OUT),--out $(OUT))

data: $(ENV) ## compute every dataset the notebooks read (python -m bbn data), cached: only what changed runs
	$(PY) -m bbn data $(if $(QUICK),--quick) --out $(DATA_DIR) --jobs $(JOBS)

NOTEBOOKS := $(sort $(wildcard notebooks/[0-9][0-9]_*.ipynb))
EXECUTED := $(if $(ROOT_OUT),$(ROOT_OUT)/.notebooks.executed,build/notebooks.executed)

figures: data ## the main job: make data, then execute notebooks/NN_*.ipynb (figures/, paper/ tables)
	@$(MAKE) --no-print-directory notebooks

.PHONY: notebooks
notebooks: $(EXECUTED)

# Only the notebooks that changed run again; all of them when src/, the environment, the data (the manifest
# that `bbn data` rewrites when a data file changed) or the figures changed (a deleted figure changes its
# directory).  bbn.notebooks prints each wall time and the total.
$(EXECUTED): $(ENV) $(NOTEBOOKS) $(wildcard src/bbn/*.py src/bbn/*/*.py) $(DATA_DIR)/.manifest $(wildcard $(FIG_DIR)/)
	$(PY) -m bbn.notebooks $(FLAGS) --jobs $(JOBS) $(if $(filter-out $(NOTEBOOKS),$?),$(NOTEBOOKS),$(filter $(NOTEBOOKS),$?))
	@mkdir -p $(@D) && touch $@

$(DATA_DIR)/.manifest: $(ENV)
	$(PY) -m bbn data $(if $(QUICK),--quick) --out $(DATA_DIR) --jobs $(JOBS)

test: $(ENV) ## run the test suite (unit, property, CLI, doctests, quick notebooks)
	$(PY) -m pytest

bench: $(ENV) ## print agent-steps per second of every agent and the experiments' wall time
	$(PY) -m bbn.bench

bench-figures: $(ENV) ## time `make figures` from an empty data/ in a scratch copy of the repository
	$(PY) -m bbn.bench --figures

lab: $(ENV) ## open Jupyter Lab on the notebooks with the project's environment
	$(PY) -m jupyter lab notebooks/

clean-data: ## delete every generated data file (make figures computes them again; data/external stays)
	find data -mindepth 1 -maxdepth 1 ! -name external -exec rm -rf {} +

clean: ## delete the virtual environment
	rm -rf $(VENV)
