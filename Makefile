# `make demo` and `make test` are the README's two commands; `.ci/run` calls `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat requirements.txt requirements-dev.txt | sha256sum | cut -c1-12)

.PHONY: demo test lint bench clean

$(STAMP): requirements.txt requirements-dev.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt -r requirements-dev.txt
	rm -f $(VENV)/.installed-*
	touch $@

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -m "not slow"

demo: $(STAMP)
	rm -rf var/demo-cohort
	$(BIN)/python -m estimation synth var/demo-cohort --seed 7 --small
	@echo "== paper method =="
	$(BIN)/python -m estimation cohort var/demo-cohort --method paper
	@echo "== default method =="
	$(BIN)/python -m estimation cohort var/demo-cohort --method default
	@echo "One trial's result document: $(BIN)/python -m estimation run var/demo-cohort/P01/week01/left_50 --json"

bench: $(STAMP)
	$(BIN)/python -m estimation bench

clean:
	rm -rf $(VENV) var .pytest_cache .ruff_cache
