# Freeze what ground/firmware_stage.py stages (the adcs package, the PyCubed board files and
# firmware/code.py as adcs_main), like FROZEN_MPY_DIRS in boards/pycubed/firmware/adcs_frozen.mk.
import os

_stage = os.environ["ADCS_FROZEN_DIR"]
package("adcs", base_path=_stage)
for _name in sorted(os.listdir(_stage)):
    if _name.endswith(".py"):
        module(_name, base_path=_stage)
