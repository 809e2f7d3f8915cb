# Every target builds .venv from nothing on a fresh machine (PyPI only).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv test lint demo bench realworld clean

venv: $(STAMP)

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[mavsdk,plot,test,dev]"
	# MAVProxy for the headless ground-station test: its wheel would pull vtk/opencv, so its small needs only.
	$(PY) -m pip install --quiet --no-deps "mavproxy>=1.8.70" pynmeagps defusedxml
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check offboard sim tests bench

test: $(STAMP) lint
	@mkdir -p out
	@t0=$$(date +%s); HYPOTHESIS_PROFILE=ci $(PY) -m pytest -q; rc=$$?; \
	  echo "$$(( $$(date +%s) - t0 )) s of pytest in the last make test" > out/make_test_wall_s; exit $$rc

demo: $(STAMP)
	$(PY) -m offboard.cli demo --out out/demo

bench: $(STAMP)
	$(PY) bench/run.py

# issue 12's acceptance on the realistic emulator, 5 seeds per personality (long: ~80 flights); writes
# docs/realworld-figures.md
realworld: $(STAMP)
	$(PY) bench/realworld.py --seeds 5

clean:
	rm -rf $(VENV) out .pytest_cache
