# The README's two commands are `make study` and `make test`; each sets up what it needs.
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.setup-done
PRESET ?= quick

.PHONY: setup study full test bench clean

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

bench: $(STAMP)
	$(BIN)/hazestudy bench all

clean:
	rm -rf results/renders results/model results/cache
