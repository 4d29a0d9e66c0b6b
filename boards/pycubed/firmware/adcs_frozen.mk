# Appended to a copy of CircuitPython's ports/atmel-samd/boards/pycubed/mpconfigboard.mk
# by build.sh (board pycubed_adcs).  Freezes the flight code into the firmware, so its
# bytecode and qstrs live in flash: the import leaves ~21 KiB resident in the heap
# instead of ~134 KiB (boards/twin/README.md, import heap).  The frozen code costs
# ~107 KB of the 488 KiB firmware region; the stock pycubed build leaves 72 KB free,
# so CircuitPython modules the flight code never imports are turned off
# (tests/test_firmware_overlay.py checks the flight code imports none of them).
# Measured on CircuitPython 10.2.1, GCC 14.2: 447,256 B used, 52,456 B free.
USB_PRODUCT = "PyCubed ADCS"

# ADCS_FROZEN_DIR: the staged adcs package + PyCubed drivers + adcs_main (python -m ground.firmware_stage)
FROZEN_MPY_DIRS += $(ADCS_FROZEN_DIR)

# hashlib for the telecommand MAC (adcs/sha256.py uses hashlib.new("sha256") when present; without
# it, its pure-Python SHA-256: 1.7 M instructions per HMAC instead of ~42 k, bench_telecommand).
# Port-independent in CircuitPython 10.2.1: shared-module/hashlib over mbedtls' sha1/sha256/sha512
# (py/circuitpy_defns.mk builds them alone, CIRCUITPY_HASHLIB_MBEDTLS_ONLY, as the SAMD51 has no
# ssl); no atmel-samd board turns it on upstream and this image has not been built with it yet:
# its flash cost is to be measured with build.sh (README.md).
CIRCUITPY_HASHLIB = 1

# audio/synth stack (alone enough to fit: 19 KB free)
CIRCUITPY_AUDIOCORE = 0
CIRCUITPY_AUDIOIO = 0
CIRCUITPY_AUDIOMIXER = 0
CIRCUITPY_AUDIOMP3 = 0
CIRCUITPY_SYNTHIO = 0
# other I/O and library modules (41 KB free after these)
CIRCUITPY_MSGPACK = 0
CIRCUITPY_FLOPPYIO = 0
CIRCUITPY_AESIO = 0
CIRCUITPY_COUNTIO = 0
CIRCUITPY_FREQUENCYIO = 0
CIRCUITPY_I2CTARGET = 0
CIRCUITPY_SPITARGET = 0
CIRCUITPY_ONEWIREIO = 0
CIRCUITPY_RAINBOWIO = 0
CIRCUITPY_ROTARYIO = 0
CIRCUITPY_TOUCHIO = 0
CIRCUITPY_BITBANGIO = 0
CIRCUITPY_USB_MIDI = 0
# (52 KB free after these)
CIRCUITPY_PULSEIO = 0
CIRCUITPY_USB_HID = 0
CIRCUITPY_ZLIB = 0
