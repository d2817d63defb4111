# kinecal: every target installs what it needs into $(VENV) first (a fresh machine needs only
# python3 >= 3.11 with venv, and make).
VENV ?= .venv
BIN := $(VENV)/bin
PYTEST_ARGS ?=

.PHONY: install serve robots test lint openapi bench clean

$(BIN)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

install: $(BIN)/.installed

serve: $(BIN)/.installed
	$(BIN)/kinecal serve

robots: $(BIN)/.installed
	$(BIN)/kinecal robots
	$(BIN)/kinecal robot show space-manipulator

lint: $(BIN)/.installed
	$(BIN)/ruff check service tests bench
	$(BIN)/ruff format --check service tests bench
	$(BIN)/mypy

test: lint
	$(BIN)/pytest $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
