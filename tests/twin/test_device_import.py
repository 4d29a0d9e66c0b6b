"""Import-heap budget of the flight code (CircuitPython compiles every .py in the device heap).

Measured with the real MicroPython 1.29 unix port (boards/twin/mpy_import.py: normal import system,
streaming lexer, ``-X heapsize``; import-only ulab stand-in).  Figures and method:
``adcs bench --only device_import``.

Device budgets (KiB of the SAMD51 heap), and why:

* FREE = 153 KiB: ``gc.mem_free()`` = 157,376 B at boot on a 192 KB SAMD51 (CircuitPython 5.x;
  9.x/10.x differ and are not measured on our board: one more reason for the margins below).
* RUNTIME = 42 KiB: the live ulab arrays of a whole mission (``make run`` peak, 43 KB, the twin's
  accountant), which includes the 24-state calibrating MEKF step; the 33-state step alone is 31 KiB.
* FRAG = 23 KiB (15 % of FREE): the accountant counts live arrays as if the GC ran after every
  operation (a lower bound), and CircuitPython 9's split heap fails on fragmentation near
  exhaustion; the largest runtime block (4.3 KiB) must still find a hole.
* RESIDENT = FREE - RUNTIME - FRAG = 88 KiB: everything the imports leave behind (bytecode, qstrs,
  module dicts, constants) must leave room for the runtime arrays.
* SEQUENCE = FREE - 15 = 138 KiB: the smallest heap in which the device's whole import sequence
  (firmware/code.py, then adcs/app.py's module loop) succeeds; 15 KiB are for what exists during
  the imports that the harness does not create (config object, Board with its drivers, USB/REPL
  buffers).
* FILE = 40 KiB: what importing one file alone may take (lexer, parse tree, compiler; its flight
  imports stubbed: mpy_import.own_compile).  The sequence leaves SEQUENCE - RESIDENT = 50 KiB for
  compiling on top of the resident code; 20 % of that is kept for the holes the resident objects
  leave (the parse-tree chunks and a growing qstr pool need contiguous blocks).

The 64-bit port's figures are larger (8-byte pointers, boxed floats).  Calibration with a 32-bit
MicroPython 1.25 build (REPR_C, float32, CircuitPython's parser settings; boards/twin/README.md),
32-bit / 64-bit: per-file compile 0.64-0.69 for every file above 10 KB, resident 0.67-0.68, whole
sequence 0.62-0.73 (fragmentation).  The test divides the device budgets by 0.70 (0.66 for the
sequence), slightly stricter than the calibration for files and resident.  With
the project's 32-bit build (``make device``, boards/micropython/) the figures are also checked directly
against the device budgets.

Status (32-bit build, after the splits): every file <= 36.5 KiB (was app.py 122, mekf.py 115,
magcal.py 78 KiB); whole sequence 174 KiB (was 235-245); resident 134 KiB (was 137).  The resident
size is bytecode, qstrs (~26 KiB) and module dicts: splitting cannot shrink it (each extra file
costs ~0.5-1 KiB), so RESIDENT and SEQUENCE stay over budget as .py (strict xfails below).  The
flight deployment freezes the code into the firmware (boards/pycubed/firmware): 21.8 KiB resident,
28 KiB sequence at bd4129e, checked on the adcs32f build of ``make device``.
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
FILE = 40                                 # KiB, one file's own import
R_FILE = 0.70                             # 32-bit / 64-bit, calibrated (see above)
R_RESIDENT = 0.70
R_SEQUENCE = 0.66

OVER_RESIDENT = ("resident 138.5 KiB (device, bd4129e) of bytecode, qstrs and module dicts > 88 when deployed as .py: "
                 "the flight firmware freezes the code into flash instead (boards/pycubed/firmware, 21.8 KiB "
                 "resident)")
OVER_SEQUENCE = "the sequence needs about resident + one file's compile + holes: 179 KiB (device, bd4129e) > 138"
# Regression guard that does pass: resident must not grow past what it is now (+2 KiB).
RESIDENT_RATCHET = 146                    # KiB, device terms (64-bit 205.9 x 0.70 = 144.1 with the TRIAD gates and zonal albedo; 32-bit 134.3 before them)
# bumped 142 -> 144 deliberately: adcs.gyrobias + the app's bias-before-TRIAD step (+2.5 KiB, 64-bit
# 203.8 x 0.70 = 142.7), which keeps a 10 deg/s gyro bias from sinking the calibrating MEKF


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


@pytest.mark.parametrize("module", mi.flight_modules() + ["code"])
def test_each_file_imports_within_the_file_budget(module, base64):
    heap = base64 + _limit(FILE, R_FILE)
    assert mi.own_fits(_exe(), module, heap), (
        "%s alone does not import in %d B (64-bit; %d KiB device budget per file): split it or move "
        "long docstrings to comments (mpy_import.own_compile gives the figure)" % (module, heap, FILE))


def _resident_kib64():
    base, _own, total = mi.own_resident(_exe())
    return (total - base) / float(KIB)


@pytest.mark.xfail(reason=OVER_RESIDENT, strict=True)
def test_flight_set_resident_within_the_device_budget():
    r = _resident_kib64()
    assert r * R_RESIDENT <= RESIDENT, "resident %.1f KiB (64-bit) = %.1f KiB device > %d" % (
        r, r * R_RESIDENT, RESIDENT)


def test_flight_set_resident_does_not_grow():
    r = _resident_kib64()
    assert r * R_RESIDENT <= RESIDENT_RATCHET, "resident %.1f KiB (64-bit) = %.1f KiB device grew past %d" % (
        r, r * R_RESIDENT, RESIDENT_RATCHET)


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


def test_32bit_build_against_the_device_budgets():
    exe = mi.exe32() or device_exe()
    base = mi.baseline(exe)
    over = [m for m in mi.flight_modules() + ["code"] if not mi.own_fits(exe, m, base + FILE * KIB)]
    assert not over, "over the %d KiB device budget per file on the 32-bit build: %s" % (FILE, over)
    rbase, _own, total = mi.own_resident(exe)
    assert (total - rbase) <= RESIDENT_RATCHET * KIB


def test_frozen_flight_set_within_the_device_budgets():
    """The flight deployment (boards/pycubed/firmware: the code frozen into the firmware) meets the
    budgets the .py deployment misses: resident <= RESIDENT and the whole sequence <= SEQUENCE."""
    exe = mi.exe32_frozen() or device_exe(frozen=True)
    base, rows = mi.frozen_resident(exe)
    assert [r[0] for r in rows] == list(mi.FROZEN_ORDER)
    net = (rows[-1][1] - base) / float(KIB)
    assert net <= RESIDENT, "frozen resident %.1f KiB > %d" % (net, RESIDENT)
    assert mi.frozen_sequence_heap(exe) <= SEQUENCE * KIB
