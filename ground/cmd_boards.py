"""`adcs boards [--json]`: list the CircuitPython boards connected to this computer.

One row per board: its REPL and data serial ports (``adafruit_board_toolkit``, the port finder
the Mu editor uses), its CIRCUITPY/PYCUBED drive or PYCUBEDBOOT bootloader drive, and the
firmware it reports in ``boot_out.txt`` (version, board id; ``pycubed_adcs`` is the image with
the flight code frozen in, boards/pycubed/firmware/).  Discovery: ``ground/boardfind.py``.
"""
import json

from ground import boardfind

NAME = "boards"
HELP = "list connected CircuitPython boards: REPL/data ports, drives, firmware version and board id"


def add_arguments(p):
    p.add_argument("--json", action="store_true", help="print the list as JSON")


def _fmt(v):
    return "-" if v is None else str(v)


def run(args):
    boards = boardfind.find_boards()
    rows = [b.as_dict() for b in boards]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if not rows:
        print("no CircuitPython board found (no serial port with a 'CircuitPython CDC' interface, "
              "no CIRCUITPY/PYCUBED/PYCUBEDBOOT drive)")
        return 1
    try:
        from rich.console import Console
        from rich.table import Table
        t = Table(title="%d board%s" % (len(rows), "" if len(rows) == 1 else "s"))
        for col in ("serial", "state", "REPL port", "data port", "drive", "firmware", "board id", "USB"):
            t.add_column(col, no_wrap=col in ("REPL port", "data port", "drive", "board id"),
                         overflow="fold")
        for d in rows:
            fw = d["version"] and "CircuitPython %s (%s)" % (d["version"], d["firmware"])
            if d["state"] == "bootloader":
                fw = d["bootloader"] or "UF2 bootloader"
            usb = "%s:%s %s" % (d["vid"], d["pid"], d["product"] or "") if d["vid"] else None
            t.add_row(*(_fmt(x) for x in (d["serial_number"], d["state"], d["repl_port"], d["data_port"],
                                          d["drive"], fw, d["board_id"], usb)))
        import sys
        # at a terminal rich fits the table to its width; in a pipe or a log, keep paths whole
        Console(width=None if sys.stdout.isatty() else 240).print(t)
    except ImportError:       # rich is a dependency; plain text all the same
        for d in rows:
            print(" ".join("%s=%s" % (k, _fmt(v)) for k, v in d.items()))
    return 0
