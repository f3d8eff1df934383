# fgnav: `make demo` and `make test` set everything up on a fresh machine (venv, packages, system library).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.fgnav-installed

.PHONY: setup demo test test-fast lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	./tools/ensure-system-deps.sh
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,test]'
	touch $@

setup: $(STAMP)

demo: setup
	$(BIN)/fgnav demo --out out/demo

# two workers (the machine's two cores), one test file per worker so module fixtures are built once
test: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# the fast tier: everything but the tests marked slow (@pytest.mark.slow), for the edit-test loop
test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow" -n 2 --dist loadfile

lint: setup
	$(BIN)/python -m ruff check fgnav tests tools

bench: setup
	$(BIN)/python tools/bench/offline_scaling.py

clean:
	rm -rf out .pytest_cache
