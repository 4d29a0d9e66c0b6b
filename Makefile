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

.PHONY: all venv device test test-full run twin-run bench bench-sim deploy firmware clean device-qemu browser-deps

all: test

$(STAMP): pyproject.toml
	@echo "set-up: the project's virtual environment in $(VENV) (once; again when pyproject.toml changes)"
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@echo "set-up: installing the project and its dependencies (pyproject.toml [test]) from the package index, 1-3 min"
	@$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	@touch $(STAMP)
	@echo "set-up: done"

venv: $(STAMP)

## The device-like interpreter: MicroPython 1.25 unix port, 32-bit, float32, REPR_C, the real
## ulab 6.5.3 (build/micropython/micropython), the same with the flight code frozen in
## (micropython-frozen) and mpy-cross; boards/micropython/README.md.  Incremental (a few s when built).
device:
	PYTHON=$(PYTHON) bash boards/micropython/build.sh build/micropython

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
test: $(STAMP) device device-qemu testbed-fw browser-deps
	$(PY) -m pytest -q -n 2 tests

test-full: $(STAMP) device device-qemu testbed-fw browser-deps
	ADCS_FULL=1 $(PY) -m pytest -q -n 2 tests

## The main job: a software-in-the-loop mission flown by the unchanged flight
## code on the desktop twin against the truth simulator.
run: $(STAMP)
	@$(ADCS) mission --seed $(SEED) --out out/mission; rc=$$?; \
	  if test $$rc -ne 2 && test -f out/mission/summary.json; then $(ADCS) report out/mission; fi; exit $$rc

## Run a flight-style script on the twin, as `micropython file.py` would on a board.
twin-run: $(STAMP)
	@test -n "$(FILE)" || (echo "usage: make twin-run FILE=path/to/script.py" >&2; exit 2)
	$(PY) -m boards.twin.run $(FILE)

## Benchmarks (figures, not tests).
bench: $(STAMP) device device-qemu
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

## HITL testbed: the Arduino Uno firmware (avr-gcc + avr-libc, no Arduino core)
## and the simavr harness that runs it with the light box's I2C parts modelled.
## Installs Debian's toolchain when it is missing (root, or sudo).
TB_DIR   := boards/testbed
TB_BUILD := build/testbed
TB_FW_SRC := $(wildcard $(TB_DIR)/firmware/*.c) $(wildcard $(TB_DIR)/firmware/*.h)
TB_MCU   := atmega328p
TB_CFLAGS := -mmcu=$(TB_MCU) -DF_CPU=16000000UL -Os -std=gnu99 -Wall -Wextra -Werror \
	-ffunction-sections -fdata-sections -Wl,--gc-sections
TB_APT   := gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config gcc make
SUDO     := $(shell test "$$(id -u)" = 0 || echo sudo)

.PHONY: testbed-fw testbed-toolchain flash-testbed

testbed-toolchain:
	@if ! command -v avr-gcc >/dev/null || ! test -f /usr/lib/avr/include/avr/io.h \
	    || ! test -f /usr/include/simavr/sim_avr.h || ! test -f /usr/include/libelf.h \
	    || ! command -v pkg-config >/dev/null; then \
	  echo "testbed: installing $(TB_APT) from Debian"; \
	  $(SUDO) apt-get install -y -qq $(TB_APT) >/dev/null 2>&1 \
	  || { $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq $(TB_APT); }; \
	fi

$(TB_BUILD)/testbed.elf: $(TB_FW_SRC) | testbed-toolchain
	@mkdir -p $(TB_BUILD)
	avr-gcc $(TB_CFLAGS) -o $@ $(filter %.c,$(TB_FW_SRC))
	avr-size -C --mcu=$(TB_MCU) $@ | grep -E "Program|Data"

$(TB_BUILD)/testbed.hex: $(TB_BUILD)/testbed.elf
	avr-objcopy -O ihex -R .eeprom $< $@

$(TB_BUILD)/testbed_sim: $(TB_DIR)/sim/testbed_sim.c | testbed-toolchain
	@mkdir -p $(TB_BUILD)
	cc -O2 -std=gnu99 -Wall -Wextra -Wno-unused-parameter -o $@ $< $$(pkg-config --cflags simavr) \
	  -lsimavr -lelf -lutil -lm

testbed-fw: $(TB_BUILD)/testbed.elf $(TB_BUILD)/testbed.hex $(TB_BUILD)/testbed_sim

## Flash a real Uno (optiboot at 115200): make flash-testbed PORT=/dev/ttyACM0
flash-testbed: $(TB_BUILD)/testbed.hex
	@test -n "$(PORT)" || (echo "usage: make flash-testbed PORT=/dev/ttyACM0" >&2; exit 2)
	@command -v avrdude >/dev/null || $(SUDO) apt-get install -y -qq avrdude
	avrdude -p m328p -c arduino -P "$(PORT)" -b 115200 -D -U flash:w:$<:i

## The headless browser the report test (tests/ground/test_report.py) loads `adcs report` pages
## in: Debian's chromium and chromium-driver (driven by selenium from the test extras).
## Installs them when missing (root, or sudo).
BROWSER_APT := chromium chromium-driver

browser-deps:
	@if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then \
	  echo "report test: installing $(BROWSER_APT) from Debian"; \
	  $(SUDO) apt-get install -y -qq $(BROWSER_APT) >/dev/null 2>&1 \
	  || { $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq $(BROWSER_APT); }; \
	fi
