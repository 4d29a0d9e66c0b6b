# Unix-port variant "adcs32f": adcs32 + the flight code frozen in.  build.sh stages the code
# with `python -m ground.firmware_stage $(ADCS_FROZEN_DIR)` (what the pycubed_adcs firmware
# freezes) and passes ADCS_FROZEN_DIR; manifest.py freezes every .py found there.
include $(VARIANT_DIR)/../adcs32/mpconfigvariant.mk
FROZEN_MANIFEST = $(VARIANT_DIR)/manifest.py
