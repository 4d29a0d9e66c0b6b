"""Device heap to import the flight code (CircuitPython compiles each .py on import).

Measured with the real MicroPython unix port and its normal import system (streaming lexer,
``-X heapsize=N``; helper boards/twin/mpy_import.py, import-only ulab stand-in
boards/twin/mpy_ulab/):

* compile peak: smallest ``-X heapsize`` at which ``import <module>`` succeeds in a fresh
  interpreter (binary search to 256 B).  It includes the interpreter baseline (printed first) and
  the module's own top-level imports, which run after the module is compiled;
* transient: compile peak minus the baseline;
* own: the same for the file alone, its flight imports replaced by stubs (its lexer, parse tree
  and compile): the figure to split by, budgeted per file in tests/twin/test_device_import.py;
* resident: ``gc.collect(); gc.mem_alloc()`` growth when the module is imported (its top-level
  imports first).  Growth of the interpreter's qstr pool is charged to the module that triggers
  it, so single rows can jump by a few KiB; the total is exact;
* the device order (firmware/code.py, then adcs/app.py's module loop): resident after each import
  and the smallest heap in which the whole sequence imports (the figure that must fit).

Interpreters: the venv's MicroPython 1.29 (64-bit: 8-byte pointers, boxed floats) and the
project's 32-bit build (4-byte pointers, REPR_C 30-bit floats, CircuitPython's parser settings,
the real ulab 6.5.3), which is what the SAMD51 does: ``make device`` builds it
(boards/micropython/, build/micropython/micropython; ``make bench`` builds it first), or set
``ADCS_MICROPYTHON32`` to another one.  With the frozen build (build/micropython/
micropython-frozen, or ``ADCS_MICROPYTHON32F``) the frozen deployment's resident size and
sequence heap are printed too.

Device heap: about 157 KB free at boot (ulab-on-circuitpython.md 6.2).
"""
import os

TITLE = "device heap to import the flight code (compile peak, resident), MicroPython unix port"


def _interpreters():
    from boards.twin import mpy_import as mi

    out = [("64-bit 1.29", mi.exe64())]
    e32 = mi.exe32()
    if e32:
        out.append(("32-bit", e32))
    return out


def _kib(b):
    return "-" if b is None else "%.1f" % (b / 1024.0)


def measure(exe):
    """All figures for one interpreter -> dict."""
    from boards.twin import mpy_import as mi

    base = mi.baseline(exe)
    peaks = mi.compile_peaks(exe)
    owncomp = {m: mi.own_compile(exe, m, base=base) for m in peaks}
    rbase, own, total = mi.own_resident(exe)
    obase, order = mi.resident(exe)
    whole = mi.min_heap(exe, mi.import_code(mi.DEVICE_ORDER))
    return {"base": base, "peaks": peaks, "owncomp": owncomp, "own": own, "rbase": rbase, "total": total,
            "obase": obase, "order": order, "whole": whole}


def run(args):
    from boards.twin import mpy_import as mi

    interps = _interpreters()
    if len(interps) == 1:
        print("   (no 32-bit build: run `make device`; 64-bit figures only; device ~ 0.68 x 64-bit, see the test)")
    res = [(name, measure(exe)) for name, exe in interps]
    names = [n for n, _ in res]
    print("   interpreter baseline (harness + ulab stand-in), smallest heap: "
          + ", ".join("%s %s KiB" % (n, _kib(r["base"])) for n, r in res))
    hdr = "   %-16s %7s" % ("module", "src B")
    for n in names:
        hdr += " | %s: peak  trans    own  resid" % n
    print(hdr)
    mods = sorted(res[0][1]["peaks"], key=lambda m: -os.path.getsize(mi.source_file(m)))
    for m in mods:
        line = "   %-16s %7d" % (m, os.path.getsize(mi.source_file(m)))
        for n, r in res:
            p = r["peaks"][m]
            line += " | %s %6s %6s %6s %6s" % (" " * (len(n) - 5), _kib(p), _kib(p - r["base"]), _kib(r["owncomp"][m]),
                                                _kib(r["own"].get(m)))
        print(line)
    for n, r in res:
        print("   %s: all flight modules resident %s KiB (+ %s KiB interpreter)"
              % (n, _kib(r["total"] - r["rbase"]), _kib(r["rbase"])))
    print("\n   device order (firmware/code.py, adcs/app.py): gc.mem_alloc() after each import, KiB")
    print("   %-16s" % "import" + "".join(" %12s" % n for n in names) + "   (modules it brings in)")
    for i, (m, _, new) in enumerate(res[0][1]["order"]):
        line = "   %-16s" % m + "".join(" %12s" % _kib(r["order"][i][1]) for _, r in res)
        print(line + "   (%s)" % ", ".join(new))
    for n, r in res:
        print("   %s: the whole sequence imports in a heap of %s KiB (device free heap ~157 KB = 153 KiB)"
              % (n, _kib(r["whole"])))
    if len(res) == 2:
        a, b = res[0][1], res[1][1]
        big = [m for m in mods if os.path.getsize(mi.source_file(m)) > 5000]
        rt = [b["owncomp"][m] / float(a["owncomp"][m]) for m in big]
        print("   32/64 ratio: own compile of files > 5 KB %.2f-%.2f (median %.2f), resident %.2f, whole sequence %.2f"
              % (min(rt), max(rt), sorted(rt)[len(rt) // 2], (b["total"] - b["rbase"]) / float(a["total"] - a["rbase"]),
                 b["whole"] / float(a["whole"])))
    ef = mi.exe32_frozen()
    if ef:
        base, rows = mi.frozen_resident(ef)
        print("   32-bit, flight code frozen in (adcs32f): resident after the device order %s KiB, the whole "
              "sequence imports in %s KiB" % (_kib(rows[-1][1] - base), _kib(mi.frozen_sequence_heap(ef))))
    return res
