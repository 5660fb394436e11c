# Two set-up-free entry points: `make demo` and `make test`. Both create (or reuse) .venv and install
# the exact pins of requirements.txt plus this package (editable) before running anything.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Test worker processes (pytest-xdist). Most tests wait on subprocesses, DDS or simulated time, so two
# workers keep a 2-core machine busy; each worker gets its own ROS domain ids (test/conftest.py).
TEST_JOBS ?= 2

.PHONY: venv demo test test-fast bench study clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip==25.3
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	@# numba compiles at first use; fill its on-disk cache now rather than inside a first run
	$(VENV)/bin/jackknife warmup
	@touch $@

demo: $(STAMP)
	$(VENV)/bin/jackknife demo

test: $(STAMP)
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_PYTHON_CHECK_FIELDS=1 $(PY) -m pytest -q -n $(TEST_JOBS) test

test-fast: $(STAMP)
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_PYTHON_CHECK_FIELDS=1 $(PY) -m pytest -q -n $(TEST_JOBS) -m "not slow" test

bench: $(STAMP)
	$(PY) bench/run_all.py

# Regenerates docs/brakes.md, docs/results.md, docs/detection.md, docs/mitigation.md and their figures.
study: $(STAMP)
	$(VENV)/bin/jackknife brake-report --out docs
	$(VENV)/bin/jackknife study brake-in-turn --out docs --jobs 2 --no-run-figures
	$(VENV)/bin/jackknife study detection --out docs --jobs 2 --train-runs 200 --test-runs 700
	$(VENV)/bin/jackknife study mitigation --out docs --jobs 2 --train-runs 160 --test-runs 80
	$(PY) docs/gen_readme_results.py

clean:
	rm -rf build install log .pytest_cache
