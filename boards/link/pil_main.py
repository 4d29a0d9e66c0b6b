# The flight code on the device interpreter over the PIL link (boards/link/README.md); started by
# ground/pil_host.py as
#
#   micropython -X heapsize=N pil_main.py RX TX DRIVE FORM CONFIG [TIMEOUT_S [DATA]]
#
# RX/TX: the link's two pipe ends (/dev/fd/N, host->flight and flight->host), opened before the
# drive is mounted; DRIVE: a folder laid out like CIRCUITPY (boards/micropython/interp.py), mounted
# as "/"; FORM: py, mpy or frozen (frozen: code.py is the frozen module adcs_main); CONFIG: the
# flight configuration as JSON; DATA: where CircuitPython's ``usb_cdc.data`` writes (the flight's
# beacons; a pipe end /dev/fd/N, e.g. the pty board's data port), else there is no data channel.
# stdout stays the REPL (status and event lines); last line
# PIL <status> <cycles> <link errors> <mem_free>.  On a real PyCubed nothing of this runs: code.py
# builds ``adcs_board.Board()`` (this folder's adcs_board.py), which talks over usb_cdc.data.
import gc
import json
import sys

_args = sys.argv[1:]
if len(_args) not in (5, 6, 7):
    print("usage: pil_main.py RX TX DRIVE py|mpy|frozen CONFIG [TIMEOUT_S [DATA]]")
    sys.exit(2)
_rx = open(_args[0], "rb")
_tx = open(_args[1], "wb")
with open(_args[4]) as _f:
    _cfg = json.load(_f)
_form = _args[3]
_timeout_ms = int(float(_args[5]) * 1000) if len(_args) > 5 else 5000


class _DataPort:
    # usb_cdc.Serial on a file: what adcs/beacon.py uses (connected, write)
    def __init__(self, f):
        self.f = f
        self.connected = True

    def write(self, buf):
        try:
            return self.f.write(buf)        # unbuffered (no flush: fsync on a pipe is EINVAL)
        except OSError:                     # the host closed its end: as a CDC nobody reads
            self.connected = False
            return 0


class _UsbCdc:
    # CircuitPython's usb_cdc module with its data channel on the DATA file
    def __init__(self, path):
        self.console = None
        self.data = _DataPort(open(path, "wb"))


if len(_args) > 6:
    sys.modules["usb_cdc"] = _UsbCdc(_args[6])

import os  # noqa: E402
import select  # noqa: E402
import vfs  # noqa: E402

vfs.umount("/")
vfs.mount(vfs.VfsPosix(_args[2]), "/")
os.chdir("/")
sys.path.clear()
sys.path.extend(["", "/", ".frozen", "/lib"])      # CircuitPython 10's sys.path


class PipeStream:
    # a pipe pair with usb_cdc.data's read semantics: readinto returns what is there within the
    # timeout (0 when nothing came).  Byte by byte after a poll: a file's readinto on this port
    # reads exactly len(buf) (mp_stream_read_exactly) and would block on a frame cut short
    def __init__(self, rx, tx, timeout_ms):
        self.rx, self.tx, self.timeout_ms = rx, tx, timeout_ms
        self.poll = select.poll()
        self.poll.register(rx, select.POLLIN)
        self._one = bytearray(1)

    def readinto(self, mv):
        n = len(mv)
        i = 0
        one = self._one
        while i < n:
            if not self.poll.poll(self.timeout_ms if i == 0 else 0):
                break
            if self.rx.readinto(one) != 1:
                break
            mv[i] = one[0]
            i += 1
        return i

    def write(self, b):
        n = 0
        while n < len(b):
            k = self.tx.write(b[n:])
            n += k if k else 0
        return n


from link_board import Board, LinkEnd  # noqa: E402

board = Board(PipeStream(_rx, _tx, _timeout_ms))
status = "error"
try:
    from adcs import config
    cfg = config.Config(_cfg)
    if _form == "frozen":
        import adcs_main as code
    else:
        import code
    gc.collect()
    code.main(board=board, cfg=cfg)
    status = "returned"
except LinkEnd:
    status = "end"
except Exception as e:  # noqa: BLE001 - MemoryError at start-up included: reported, not raised
    status = "exception"
    sys.print_exception(e)
gc.collect()
print("PIL", status, board.cycles, board.link_errors, gc.mem_free())
print("PIL_ERRORS", " ".join("%s=%d" % (k, board.errors[k]) for k in sorted(board.errors)))
sys.exit(0 if status == "end" else 1)
