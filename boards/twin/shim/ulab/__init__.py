"""Strict CPython shim of CircuitPython's built-in ulab 6.5.3 ("6.5.3-2D").

Only on sys.path when flight code runs on the desktop (boards/twin/shimpath.py).
"""

from . import numpy, scipy, utils  # noqa: F401

__version__ = "6.5.3-2D"


def __getattr__(name):
    from ._core import absent
    from ._names import HINTS
    raise absent("ulab.%s" % name, HINTS.get(name, ""))
