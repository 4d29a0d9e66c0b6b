"""Suite-wide test set-up: make the repo root importable (boards, sim, ground).

The strict CircuitPython/ulab shim is NOT activated here; tests/firmware/conftest.py
does that for flight-code tests (boards.twin.shimpath.activate()).
"""

import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)
