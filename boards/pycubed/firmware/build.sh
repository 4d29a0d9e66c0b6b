#!/usr/bin/env bash
# Build the pycubed_adcs CircuitPython firmware (flight code frozen in) from a
# CircuitPython checkout whose atmel-samd port already builds BOARD=pycubed
# (its submodules fetched, arm-none-eabi-gcc >= 14 on PATH; see README.md).
#
#   boards/pycubed/firmware/build.sh /path/to/circuitpython
#
# Writes ports/atmel-samd/build-pycubed_adcs/firmware.uf2 in that checkout.
set -euo pipefail
CP=${1:?usage: build.sh /path/to/circuitpython}
HERE=$(cd "$(dirname "$0")" && pwd)
STOCK="$CP/ports/atmel-samd/boards/pycubed"
BOARD="$CP/ports/atmel-samd/boards/pycubed_adcs"
[ -f "$STOCK/mpconfigboard.mk" ] || { echo "build.sh: $STOCK/mpconfigboard.mk not found (not a CircuitPython checkout?)" >&2; exit 2; }
FROZEN="$CP/ports/atmel-samd/build-pycubed_adcs-frozen"
(cd "$HERE/../../.." && python3 -m ground.firmware_stage "$FROZEN")
rm -rf "$BOARD"
cp -r "$STOCK" "$BOARD"
# the stock board turns msgpack on; adcs_frozen.mk turns it off again
sed -i 's/^CIRCUITPY_MSGPACK = 1/# CIRCUITPY_MSGPACK = 1  (off in adcs_frozen.mk)/' "$BOARD/mpconfigboard.mk"
{ echo; echo "ADCS_FROZEN_DIR = $FROZEN"; cat "$HERE/adcs_frozen.mk"; } >> "$BOARD/mpconfigboard.mk"
# a changed module set needs a clean build (an incremental one fails to link)
rm -rf "$CP/ports/atmel-samd/build-pycubed_adcs"
make -C "$CP/ports/atmel-samd" BOARD=pycubed_adcs -j"$(nproc)"
