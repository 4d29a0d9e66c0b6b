# Replay a recorded board tape through firmware/code.py's main() on the device interpreter
# (boards/micropython/README.md, "Replay"); run by boards/micropython/interp.py as
#
#   micropython -X heapsize=N replay_main.py TAPE OUT DRIVE FORM [PROBE_EVERY]
#
# TAPE: the board tape (boards/replay/adcs_board.py), OUT: the flight outputs written here
# (boards/replay/flight_out.py), DRIVE: a folder laid out like the CIRCUITPY drive, mounted as
# "/" (so the flight code finds /lib/adcs/igrf14.txt as on the board), FORM: py, mpy or frozen
# (frozen: firmware/code.py is the frozen module adcs_main); PROBE_EVERY: print the heap every
# that many cycles (adcs_board.Board).  Prints REPLAY <status> <cycles> <mem_free> <mem_alloc>
# <smallest mem_free after a cycle's collection, or -1> last; exit status 0 when the tape was
# played to its end.
import gc
import sys

_args = sys.argv[1:]
if len(_args) not in (4, 5):
    print("usage: replay_main.py TAPE OUT DRIVE py|mpy|frozen [PROBE_EVERY]")
    sys.exit(2)
_tape = open(_args[0], "rb")
_outf = open(_args[1], "wb")
_form = _args[3]

import os  # noqa: E402
import vfs  # noqa: E402 - after the files are open: they stay valid when / is remounted

vfs.umount("/")
vfs.mount(vfs.VfsPosix(_args[2]), "/")
os.chdir("/")                    # the VFS's current directory was the unmounted root
sys.path.clear()
sys.path.extend(["", "/", ".frozen", "/lib"])      # CircuitPython 10's sys.path

from flight_out import FlightOut  # noqa: E402
from replay_board import Board, ReplayDivergence, ReplayEnd  # noqa: E402

out = FlightOut(_outf)
board = Board(_tape, out, probe_every=int(_args[4]) if len(_args) > 4 else 0)
status = "error"
try:
    from adcs import config
    cfg = config.Config(board.header["config"])
    if _form == "frozen":
        import adcs_main as code
    else:
        import code
    gc.collect()
    code.main(board=board, cfg=cfg)
    status = "returned"
    out.stop("main() returned")
except ReplayEnd:
    status = "end"
except ReplayDivergence as e:
    status = "divergence"
    out.stop("divergence: %s" % e)
except Exception as e:  # noqa: BLE001 - MemoryError at start-up included: reported, not raised
    status = "exception"
    out.stop("%s: %s" % (type(e).__name__, e))
    sys.print_exception(e)
try:
    out.final()
except Exception as e:  # noqa: BLE001
    out.stop("final: %s: %s" % (type(e).__name__, e))
_outf.close()
gc.collect()
print("REPLAY", status, board.cycles, gc.mem_free(), gc.mem_alloc(),
      -1 if board.mem_free_min is None else board.mem_free_min)
sys.exit(0 if status == "end" else 1)
