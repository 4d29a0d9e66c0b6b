"""code.py runner of the pty board on the device interpreter (``pty_board --device FORM``): the
flight code runs on the project's MicroPython + ulab (``make device``) over the processor-in-the-
loop link, closed-loop against the truth simulator served by ``ground/pil_host.py``; its REPL
(status and event lines, tracebacks) is this process's stdout, which the pty board turns into
the REPL pty, and its ``usb_cdc.data`` (the beacons) is the file descriptor
``$ADCS_PTY_DATA_FD``, which the pty board turns into the data pty.

    python -m boards.twin.pty_pil --drive DRIVE [--form frozen] [--heap-kib 192] \\
        [--seed 1] [--duration 1200] [--scenario pycubed_1u]

The flight configuration is the drive's ``/adcs_config.json`` (as on the board).  Ctrl-C on the
REPL (SIGINT to this process group) interrupts the flight code on the device interpreter, which
prints its ``KeyboardInterrupt`` traceback as CircuitPython does; then this runner ends.
Desktop (CPython) side.
"""
import argparse
import json
import os
import sys
import time

FORMS = ("py", "mpy", "frozen")
HEAP_KIB = {"py": 400, "mpy": 360, "frozen": 192}     # the desktop needs no board-sized heap for .py


class Paced:
    """The link stream with a wall-clock pause before each host answer, so that a mission on the
    device interpreter unfolds at a watchable pace (a real board's 1 Hz loop is slower still)."""

    def __init__(self, stream, pause_s):
        self.stream, self.pause_s = stream, float(pause_s)

    def readinto(self, mv):
        return self.stream.readinto(mv)

    def write(self, b):
        time.sleep(self.pause_s)
        return self.stream.write(b)


def drive_config(drive):
    """The drive's /adcs_config.json as a dict ({} when absent or not a JSON object: the flight
    then uses its defaults and says so, as on the board)."""
    path = os.path.join(drive, "adcs_config.json") if drive else None
    if not path or not os.path.isfile(path):
        return {}
    try:
        with open(path, "rb") as f:
            d = json.loads(f.read().decode("utf-8"))
    except (ValueError, OSError):
        return {}
    return d if isinstance(d, dict) else {}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m boards.twin.pty_pil", description=__doc__.split("\n\n")[0])
    ap.add_argument("--drive", default=None, help="the pty board's CIRCUITPY folder (its adcs_config.json)")
    ap.add_argument("--form", choices=FORMS, default="frozen", help="flight code as .py, .mpy or frozen")
    ap.add_argument("--heap-kib", type=int, default=None, help="device heap (default by form: %s)" % HEAP_KIB)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=1200.0, help="simulated seconds")
    ap.add_argument("--scenario", default="pycubed_1u")
    ap.add_argument("--pace", type=float, default=0.0,
                    help="wall seconds per link exchange (about 2 per flight cycle; 0: as fast as it runs)")
    ns = ap.parse_args(argv)
    from ground.pil_host import run_pil

    fd = os.environ.get("ADCS_PTY_DATA_FD")
    heap = 1024 * (ns.heap_kib or HEAP_KIB[ns.form])
    try:
        run_pil(scenario=ns.scenario, seed=ns.seed, duration_s=ns.duration, config=drive_config(ns.drive),
                form=ns.form, heap=heap, repl_live=sys.stdout.buffer, data_fd=int(fd) if fd else None,
                stream_wrapper=(lambda st: Paced(st, ns.pace)) if ns.pace > 0 else None)
    except KeyboardInterrupt:
        return 0                        # the device printed its own traceback on the REPL
    return 0


if __name__ == "__main__":
    sys.exit(main())
