"""Import heap of the flight code on the device: the frozen firmware is the flight form.

The flight deployment freezes the code into the pycubed_adcs firmware (boards/pycubed/firmware):
bytecode and qstrs stay in flash, compiled on the desktop.  Its import is measured on the
project's 32-bit MicroPython 1.25 with exactly the staged set frozen in (``make device``,
build/micropython/micropython-frozen; boards/micropython/README.md) and checked here against the
device budgets and a ratchet.  The ``.py``-on-drive form is a documented fallback only
(firmware/README.md): CircuitPython compiles every ``.py`` in the device heap and the compiled
code stays resident, so the form does not fit a whole mission; no design choice is made for it
any more, and its figures are measured, not gated (``adcs bench --only device_import``), except
for the strict xfail below that records that it does not fit.

Device budgets (KiB of the SAMD51 heap), and why:

* FREE = 153 KiB: ``gc.mem_free()`` = 157,376 B at boot on a 192 KB SAMD51 (CircuitPython 5.x;
  9.x/10.x differ and are not measured on our board: one more reason for the margins below).
* RUNTIME = 42 KiB: the live ulab arrays of a whole mission (``make run`` peak, 43 KB, the twin's
  accountant), which includes the 24-state calibrating MEKF step; the 33-state step alone is 31 KiB.
* FRAG = 23 KiB (15 % of FREE): the accountant counts live arrays as if the GC ran after every
  operation (a lower bound); the largest runtime block (4.3 KiB) must still find a hole.
* RESIDENT = FREE - RUNTIME - FRAG = 88 KiB: everything the imports leave behind.
* SEQUENCE = FREE - 15 = 138 KiB: the smallest heap in which the device's whole import sequence
  (firmware/code.py, then adcs/app.py's module loop) succeeds; 15 KiB are for what exists during
  the imports that the harness does not create (config object, Board with its drivers, USB/REPL
  buffers).

Measured (frozen, 32-bit, the same build): 21.9 KiB resident and a 25.8 KiB sequence heap at 4088dfa,
25.9 and 29.5 KiB with the flight application as components (each class and function object is
created in RAM at import even when its bytecode is frozen: the components cost ~4 KiB, of which
modes.py 1.6 KiB and the application 1.6 KiB), then 22.1 and 26.0 KiB once the tables that were
built in RAM at import became constants that stay in flash: the config keys (3.4 -> 0.8 KiB),
the mode transition table and the ADCS's ground-view names.  Then 24.3 and 30.3 KiB with this wave's flight additions: the persistent store, checkpoint and
watchdog (issue 15), telecommands with SHA-256 (issue 15) and the lower-factor MEKF, which no
longer imports adcs.sqrkf (issue 11).  FROZEN_RATCHET held it (2 KiB of slack), which later
additions used up; at ff19138 26.7 and 30.5 KiB, after the non-monotonic DETUMBLE law and its
field predictor (issue 14: adcs.detumble 1.45 KiB resident, 8 more module globals and the
FieldPredictor class), so the ratchet moved to 27.5 KiB (0.8 KiB of slack), a deliberate step,
far inside RESIDENT.
"""
import pytest

from boards.twin import mpy_import as mi
from tests.twin.devinterp import device_exe

KIB = 1024
FREE = 153
RUNTIME = 42
FRAG = 23
RESIDENT = FREE - RUNTIME - FRAG          # 88 KiB
SEQUENCE = FREE - 15                      # 138 KiB
R_RESIDENT = 0.70                         # 32-bit / 64-bit, calibrated (boards/twin/README.md)
R_SEQUENCE = 0.66

OVER_RESIDENT = ("resident 138.5 KiB (device, bd4129e) of bytecode, qstrs and module dicts > 88 when deployed as .py: "
                 "the flight firmware freezes the code into flash instead (boards/pycubed/firmware, 21.8 KiB "
                 "resident)")
OVER_SEQUENCE = "the sequence needs about resident + one file's compile + holes: 179 KiB (device, bd4129e) > 138"
# The frozen form must not grow: resident and sequence heap (KiB, 32-bit build), measured + 2 KiB.
FROZEN_RATCHET = 27.5                     # KiB: 26.7 measured at ff19138 (see the docstring)
FROZEN_SEQUENCE_RATCHET = 32              # KiB: measured after this wave's merges


def _exe():
    try:
        return mi.exe64()
    except FileNotFoundError as e:
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def base64():
    return mi.baseline(_exe())


def _limit(budget_kib, ratio):
    return int(budget_kib * KIB / ratio)



def _resident_kib64():
    base, _own, total = mi.own_resident(_exe())
    return (total - base) / float(KIB)


@pytest.mark.xfail(reason=OVER_RESIDENT, strict=True)
def test_flight_set_resident_within_the_device_budget():
    r = _resident_kib64()
    assert r * R_RESIDENT <= RESIDENT, "resident %.1f KiB (64-bit) = %.1f KiB device > %d" % (
        r, r * R_RESIDENT, RESIDENT)



@pytest.mark.xfail(reason=OVER_SEQUENCE, strict=True)
def test_device_import_sequence_fits():
    heap = _limit(SEQUENCE, R_SEQUENCE)
    assert mi.fits(_exe(), mi.import_code(mi.DEVICE_ORDER), heap)


def test_harness_sees_memory_errors():
    """The budget checks can fail: a 20 KiB heap is too small for the app, MemoryError is seen
    (not a crash or another error), a stubbed file alone fails in a tiny heap, and the resident
    run lists every device-order import."""
    exe = _exe()
    assert mi.fits(exe, mi.import_code(["adcs.linalg"]), 512 * KIB)
    assert not mi.fits(exe, mi.import_code(["adcs.app"]), 20 * KIB)
    assert mi.own_fits(exe, "adcs.mekf", 512 * KIB) and not mi.own_fits(exe, "adcs.mekf", 12 * KIB)
    base, rows = mi.resident(exe)
    assert [r[0] for r in rows] == list(mi.DEVICE_ORDER) and rows[-1][1] > base



def test_frozen_flight_set_within_the_device_budgets():
    """The flight deployment (boards/pycubed/firmware: the code frozen into the firmware) meets the
    budgets the .py deployment misses: resident <= RESIDENT and the whole sequence <= SEQUENCE."""
    exe = mi.exe32_frozen() or device_exe(frozen=True)
    base, rows = mi.frozen_resident(exe)
    assert [r[0] for r in rows] == list(mi.FROZEN_ORDER)
    net = (rows[-1][1] - base) / float(KIB)
    seq = mi.frozen_sequence_heap(exe)
    assert net <= RESIDENT, "frozen resident %.1f KiB > %d" % (net, RESIDENT)
    assert seq <= SEQUENCE * KIB
    # and it does not grow: the ratchet
    assert net <= FROZEN_RATCHET, "frozen resident %.1f KiB grew past %d" % (net, FROZEN_RATCHET)
    assert seq <= FROZEN_SEQUENCE_RATCHET * KIB, "frozen import sequence %.1f KiB grew past %d" % (
        seq / float(KIB), FROZEN_SEQUENCE_RATCHET)
