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

# The suite runs as two pytest processes side by side: the service tests (API servers, then the
# Celery fleet on PostgreSQL and Redis, which runs last and so mostly alone) and the rest (the
# numerical core, the CLI, the report, the local job runner, the store on its own PostgreSQL
# schemas). Each keeps about one core busy, and they share no database, schema, queue or port.
# The rest's output is printed after the service tests'; the target fails when either fails.
# With PYTEST_ARGS one pytest runs with those arguments instead (e.g. PYTEST_ARGS="tests/calib
# -x").
SERVICE_TESTS := tests/api tests/distributed

test: lint test-tools
	@if [ -n "$(PYTEST_ARGS)" ]; then $(BIN)/pytest $(PYTEST_ARGS); exit $$?; fi; \
	log=$$(mktemp); \
	$(BIN)/pytest -p no:cacheprovider $(addprefix --ignore=,$(SERVICE_TESTS)) tests \
	  > $$log 2>&1 & rest=$$!; \
	$(BIN)/pytest $(SERVICE_TESTS); service=$$?; \
	wait $$rest; rest_rc=$$?; \
	echo "== the rest of the suite (run beside the service tests): exit $$rest_rc"; \
	cat $$log; rm -f $$log; \
	[ $$service -eq 0 ] && [ $$rest_rc -eq 0 ]

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
