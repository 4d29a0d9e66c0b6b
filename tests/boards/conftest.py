import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
# the PyCubed modules import each other flat, as they do from CIRCUITPY/lib
for p in (os.path.join(ROOT, "boards", "pycubed"), HERE):
    if p not in sys.path:
        sys.path.insert(0, p)
