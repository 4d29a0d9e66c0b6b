"""Put the strict CircuitPython/ulab shim and firmware/lib on sys.path (desktop twin only).

``activate()`` is idempotent: it moves ``boards/twin/shim`` and ``firmware/lib`` to the
FRONT of ``sys.path`` (shim first), appends the repo root at the END if missing (so the
shim can import its accountant ``boards.twin.heap``), and installs ``gc.mem_free`` /
``gc.mem_alloc`` (absent in CPython) reporting from the accountant.  Nothing is
shadowed globally except by this explicit call: CPython's ``time``, ``os`` and ``gc``
modules are never replaced (see ``patched_time``).
"""

import gc
import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHIM = os.path.join(REPO, "boards", "twin", "shim")
FIRMWARE_LIB = os.path.join(REPO, "firmware", "lib")


def activate():
    """Idempotently put the shim and firmware/lib at the front of sys.path."""
    for p in (FIRMWARE_LIB, SHIM):          # inserted in reverse: SHIM ends up first
        while p in sys.path:
            sys.path.remove(p)
        sys.path.insert(0, p)
    if REPO not in sys.path:
        sys.path.append(REPO)
    install_gc()
    return [SHIM, FIRMWARE_LIB]


def install_gc():
    """Give CPython's gc the CircuitPython functions mem_free()/mem_alloc() (from the accountant)."""
    from boards.twin import heap
    if getattr(gc, "mem_free", None) is not heap.mem_free:
        gc.mem_free = heap.mem_free
        gc.mem_alloc = heap.mem_alloc
