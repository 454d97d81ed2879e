# The README's two commands are `make study` and `make test`; each sets up what it needs.
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.setup-done
PRESET ?= quick

.PHONY: setup study full test test-fast docs bench clean

$(STAMP): pyproject.toml scripts/setup.sh
	./scripts/setup.sh
	touch $@

setup: $(STAMP)

## The main job on the built-in default study: renders, model, calibration, report.
study: $(STAMP)
	$(BIN)/hazestudy run --preset $(PRESET)

full: $(STAMP)
	$(BIN)/hazestudy run --preset full

## The test suite (CI runs exactly this through .ci/run).
test: $(STAMP)
	$(BIN)/python -m pytest -q

## The fast loop for development: everything but the tests marked slow (target: under 3 min on 2 cores).
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

## Rewrite docs/DESIGN.md's layout table from the modules' docstrings.
docs: $(STAMP)
	$(BIN)/python scripts/layout.py

bench: $(STAMP)
	$(BIN)/hazestudy bench all

clean:
	rm -rf results/renders results/model results/cache
