"""Tests of the strict twin itself: shim + firmware/lib at the front of sys.path."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from boards.twin import shimpath  # noqa: E402

shimpath.activate()
