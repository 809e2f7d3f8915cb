# Every target builds .venv from nothing on a fresh machine (PyPI only).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# pytest-xdist workers: lockstep flights repeat bit for bit whatever the load (docs/lockstep.md), so two at once
TEST_WORKERS ?= 2

.PHONY: venv test lint demo bench faults realworld clean

venv: $(STAMP)

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[mavsdk,plot,test,dev,sweep]"
	# MAVProxy for the headless ground-station test: its wheel would pull vtk/opencv, so its small needs only.
	$(PY) -m pip install --quiet --no-deps "mavproxy>=1.8.70" pynmeagps defusedxml
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check offboard sim tests bench

test: $(STAMP) lint
	@mkdir -p out
	@t0=$$(date +%s); HYPOTHESIS_PROFILE=ci $(PY) -m pytest -q -n $(TEST_WORKERS) --durations=15; rc=$$?; \
	  echo "$$(( $$(date +%s) - t0 )) s of pytest in the last make test" > out/make_test_wall_s; exit $$rc

demo: $(STAMP)
	$(PY) -m offboard.cli demo --out out/demo

bench: $(STAMP)
	$(PY) bench/run.py

# The fault matrix: every cell (also in make test), its measured outcome written to docs/faults.md.
faults: $(STAMP)
	rm -rf out/faults
	FAULTS_OUT=out/faults HYPOTHESIS_PROFILE=ci $(PY) -m pytest -q -rxX tests/faults
	$(PY) -m tests.faults.report out/faults docs/faults.md
# issue 12's acceptance on the realistic emulator, 5 seeds per personality (long: ~80 flights); writes
# docs/realworld-figures.md
realworld: $(STAMP)
	$(PY) bench/realworld.py --seeds 5

clean:
	rm -rf $(VENV) out .pytest_cache
