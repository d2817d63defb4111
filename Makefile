# kinecal: every target installs what it needs into $(VENV) first (a fresh machine needs only
# python3 >= 3.11 with venv, and make).
VENV ?= .venv
BIN := $(VENV)/bin
PYTEST_ARGS ?=

.PHONY: install serve robots test lint test-tools clean

# Two sets: the runtime (what the service and its distributed runner need, for `make serve`)
# and the development set on top of it (test and lint tools, every extra, for `make test`).
RUNTIME := $(BIN)/.installed-runtime
DEV := $(BIN)/.installed-dev

$(RUNTIME): pyproject.toml
	python3 -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[distributed]'
	touch $@

$(DEV): $(RUNTIME)
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

install: $(DEV)

serve: $(RUNTIME)
	$(BIN)/kinecal serve

robots: $(RUNTIME)
	$(BIN)/kinecal robots
	$(BIN)/kinecal robot show space-manipulator

lint: $(DEV)
	$(BIN)/ruff check service tests bench
	$(BIN)/ruff format --check service tests bench
	$(BIN)/mypy

# tools the tests drive as a person would: headless Chromium (report test), curl and jq (the
# README walkthrough). Debian's packages, installed with apt when missing; nothing downloads a
# browser of its own.
TEST_TOOLS := chromium curl jq
test-tools:
	@missing=""; for t in $(TEST_TOOLS); do command -v $$t >/dev/null 2>&1 || missing="$$missing $$t"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	fi

# The suite runs as three pytest processes side by side: the API server tests, the Celery fleet
# tests (PostgreSQL, Redis, worker processes) and the rest (the numerical core, the CLI, the
# report, the local job runner, the store on its own PostgreSQL schemas). They share no
# database, schema, queue or port; the server and fleet tests mostly wait on processes, the
# rest keeps a core busy. The fleet's and the rest's output follow the API tests'; the target
# fails when any fails. With PYTEST_ARGS one pytest runs with those arguments instead (e.g.
# PYTEST_ARGS="tests/calib -x").
API_TESTS := tests/api
FLEET_TESTS := tests/distributed

test: lint test-tools
	@if [ -n "$(PYTEST_ARGS)" ]; then $(BIN)/pytest $(PYTEST_ARGS); exit $$?; fi; \
	rest_log=$$(mktemp); fleet_log=$$(mktemp); \
	$(BIN)/pytest -p no:cacheprovider --ignore=$(API_TESTS) --ignore=$(FLEET_TESTS) tests \
	  > $$rest_log 2>&1 & rest=$$!; \
	$(BIN)/pytest -p no:cacheprovider $(FLEET_TESTS) > $$fleet_log 2>&1 & fleet=$$!; \
	$(BIN)/pytest $(API_TESTS); api_rc=$$?; \
	wait $$fleet; fleet_rc=$$?; wait $$rest; rest_rc=$$?; \
	echo "== the Celery fleet tests (run beside): exit $$fleet_rc"; cat $$fleet_log; \
	echo "== the rest of the suite (run beside): exit $$rest_rc"; cat $$rest_log; \
	rm -f $$rest_log $$fleet_log; \
	[ $$api_rc -eq 0 ] && [ $$fleet_rc -eq 0 ] && [ $$rest_rc -eq 0 ]

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
