"""Device heap the whole mission needs, measured on the device interpreter (boards/micropython/).

Two short twin missions are recorded (boards/twin/recorder.SHORT_MISSIONS, which tests/twin/test_device_replay.py replays: the
24-state calibrating MEKF through every mode into POINTING, and the 33-state simultaneous filter
from DIODE_CAL into POINTING) and replayed through firmware/code.py on the 32-bit MicroPython 1.25
+ ulab 6.5.3 build (``make device``).  For each deployment form (.py on the drive, .mpy from the
build's mpy-cross, frozen into the interpreter as ground/firmware_stage.py stages it) the smallest
``-X heapsize`` at which the replay still equals the twin cycle by cycle (boards/twin/
replay_compare.py: so a memory-skipped filter update, which only shows as a different estimate,
fails it too) is found by bisection to RES bytes.  At that heap the replay is run once more with a
heap probe after every PROBE cycles' garbage collection: the smallest ``gc.mem_free()``, the
largest allocated block and the smallest largest-free-block (``micropython.mem_info()``).

The replay harness (replay board, output writer, time shim; ~3 KiB as .mpy) shares the heap.
The interpreter's heap is one fixed block (CircuitPython 9+ splits it); the PyCubed has ~153 KiB
free after boot.  Takes ~10 min on two cores.
"""
import os
import tempfile

TITLE = "device heap for the whole mission (minimum -X heapsize per deployment form), MicroPython 1.25 + ulab 6.5.3"

RES = 2048
PROBE = 25
KIB = 1024.0


def _missions():
    from boards.twin.recorder import SHORT_MISSIONS as M
    return [("24-state, all modes", M["24-state"]), ("33-state simultaneous", M["33-state"])]


def _passes(interp, rc, tape, twin, form, heap, tmp, probe=0):
    out = os.path.join(tmp, "dev_%s_%d.out" % (form, heap))
    r = interp.replay(tape, out, form=form, heap=heap, probe_every=probe)
    ok = r.ok and rc.compare(twin, rc.read(out)) is None
    os.remove(out)
    return ok, r


def min_heap(interp, rc, tape, twin, form, tmp, lo=32 * 1024, hi=320 * 1024):
    """Smallest heap (bytes, to RES) at which the replay equals the twin; None above 1 MiB."""
    while not _passes(interp, rc, tape, twin, form, hi, tmp)[0]:
        lo, hi = hi, hi * 2
        if hi > 1 << 20:
            return None
    while hi - lo > RES:
        mid = (lo + hi) // 2 // 16 * 16
        if _passes(interp, rc, tape, twin, form, mid, tmp)[0]:
            hi = mid
        else:
            lo = mid
    return hi


def run(args):
    from boards.micropython import interp
    from boards.twin import replay_compare as rc
    from boards.twin.recorder import record_mission

    if interp.exe() is None or interp.exe(frozen=True) is None:
        print("   device interpreter not built: " + interp.BUILD_HINT)
        return None
    rows = []
    with tempfile.TemporaryDirectory(prefix="adcs_heap_") as tmp:
        for name, m in _missions():
            tape, twin_out = os.path.join(tmp, "m.tape"), os.path.join(tmp, "twin.out")
            record_mission(tape, twin_out, duration_s=m["duration_s"], config=m["config"],
                           sim_overrides=m["sim_overrides"])
            twin = rc.read(twin_out)
            for form in interp.FORMS:
                h = min_heap(interp, rc, tape, twin, form, tmp)
                r = _passes(interp, rc, tape, twin, form, h, tmp, probe=PROBE)[1] if h else None
                rows.append((name, len(twin), form, h, r))
    print("   %-22s %6s %-7s %10s %14s %13s %16s" % ("mission", "cycles", "form", "min heap", "mem_free min",
                                                   "largest alloc", "largest free min"))
    for name, n, form, h, r in rows:
        if h is None:
            print("   %-22s %6d %-7s %10s" % (name, n, form, "> 1 MiB"))
            continue
        print("   %-22s %6d %-7s %6.1f KiB %10.1f KiB %9.1f KiB %12.1f KiB"
              % (name, n, form, h / KIB, (r.mem_free_min or 0) / KIB, (r.max_block or 0) / KIB,
                 (r.max_free_min or 0) / KIB))
    print("   (min heap: smallest -X heapsize at which the replay equals the twin, to %d B; the rest at that "
          "heap, sampled after the cycle's gc.collect() every %d cycles; PyCubed: ~153 KiB free)" % (RES, PROBE))
    return rows
