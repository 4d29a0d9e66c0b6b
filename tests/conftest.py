"""Suite-wide test set-up: make the repo root importable (boards, sim, ground).

The strict CircuitPython/ulab shim is NOT activated here; tests/firmware/conftest.py
does that for flight-code tests (boards.twin.shimpath.activate()).
"""

import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _fresh_twin_chip():
    """After every test, the twin's CircuitPython chip state is a fresh power-on: the watchdog
    off, reset cause POWER_ON, no safe mode (an ADCS built by one test arms the shim's watchdog;
    a reset in one test must not make the next test's ADCS boot as after a watchdog reset)."""
    yield
    mc = sys.modules.get("microcontroller")
    if mc is not None and hasattr(mc, "twin_boot"):
        mc.watchdog._twin_off()
        mc.cpu.reset_reason = mc.ResetReason.POWER_ON
        sup = sys.modules.get("supervisor")
        if sup is not None and hasattr(sup, "SafeModeReason"):
            sup.runtime.safe_mode_reason = sup.SafeModeReason.NONE
