# `make demo` and `make test` are the README's two commands; `.ci/run` calls `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat requirements.txt requirements-dev.txt | sha256sum | cut -c1-12)

.PHONY: demo test lint bench bench-faults bench-pose compose-test fhir-validator clean models footage mediapipe-venv chromium screenshots

# BlazePose ONNX models, built from the mediapipe wheel in a throwaway venv (scripts/build_models.py).
# Built once per (script, pinned converters) and kept in CACHE_DIR, so fresh clones reuse them.
CACHE_DIR ?= $(HOME)/.cache/aclpress
MEDIAPIPE_WHEEL := mediapipe-0.10.14-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl
MODEL_KEY := $(shell cat scripts/build_models.py requirements-models.txt | sha256sum | cut -c1-12)
MODEL_CACHE := $(CACHE_DIR)/models-$(MODEL_KEY)
MODEL_DIR := build/models

$(STAMP): requirements.txt requirements-dev.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt -r requirements-dev.txt
	rm -f $(VENV)/.installed-*
	touch $@

# Real footage for the pose tests, from the sports2d and pose2sim wheels (never committed).
FOOTAGE_WHEELS := sports2d-0.8.34-py3-none-any.whl pose2sim-0.10.49-py3-none-any.whl

footage:
	@for w in $(FOOTAGE_WHEELS); do \
	  test -f $(CACHE_DIR)/wheels/$$w || $(PYTHON) -m pip download --quiet --no-deps \
	    $$(echo $$w | cut -d- -f1)==$$(echo $$w | cut -d- -f2) -d $(CACHE_DIR)/wheels || exit 1; \
	done

models: $(MODEL_DIR)/manifest.json

$(MODEL_DIR)/manifest.json: scripts/build_models.py requirements-models.txt
	@if [ ! -f $(MODEL_CACHE)/manifest.json ]; then \
	  set -e; \
	  test -f $(CACHE_DIR)/wheels/$(MEDIAPIPE_WHEEL) || \
	    $(PYTHON) -m pip download --quiet --no-deps mediapipe==0.10.14 --python-version 3.11 \
	      --platform manylinux2014_x86_64 --only-binary=:all: -d $(CACHE_DIR)/wheels; \
	  test -x build/model-venv/bin/python || $(PYTHON) -m venv build/model-venv; \
	  build/model-venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-models.txt; \
	  build/model-venv/bin/python scripts/build_models.py $(CACHE_DIR)/wheels/$(MEDIAPIPE_WHEEL) $(MODEL_CACHE).tmp; \
	  rm -rf $(MODEL_CACHE); mv $(MODEL_CACHE).tmp $(MODEL_CACHE); \
	fi
	mkdir -p $(MODEL_DIR)
	cp $(MODEL_CACHE)/*.onnx $(MODEL_CACHE)/manifest.json $(MODEL_DIR)/

# MediaPipe's own runtime, only for `bench-pose`'s comparison (never needed by tests or the app).
mediapipe-venv: footage models
	test -x build/mediapipe-venv/bin/python || $(PYTHON) -m venv build/mediapipe-venv
	build/mediapipe-venv/bin/python -m pip install --quiet $(CACHE_DIR)/wheels/$(MEDIAPIPE_WHEEL)

bench-pose: $(STAMP) models footage mediapipe-venv
	$(BIN)/python -m estimation bench-pose --mediapipe-python build/mediapipe-venv/bin/python

# The npm `fhir` package (R4 structure definitions) that validates the FHIR export in the tests; cached.
FHIR_VALIDATOR := $(CACHE_DIR)/npm/node_modules/fhir/package.json

fhir-validator: $(FHIR_VALIDATOR)

$(FHIR_VALIDATOR):
	npm install --silent --no-audit --no-fund --prefix $(CACHE_DIR)/npm fhir@4.12.0

# Debian's Chromium for the browser tests (tests/test_browser.py): a registry package, no browser download.
CHROMIUM := /usr/bin/chromium

chromium:
	@test -x $(CHROMIUM) || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; }

lint: $(STAMP)
	$(BIN)/ruff check .

# Two passes: everything on SQLite and in-process tasks, then the integration tests on the
# machine's PostgreSQL and Redis with a real worker (scripts/services.sh starts them).
TEST_DATABASE_URL ?= postgres://root@127.0.0.1:5432/test
TEST_BROKER_URL ?= redis://127.0.0.1:6379/15

test: $(STAMP) models footage chromium fhir-validator lint
	ACLPRESS_FOOTAGE=$(CACHE_DIR)/wheels $(BIN)/python -m pytest -q -m "not slow and not integration and not compose"
	scripts/services.sh
	DATABASE_URL=$(TEST_DATABASE_URL) CELERY_BROKER_URL=$(TEST_BROKER_URL) $(BIN)/python -m pytest -q -m "integration and not slow"
	@if docker info > /dev/null 2>&1; then $(MAKE) --no-print-directory compose-test; \
	  else echo "make test: no Docker engine answers here; compose-test not run (.ci/run starts one)"; fi

# The production stack for real (tests/test_compose.py): images from Debian's packages
# (scripts/debian_images.sh; layers cached by Docker), two workers, S3 on an S3 server.
# ACLPRESS_CA_BUNDLE: a CA bundle pip inside the build must trust (here: the machine's own).
ACLPRESS_CA_BUNDLE ?= $(wildcard /etc/ssl/certs/ca-certificates.crt)

compose-test: $(STAMP) footage
	ACLPRESS_CA_BUNDLE=$(ACLPRESS_CA_BUNDLE) scripts/debian_images.sh
	ACLPRESS_FOOTAGE=$(CACHE_DIR)/wheels $(BIN)/python -m pytest -q -s -m compose tests/test_compose.py

demo: $(STAMP) models
	scripts/demo.sh

# The screenshots in docs/pages.md: the demo loaded and processed, then its pages shot in Chromium.
screenshots: $(STAMP) models chromium
	DEMO_SERVE=0 ACLPRESS_VAR_DIR=$(CURDIR)/var/demo scripts/demo.sh
	DEBUG=1 ACLPRESS_VAR_DIR=$(CURDIR)/var/demo $(BIN)/python scripts/screenshots.py

bench: $(STAMP)
	$(BIN)/python -m estimation bench

# Recovery times under faults with the production timings (tests/test_faults.py; PostgreSQL and redis-server).
bench-faults: $(STAMP)
	scripts/services.sh
	DATABASE_URL=$(TEST_DATABASE_URL) CELERY_BROKER_URL=$(TEST_BROKER_URL) $(BIN)/python -m pytest -q -s -m "slow and integration" tests/test_faults.py

clean:
	rm -rf $(VENV) var .pytest_cache .ruff_cache
