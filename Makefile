# Every target builds .venv from nothing on a fresh machine (PyPI only).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
UV     := $(VENV)/bin/uv
UNUSED_DIALECTS := pymavlink/dialects/v[12]0/(?!(common|ardupilotmega|minimal|standard|__init__)\.py)
# pytest-xdist workers: lockstep flights repeat bit for bit whatever the load (docs/lockstep.md), so two at once
TEST_WORKERS ?= 2
# worksteal: an idle worker takes tests queued for the other (the flights' lengths differ by 100x); measured on a
# fresh clone, quiet machine: 315 s of pytest against 343 s with the default "load" distribution
TEST_DIST ?= worksteal

.PHONY: venv test lint demo bench faults realworld sitl clean

venv: $(STAMP)

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	@# uv (from PyPI) resolves and installs the same releases as pip in 3 s against pip's 11 s on the 2-core
	@# machine, fresh caches both; it replaces the pip upgrade, which took as long as installing uv
	$(PY) -m pip install --quiet --disable-pip-version-check uv
	$(UV) pip install --python $(PY) --quiet -e ".[mavsdk,plot,test,dev,sweep,zenoh]"
	@# MAVProxy for the headless ground-station test: its wheel would pull vtk/opencv, so its small needs only.
	$(UV) pip install --python $(PY) --quiet --no-deps "mavproxy>=1.8.70" pynmeagps defusedxml
	@# Byte-compile on every core once, rather than lazily in ~170 test processes at once. pymavlink's other
	@# dialects are 40 MB of generated source that nothing here imports (3.0 s of the 11 s): only common and
	@# ardupilotmega (the app's two; mavutil's, v1 unless MAVLINK20 is set) and minimal, standard are compiled.
	$(PY) -m compileall -q -j 0 -x '$(UNUSED_DIALECTS)' $(VENV)/lib > /dev/null
	touch $(STAMP)

lint: $(STAMP)
	RUFF_CACHE_DIR=out/.ruff_cache $(VENV)/bin/ruff check offboard sim tests bench

# Every cell of the fault matrix is a test of this run; their measured outcomes go to out/faults.md, which fails the
# run if a cell has no result (make faults is the one that updates docs/faults.md). The run writes in the tree only
# under out/ (and Python's __pycache__): hypothesis's database and ruff's cache there too, no pytest cache (unread).
test: $(STAMP) lint
	@mkdir -p out; rm -rf out/faults
	@# the lockstep pool on TEST_WORKERS workers, the wall_time tests beside it (tests/suite.py)
	@FAULTS_OUT=out/faults HYPOTHESIS_PROFILE=ci HYPOTHESIS_STORAGE_DIRECTORY="$(CURDIR)/out/.hypothesis" \
	  PYTEST_ADDOPTS="-p no:cacheprovider" $(PY) -m tests.suite --workers $(TEST_WORKERS) --dist $(TEST_DIST); \
	  rc=$$?; if [ $$rc -eq 0 ]; then $(PY) -m tests.faults.report out/faults out/faults.md || rc=$$?; fi; exit $$rc

demo: $(STAMP)
	$(PY) -m offboard.cli demo --out out/demo

bench: $(STAMP)
	$(PY) bench/run.py

# The fault matrix alone: every cell (make test runs them too), its measured outcome written to docs/faults.md (the
# one target that updates it).
faults: $(STAMP)
	@mkdir -p out; rm -rf out/faults
	FAULTS_OUT=out/faults HYPOTHESIS_PROFILE=ci HYPOTHESIS_STORAGE_DIRECTORY="$(CURDIR)/out/.hypothesis" \
	  $(PY) -m pytest -q -p no:cacheprovider -n $(TEST_WORKERS) --dist $(TEST_DIST) tests/faults
	$(PY) -m tests.faults.report out/faults docs/faults.md
# issue 12's acceptance on the realistic emulator, 5 seeds per personality (long: ~80 flights); writes
# docs/realworld-figures.md
realworld: $(STAMP)
	$(PY) bench/realworld.py --seeds 5

# The app against a real PX4 SITL build (PX4_SITL=<folder with its 'px4' start script>) and the emulator's PX4 on
# the same flights, side by side (bench/sitl.py; docs/px4-zenoh.md). Real time, a few minutes; never part of make test.
sitl: $(STAMP)
	$(PY) bench/sitl.py

clean:
	rm -rf $(VENV) out .pytest_cache
