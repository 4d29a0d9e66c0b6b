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

.PHONY: all venv test test-full run twin-run bench bench-sim deploy clean device-qemu

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

## The flight code on a Cortex-M4F: MicroPython v1.25.0 ports/qemu (MPS2-AN386, hard float) with
## ulab 6.5.3 and the flight code frozen in, for instruction counts under QEMU
## (boards/micropython/qemu/README.md).  Installs its Debian build dependencies when missing;
## 2-7 minutes on 2 cores the first time (1.5-2 min of CPU), a no-op when nothing changed.
QEMU_ELF  := build/qemu/firmware.elf
QEMU_DEPS := $(wildcard firmware/lib/adcs/*.py firmware/lib/adcs/*.txt boards/pycubed/*.py) \
             firmware/code.py ground/firmware_stage.py \
             $(wildcard boards/micropython/qemu/build.sh boards/micropython/qemu/mkromfs.py \
                        boards/micropython/qemu/sync_tree.py boards/micropython/qemu/py/*.py \
                        boards/micropython/qemu/MPS2_AN386/* boards/micropython/qemu/cmod/qclock/*)

device-qemu: $(QEMU_ELF)

$(QEMU_ELF): $(QEMU_DEPS)
	PYTHON=$(PYTHON) sh boards/micropython/qemu/build.sh
	touch $@

## The test suite (what CI runs). Slow Monte Carlo checks run in a reduced form
## unless ADCS_FULL=1.
test: $(STAMP) device-qemu
	$(PY) -m pytest -q -n 2 tests

test-full: $(STAMP) device-qemu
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
bench: $(STAMP) device-qemu
	$(ADCS) bench

bench-sim: $(STAMP)
	$(ADCS) bench-sim

## Copy the flight software to a mounted CIRCUITPY drive: make deploy DRIVE=/media/$$USER/CIRCUITPY
deploy: $(STAMP)
	$(ADCS) deploy --drive "$(DRIVE)"

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
