# CircuitPython's `time` on the MicroPython unix port (boards/micropython/README.md): the
# flight code calls time.monotonic_ns() and time.sleep(), and MicroPython's unix `time` has no
# monotonic*.  `time` is an extensible built-in, so this file (on sys.path, put on the replay
# drive by boards/micropython/interp.py) is imported instead and extends the built-in one.
import sys

_path = sys.path[:]
sys.path.clear()                 # an empty sys.path makes the import below take the built-in
try:
    from time import *           # noqa: F401,F403 - sleep, time, time_ns, ticks_*, localtime ...
    from time import time_ns as _time_ns
finally:
    sys.path.extend(_path)
    del _path

_T0 = _time_ns()


def monotonic_ns():
    # ns since this module was imported (CircuitPython: since boot), an int
    return _time_ns() - _T0


def monotonic():
    # seconds since import as a float (30-bit on the device, so it coarsens with uptime)
    return (_time_ns() - _T0) / 1e9
