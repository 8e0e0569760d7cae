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

# Two passes: everything on SQLite and in-process tasks, then the integration tests on the
# machine's PostgreSQL and Redis with a real worker (scripts/services.sh starts them).
TEST_DATABASE_URL ?= postgres://root@127.0.0.1:5432/test
TEST_BROKER_URL ?= redis://127.0.0.1:6379/15

test: $(STAMP) lint
	$(BIN)/python -m pytest -q -m "not slow and not integration"
	DATABASE_URL=$(TEST_DATABASE_URL) CELERY_BROKER_URL=$(TEST_BROKER_URL) $(BIN)/python -m pytest -q -m integration

demo: $(STAMP)
	scripts/demo.sh

bench: $(STAMP)
	$(BIN)/python -m estimation bench

clean:
	rm -rf $(VENV) var .pytest_cache .ruff_cache
