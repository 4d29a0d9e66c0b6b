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
  (firmware/code.py, adcs/app.py) succeeds; 15 KiB are for what exists during the imports that the
  harness does not create (config object, Board with its drivers, USB/REPL buffers).
* TRANSIENT = SEQUENCE - RESIDENT = 50 KiB: compiling any one module on top of the resident
  flight code must fit in what SEQUENCE leaves.

The 64-bit port's figures are larger (8-byte pointers, boxed floats).  Calibration with a 32-bit
MicroPython 1.25 build (REPR_C, float32, CircuitPython's parser settings; boards/twin/README.md),
32-bit / 64-bit: compile transient 0.63-0.77 (median 0.68; 0.66-0.69 for every module above
10 KB), resident 0.68, whole sequence 0.64.  The test divides the device budgets by 0.70
(0.66 for the sequence), i.e. it is slightly stricter than the calibration.  With
``ADCS_MICROPYTHON32`` set, the 32-bit build is also checked directly against the device budgets.
"""
import pytest

from boards.twin import mpy_import as mi

KIB = 1024
FREE = 153
RUNTIME = 42
FRAG = 23
RESIDENT = FREE - RUNTIME - FRAG          # 88 KiB
SEQUENCE = FREE - 15                      # 138 KiB
TRANSIENT = SEQUENCE - RESIDENT           # 50 KiB
R_TRANSIENT = 0.70                        # 32-bit / 64-bit, calibrated (see above)
R_RESIDENT = 0.70
R_SEQUENCE = 0.66

# Above budget today (strict xfail: the test fails once they fit, so the entry must go).
OVER_TRANSIENT = {
    "adcs.app": "45.6 KB source, 122 KiB device transient: split pending the lead's simcal change to app.py",
    "adcs.mekf": "51.6 KB source, 115 KiB device transient: split pending the lead's simcal change to mekf.py",
}
OVER_RESIDENT = ("resident ~128 KiB (device) of bytecode, qstrs (~26 KiB) and module dicts: splitting does not "
                 "shrink it; needs frozen modules (bytecode in flash) or less flight code")
OVER_SEQUENCE = ("the sequence needs about resident + the largest late compile transient + fragmentation "
                 "(245 KiB on the 32-bit build): over budget while resident is")
# Regression guard that does pass: the resident figures must not grow past what they are now.
RESIDENT_RATCHET = 135                    # KiB, device terms (64-bit x 0.70 = 132; 32-bit build 128)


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


MODULES = mi.flight_modules()


def _param(m):
    if m in OVER_TRANSIENT:
        return pytest.param(m, marks=pytest.mark.xfail(reason=OVER_TRANSIENT[m], strict=True))
    return m


@pytest.mark.parametrize("module", [_param(m) for m in MODULES])
def test_module_compiles_within_the_transient_budget(module, base64):
    heap = base64 + _limit(TRANSIENT, R_TRANSIENT)
    assert mi.fits(_exe(), mi.import_code([module]), heap), (
        "%s does not import in %d B (64-bit; %d KiB device transient budget)" % (module, heap, TRANSIENT))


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
    (not a crash or another error), and the resident run lists every device-order import."""
    exe = _exe()
    assert mi.fits(exe, mi.import_code(["adcs.linalg"]), 512 * KIB)
    assert not mi.fits(exe, mi.import_code(["adcs.app"]), 20 * KIB)
    base, rows = mi.resident(exe)
    assert [r[0] for r in rows] == list(mi.DEVICE_ORDER) and rows[-1][1] > base


def test_32bit_build_against_the_device_budgets():
    exe = mi.exe32()
    if exe is None:
        pytest.skip("ADCS_MICROPYTHON32 not set (32-bit MicroPython build, boards/twin/README.md)")
    base = mi.baseline(exe)
    over = [m for m in MODULES if m not in OVER_TRANSIENT
            and not mi.fits(exe, mi.import_code([m]), base + TRANSIENT * KIB)]
    assert not over, "over the %d KiB device transient budget on the 32-bit build: %s" % (TRANSIENT, over)
    rbase, _own, total = mi.own_resident(exe)
    assert (total - rbase) <= RESIDENT_RATCHET * KIB
