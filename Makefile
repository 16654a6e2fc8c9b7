# Two commands from a fresh clone: `make demo` (set up, run the main job small) and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.morphdistill-installed

.PHONY: setup demo test test-full lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/build-evogym scripts/install-chromium
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip "setuptools<81" wheel
	# The CPU wheel: an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev,rl]"
	scripts/build-evogym $(PY)
	# Chromium for the report's browser test (apt-get as root; otherwise a hint, never a failure).
	scripts/install-chromium
	touch $(STAMP)

demo: $(STAMP)
	scripts/demo

test: $(STAMP)
	$(PY) -m pytest

test-full: $(STAMP)  # the full-budget checks the default run leaves out (marker `full`)
	$(PY) -m pytest -m full

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

bench: $(STAMP)  # make bench ARGS="--repeat 3" runs each script three times
	$(PY) benchmarks/table.py $(ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
