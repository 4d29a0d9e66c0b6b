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

.PHONY: all venv test test-full run twin-run bench bench-sim deploy firmware clean

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

## The test suite (what CI runs). Slow Monte Carlo checks run in a reduced form
## unless ADCS_FULL=1.
test: $(STAMP)
	$(PY) -m pytest -q -n 2 tests

test-full: $(STAMP)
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
bench: $(STAMP)
	$(ADCS) bench

bench-sim: $(STAMP)
	$(ADCS) bench-sim

## Copy the flight software to a mounted CIRCUITPY drive: make deploy DRIVE=/media/$$USER/CIRCUITPY
deploy: $(STAMP)
	$(ADCS) deploy --drive "$(DRIVE)"

## Build the pycubed_adcs CircuitPython image (flight code frozen in) from a CircuitPython checkout:
## make firmware CP=/path/to/circuitpython  -> $(CP)/ports/atmel-samd/build-pycubed_adcs/firmware.uf2
## (requirements: boards/pycubed/firmware/README.md); then `adcs flash` that file.
firmware: $(STAMP)
	@test -n "$(CP)" || (echo "usage: make firmware CP=/path/to/circuitpython" >&2; exit 2)
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" boards/pycubed/firmware/build.sh "$(CP)"
	@echo "image: $(CP)/ports/atmel-samd/build-pycubed_adcs/firmware.uf2 (flash it with: $(ADCS) flash FILE)"

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
