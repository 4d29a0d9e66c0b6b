# PyCubed ADCS: the two commands are `make run` (software-in-the-loop mission on
# the desktop twin) and `make test` (the whole test suite). Both create or reuse
# the repo's virtual environment first.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
ADCS   := $(VENV)/bin/adcs
STAMP  := $(VENV)/.installed
SEED   ?= 1
FILE   ?=

.PHONY: all venv device test test-full run twin-run bench bench-sim deploy clean

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

## The device-like interpreter: MicroPython 1.25 unix port, 32-bit, float32, REPR_C, the real
## ulab 6.5.3 (build/micropython/micropython), the same with the flight code frozen in
## (micropython-frozen) and mpy-cross; boards/micropython/README.md.  Incremental (a few s when built).
device:
	PYTHON=$(PYTHON) bash boards/micropython/build.sh build/micropython

## The test suite (what CI runs). Slow Monte Carlo checks run in a reduced form
## unless ADCS_FULL=1.
test: $(STAMP) device
	$(PY) -m pytest -q -n 2 tests

test-full: $(STAMP) device
	ADCS_FULL=1 $(PY) -m pytest -q -n 2 tests

## The main job: a software-in-the-loop mission flown by the unchanged flight
## code on the desktop twin against the truth simulator.
run: $(STAMP)
	$(ADCS) mission --seed $(SEED) --out out/mission

## Run a flight-style script on the twin, as `micropython file.py` would on a board.
twin-run: $(STAMP)
	@test -n "$(FILE)" || (echo "usage: make twin-run FILE=path/to/script.py" >&2; exit 2)
	$(PY) -m boards.twin.run $(FILE)

## Benchmarks (figures, not tests).
bench: $(STAMP) device
	$(ADCS) bench

bench-sim: $(STAMP)
	$(ADCS) bench-sim

## Copy the flight software to a mounted CIRCUITPY drive: make deploy DRIVE=/media/$$USER/CIRCUITPY
deploy: $(STAMP)
	$(ADCS) deploy --drive "$(DRIVE)"

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
