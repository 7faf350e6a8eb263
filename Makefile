# hipose-bop — every target sets up what it needs first (virtual environment, system EGL libraries).
VENV ?= .venv
PY := $(VENV)/bin/python
CLI := $(VENV)/bin/hipose-bop
STAMP := $(VENV)/.hipose-bop-installed
DATASETS ?= datasets
RESULTS ?= results
REPORTS ?= reports

export PYOPENGL_PLATFORM ?= egl
export HF_HUB_OFFLINE ?= 1
export PYTHONUNBUFFERED ?= 1

.PHONY: install lock test test-slow lint demo demo-data reproduce-tables bench clean-demo

# constraints.txt pins every package (docs/install.md §2.1): a changed pin reinstalls.
$(STAMP): pyproject.toml constraints.txt scripts/setup_env.sh
	bash scripts/setup_env.sh $(VENV)
	@touch $@

install: $(STAMP)

## Re-resolve pyproject.toml's version ranges in a fresh environment and rewrite constraints.txt
## (then `make test` reinstalls with the new pins and checks them).
lock:
	bash scripts/refresh_constraints.sh

## Tests: the default suite (slow end-to-end checks excluded, one real end-to-end smoke test included)
test: install
	$(PY) -m pytest -q

test-slow: install
	$(PY) -m pytest -q -m slow

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

## The embedded demo, end to end: dataset, encoding, training, detections, prediction, every solver,
## BOP evaluation, tables.
demo: install
	$(CLI) demo --datasets-root $(DATASETS) --results $(RESULTS)/demo --reports $(REPORTS)

demo-data: install
	$(CLI) make-demo --datasets-root $(DATASETS)

## Every table and figure of the paper into reports/ (demo mode unless real data is configured).
reproduce-tables: install
	$(CLI) reproduce-tables --runs hipose_bop/configs/runs.yaml --datasets-root $(DATASETS) --results $(RESULTS) --reports $(REPORTS)

## Benchmarks run as modules of the benchmarks/ package, from the repository root (benchmarks/README.md).
bench: install
	@for script in benchmarks/bench_*.py; do module=$$(basename $$script .py); \
		case $$module in bench_training_study) continue;; esac; \
		echo "== benchmarks.$$module"; $(PY) -m benchmarks.$$module || exit 1; done

clean-demo:
	rm -rf $(DATASETS)/demo $(RESULTS)/demo
