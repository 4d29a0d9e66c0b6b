"""Run a flight-style script on the desktop twin, as ``micropython file.py`` would on a board.

    python -m boards.twin.run [--clock real|sim] [--heap-limit BYTES] [--heap-report] [--drive DIR]
                              [--desktop-imports] script.py [args...]
    make twin-run FILE=script.py

The strict shim (``boards/twin/shim``: ulab, board, busio, digitalio, microcontroller,
supervisor, storage, micropython, watchdog, nvm, adafruit_bus_device) and
``firmware/lib`` are put at the front of ``sys.path``; ``gc.mem_free()``/``gc.mem_alloc()``
report from the heap accountant; ``time.monotonic_ns/monotonic/sleep/time`` follow the
twin clock (real time by default, ``--clock sim`` for simulated time where ``sleep``
returns at once).  Device-absolute paths (``/adcs_config.json``, ``/sd/...``) refer to the
``--drive`` folder (default: a temporary copy of ``firmware/``).  ``microcontroller.reset()``, an expired watchdog and
``supervisor.reload()`` end the script with exit status 3 ("the board would restart").
An uncaught exception ends it with status 1 and a traceback that shows the user's frames
first (the script's and firmware/lib's, innermost last, then the error), and the full
traceback with the runner's and the shim's frames after it: an error raised inside the shim
(a ulab name the board lacks, a ulab trap) points at the user's line at once.
The script and firmware/lib may import only what the board has (CircuitPython's modules, the
shim, their own modules): ``import numpy`` raises ImportError as on the device, unless
``--desktop-imports`` is given.
"""

import argparse
import os
import runpy
import sys


def user_first_traceback(exc, roots, hide=()):
    """Text of ``exc``'s traceback with the frames in ``roots`` (the user's script folder,
    firmware/lib, the drive) first, then the full traceback.  Frames under ``hide`` (the shim)
    never count as the user's."""
    import traceback

    def mine(fn):
        fn = os.path.abspath(fn)
        return any(fn.startswith(os.path.join(r, "")) for r in roots) and not any(
            fn.startswith(os.path.join(h, "")) for h in hide)

    frames = traceback.extract_tb(exc.__traceback__)
    own = traceback.StackSummary.from_list([f for f in frames if mine(f.filename)])
    err = "".join(traceback.format_exception_only(type(exc), exc))
    out = []
    if own:
        out.append("[twin] your code (script and firmware/lib frames, innermost last):\n")
        out.extend(own.format())
        out.append(err)
        out.append("[twin] full traceback (runner and shim frames included):\n")
    out.extend(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return "".join(out)


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m boards.twin.run", description=__doc__.split("\n\n")[0])
    ap.add_argument("--clock", choices=("real", "sim"), default="real",
                    help="real elapsed time (default) or simulated time (sleep returns at once)")
    ap.add_argument("--heap-limit", type=int, default=None, metavar="BYTES",
                    help="raise MemoryError when live ulab array bytes would exceed BYTES")
    ap.add_argument("--heap-report", action="store_true",
                    help="print the peak/live device bytes of ulab arrays to stderr at the end")
    ap.add_argument("--drive", default=None, metavar="DIR",
                    help="host folder standing for the CIRCUITPY drive ('/...' paths of the script; '/sd' "
                         "is DIR/sd). Default: a temporary copy of firmware/, removed at exit")
    ap.add_argument("--desktop-imports", action="store_true",
                    help="let the script import desktop modules (numpy, typing, sim, ...); by default only "
                         "what the board has can be imported, as on the device")
    ap.add_argument("script")
    ap.add_argument("args", nargs=argparse.REMAINDER)
    ns = ap.parse_args(argv)
    if not os.path.isfile(ns.script):
        ap.error("no such script: %s" % ns.script)

    from boards.twin import shimpath, heap
    shimpath.activate()
    script_dir = os.path.dirname(os.path.abspath(ns.script))
    if script_dir not in sys.path:
        sys.path.insert(2, script_dir)        # after shim and firmware/lib, like the script's own folder
    sys.argv = [ns.script] + list(ns.args)
    if ns.heap_limit is not None:
        heap.set_limit(ns.heap_limit)
    clk = shimpath.Clock(simulated=(ns.clock == "sim"))
    status = 0
    tmp = None
    drive = ns.drive
    if drive is None:
        import shutil
        import tempfile
        tmp = tempfile.mkdtemp(prefix="circuitpy-")
        drive = os.path.join(tmp, "CIRCUITPY")
        shutil.copytree(os.path.join(shimpath.REPO, "firmware"), drive,
                        ignore=shutil.ignore_patterns("__pycache__"))
    try:
        roots = [script_dir, shimpath.FIRMWARE_LIB, drive]
        guard = shimpath.device_imports(roots) if not ns.desktop_imports else _nothing()
        with heap.measure() as m, shimpath.circuitpy_drive(drive), shimpath.patched_time(clk), guard:
            try:
                runpy.run_path(ns.script, run_name="__main__")
            except SystemExit as e:
                name = type(e).__name__
                if name in ("TwinReset", "TwinReload"):
                    print("[twin] %s: %s -- the board would restart here" % (name, e), file=sys.stderr)
                    status = 3
                else:
                    status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
                    if e.code is not None and not isinstance(e.code, int):
                        print(e.code, file=sys.stderr)
            except Exception as e:  # noqa: BLE001 - shown user-first, as the board's REPL would show it
                sys.stderr.write(user_first_traceback(e, roots, hide=(os.path.dirname(shimpath.SHIM),)))
                status = 1
    finally:
        if tmp is not None:
            import shutil
            shutil.rmtree(tmp, ignore_errors=True)
    if ns.heap_report:
        print("[twin] ulab arrays: peak %d B, live at exit %d B, largest single %d B (device heap %d B)"
              % (m.peak_bytes, m.live_bytes, m.largest_bytes, heap.HEAP_BYTES), file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
