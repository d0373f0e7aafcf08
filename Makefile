# Two commands for a new user: `make sim` (the main job) and `make test` (the suite).
# Each creates .venv when it is missing and installs the pinned dependencies.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
REQS := requirements/dev.txt requirements/workstation.txt requirements/onboard.txt \
        requirements/constraints.txt setup.cfg

.PHONY: sim test lint bench constraints clean

$(STAMP): $(REQS)
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python 3.11+ is required, found " + sys.version.split()[0])'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c requirements/constraints.txt -r requirements/dev.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

sim: $(STAMP)
	$(VENV)/bin/blimp-snn sim

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/run.py

# Re-resolve the pins after editing requirements/*.txt (writes requirements/constraints.txt).
constraints:
	rm -rf /tmp/blimp-snn-constraints-venv
	$(PYTHON) -m venv /tmp/blimp-snn-constraints-venv
	/tmp/blimp-snn-constraints-venv/bin/pip install --quiet -r requirements/dev.txt
	( echo "# Exact versions of the whole resolved set (pip freeze of requirements/dev.txt),"; \
	  echo "# so every .venv, CI's included, gets the same packages. Regenerate with 'make constraints'."; \
	  /tmp/blimp-snn-constraints-venv/bin/pip freeze | sed 's/^torch==\([0-9.]*\)+cpu/torch==\1/' ) \
	  > requirements/constraints.txt

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
