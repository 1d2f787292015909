# Quick start: `make run` and `make test`. Every target creates .venv and installs the package.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST := $(BIN)/python -m pytest -q
# The suite on both cores: one pytest worker per core, each test module on one worker
# (its module fixtures are built once).
PARALLEL := -n 2 --dist loadscope

.PHONY: run test test-fast doctest docs wheel-check bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dask,docs]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/bearingsonly run scenario4 --runs 100 --strategies mdp,greedy,dopt,perpendicular,random,fixed,oracle --filters ckf --out results/scenario4 --resume

# The whole suite (what CI runs): lint, every test including the slow ones, doctests.
test: $(STAMP) lint doctest
	$(PYTEST) $(PARALLEL) --durations=20

# Everything but the tests marked slow (closed-loop-heavy): under 3 minutes on 2 cores.
test-fast: $(STAMP) lint doctest
	$(PYTEST) $(PARALLEL) -m 'not slow and not benchmark'

# The examples in the docstrings of src/ (numpydoc "Examples" sections).
doctest: $(STAMP)
	$(PYTEST) --doctest-modules src/bearingsonly -p no:cacheprovider

# The documentation site, warnings as errors; runs the gallery examples.
docs: $(STAMP)
	$(BIN)/sphinx-build -W --keep-going -q -b html docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

# Build the wheel, install it into a fresh venv, run the CLI from it (see .ci/wheel-check).
wheel-check: $(STAMP)
	PYTHON=$(PYTHON) BUILD_PYTHON=$(BIN)/python bash .ci/wheel-check

bench: $(STAMP)
	$(BIN)/python -m benchmarks

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks docs examples

clean:
	rm -rf $(VENV) results dist docs/_build docs/auto_examples docs/api/generated
