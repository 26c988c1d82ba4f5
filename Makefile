# Bellmanian Bandit Network reproduction.  `make` lists the targets.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.bbn-env
export MPLBACKEND := Agg
export PYTHONHASHSEED := 0

# The variables `make help` lists (one `#var` line each; keep them next to their definitions).
#var PYTHON=python3.12   the interpreter .venv is made from: a name on PATH or a path (default: the newest of
#var                     python3.13, python3.12, python3.11 on PATH that runs)
#var INSTALLER=pip       how .venv is installed: uv (default; pinned UV_VERSION, bootstrapped into build/uv) or pip
#var QUICK=1             the quick preset (few runs and steps) for figures, data and notebooks; `make test QUICK=1`
#var                     runs the quick selection instead: -m "not slow" (no notebook run, no regeneration, no test
#var                     over ~10 s; pyproject.toml registers the marker)
#var OUT=DIR             figures/data/notebooks: write DIR/data, DIR/figures, DIR/notebooks instead of the project's
#var                     folders (QUICK=1 without OUT: build/quick); spaces are fine, ':' is not
#var JOBS=2              processes of the data steps and notebooks running at once (default 2)
#var TEST_JOBS=auto      pytest-xdist workers of `make test` (auto: one per core; 0: serial, no xdist)
#var VERIFY_OUT=DIR      the scratch folder `make verify` regenerates everything into (default build/verify)
#var NO_VENV=1 PY=PATH   use the interpreter PATH as it is instead of .venv (no environment check)

# The interpreter: PYTHON=python3.12 (a name on PATH or a path), else the newest of Python 3.13, 3.12,
# 3.11 on PATH that runs (a pyenv shim of a version that is not selected does not run).
ifeq ($(origin PYTHON),undefined)
PYTHON = $(firstword $(foreach v,3.13 3.12 3.11,$(shell python$(v) -c 'print("python$(v)")' 2>/dev/null)))
endif
# The installer: uv (pinned, installed into build/uv by pip the first time; pip when that fails), or pip.
INSTALLER ?= uv
UV_VERSION := 0.13.15
export INSTALLER UV_VERSION
# The quick test selection (`make test QUICK=1`, `make test-matrix`): every test not marked `slow` (the
# notebooks in quick mode, the bit-for-bit regeneration and the other tests over ~10 s; pyproject.toml).
QUICK_TESTS := -m "not slow"

.DEFAULT_GOAL := help
.PHONY: help venv figures data verify test test-matrix bench bench-figures bench-test lab kernel clean clean-data FORCE

help: ## list the targets and the variables
	@echo "Targets:"
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z_-]+:.*## / {printf "  make %-14s %s\n", $$1, $$2}' $(MAKEFILE_LIST)
	@echo "Variables (make TARGET NAME=VALUE; a value with spaces in quotes, e.g. OUT=\"my dir/q\"):"
	@sed -n 's/^#var /  /p' $(MAKEFILE_LIST)

# NO_VENV=1 (with PY=...) uses an existing interpreter instead of .venv (the pipeline test and bench-figures).
ifdef NO_VENV
ENV :=
else
ENV := $(STAMP)
endif

# env/venv.sh returns at once when .venv matches the interpreter, environment file and pyproject.toml,
# and rewrites $(STAMP) only when it (re)built .venv, so targets below re-run only then.
$(STAMP): FORCE
	@env/venv.sh $(VENV) "$(PYTHON)"

venv: $(STAMP) ## create .venv from environment.txt, or rebuild it when the Python or the pins changed (automatic)

# The main job is a DAG: `data` computes every dataset through the CLI (cached), then the notebooks
# only load, analyse and plot.  QUICK=1 runs the quick preset; OUT=DIR writes DIR/data, DIR/figures and
# DIR/notebooks instead of the project's folders (QUICK=1 without OUT: build/quick).
# Paths may hold spaces: recipes quote them ("$(DATA_DIR)"), and the file names make itself compares
# (targets, prerequisites) use the escaped form `esc` gives ("my\ dir/q/data"), as make requires.
QUICK ?=
OUT ?=
JOBS ?= 2
ifneq ($(findstring :,$(OUT))$(findstring #,$(OUT)),)
$(error OUT must not contain ':' or '#' (make cannot name such files); got "$(OUT)")
endif
space := $(subst ,, )
esc = $(subst $(space),\$(space),$(1))
ROOT_OUT := $(or $(OUT),$(if $(QUICK),build/quick))
DATA_DIR := $(if $(ROOT_OUT),$(ROOT_OUT)/data,data)
FIG_DIR := $(if $(ROOT_OUT),$(ROOT_OUT)/figures,figures)
FLAGS := $(if $(QUICK),--quick) $(if $(OUT),--out "$(OUT)")

data: $(ENV) ## compute every dataset the notebooks read (python -m bbn data), cached: only what changed runs
	$(PY) -m bbn data $(if $(QUICK),--quick) --out "$(DATA_DIR)" --jobs $(JOBS)

NOTEBOOKS := $(sort $(wildcard notebooks/[0-9][0-9]_*.ipynb))
EXECUTED := $(if $(ROOT_OUT),$(ROOT_OUT)/.notebooks.executed,build/notebooks.executed)

figures: data ## the main job: make data, then execute notebooks/NN_*.ipynb (figures/, paper/ tables)
	@$(MAKE) --no-print-directory notebooks

.PHONY: notebooks
notebooks: $(call esc,$(EXECUTED))

# Only the notebooks that changed run again; all of them when src/, the environment, the data (the manifest
# that `bbn data` rewrites when a data file changed) or the figures changed (a deleted figure changes its
# directory).  bbn.report.notebooks prints each wall time and the total.
$(call esc,$(EXECUTED)): $(ENV) $(NOTEBOOKS) $(wildcard src/bbn/*.py src/bbn/*/*.py) $(call esc,$(DATA_DIR))/.manifest \
		$(call esc,$(wildcard $(call esc,$(FIG_DIR))/))
	$(PY) -m bbn.report.notebooks $(FLAGS) --jobs $(JOBS) $(if $(filter-out $(NOTEBOOKS),$?),$(NOTEBOOKS),$(filter $(NOTEBOOKS),$?))
	@mkdir -p "$$(dirname "$@")" && touch "$@"

$(call esc,$(DATA_DIR))/.manifest: $(ENV)
	$(PY) -m bbn data $(if $(QUICK),--quick) --out "$(DATA_DIR)" --jobs $(JOBS)

# The reproduction check: everything `make figures` makes, regenerated into VERIFY_OUT (its OUT=DIR
# layout: never the committed data/, figures/ or paper/), then compared with the committed results by
# the rule of bbn.report.compare: one verdict line per result, exit status 0 only when all agree.
VERIFY_OUT ?= build/verify
verify: ## regenerate everything into build/verify (VERIFY_OUT=DIR) and compare it with the committed results
	@if [[ -z "$(strip $(VERIFY_OUT))" || "$$(realpath -m "$(VERIFY_OUT)")" == "$$(realpath .)" ]]; then \
		echo "VERIFY_OUT must name a scratch folder, not the repository" >&2; exit 2; fi
	@$(MAKE) --no-print-directory figures OUT="$(VERIFY_OUT)" QUICK=
	$(PY) -m bbn.report.verify --compare . "$(VERIFY_OUT)"

# The suite runs on TEST_JOBS pytest-xdist workers (auto: one per core), a test module per worker
# (its module-scoped fixtures, such as the quick `make figures`, are built once).  TEST_JOBS=0: serial.
# The `cluster` extra (env/cluster.txt, for tests/analysis/test_cluster.py) goes into .venv first, once:
# again only when its pins changed or .venv was rebuilt (NO_VENV: the interpreter is left as it is).
TEST_JOBS ?= auto
test: $(ENV) ## run the test suite (unit, property, CLI, doctests, quick notebooks); QUICK=1: the quick selection
	@[[ -n "$(NO_VENV)" || $(VENV)/.bbn-cluster -nt env/cluster.txt ]] || { echo "installing the cluster extra (env/cluster.txt) into $(VENV)"; \
		$(PY) -m pip install --quiet --disable-pip-version-check -r env/cluster.txt && touch $(VENV)/.bbn-cluster; }
	$(PY) -m pytest $(if $(QUICK),$(QUICK_TESTS)) $(if $(filter 0,$(TEST_JOBS)),-p no:xdist,-n $(TEST_JOBS) --dist loadscope)

bench: $(ENV) ## print agent-steps per second of every agent and the experiments' wall time
	$(PY) -m bbn.report.bench

bench-figures: $(ENV) ## time `make figures` from an empty data/ in a scratch copy of the repository
	$(PY) -m bbn.report.bench --figures

bench-test: $(ENV) ## time `make test` on a fresh clone of the committed code, with its slowest tests
	$(PY) -m bbn.report.bench --test

test-matrix: ## the quick tests under every supported Python on PATH (3.11, 3.12, 3.13), each in build/venv-X.Y
	@env/test-matrix.sh $(QUICK_TESTS)

lab: $(STAMP) ## open Jupyter Lab on the notebooks with the project's environment
	$(PY) -m jupyter lab $(if $(filter 0,$(shell id -u)),--allow-root) notebooks/

kernel: $(STAMP) ## register .venv as the Jupyter kernel "bbn" (for VS Code or a Jupyter of your own)
	$(PY) -m ipykernel install --user --name bbn --display-name "Python (bbn .venv)"

clean-data: ## delete every generated data file (make figures computes them again; data/external stays)
	find data -mindepth 1 -maxdepth 1 ! -name external ! -name .gitkeep -exec rm -rf {} +

clean: ## delete the virtual environments and the bootstrapped uv
	rm -rf $(VENV) build/uv build/venv-3.*

FORCE:
