"""code.py of the pty board (boards/twin/pty_board.py): the flight's ``firmware/code.py main``
flying the twin board against the simulator, printing on stdout like the board's REPL, with
CircuitPython's ``usb_cdc.data`` standing on the file descriptor ``$ADCS_PTY_DATA_FD``.

Run through the twin, as pty_board does by default::

    python -m boards.twin.run --clock sim --desktop-imports --drive DRIVE boards/twin/pty_code.py \\
        [--seed 1] [--duration 1200] [--pace 0] [--scenario pycubed_1u]

``--pace X`` sleeps X wall seconds per simulated second (0: as fast as it computes).  The flight
config is the drive's ``/adcs_config.json`` (as on the board); the mission ends after
``--duration`` simulated seconds and code.py returns ("Code done running.").
"""
import argparse
import os
import sys
import time as _time
import types


class DataPort:
    """usb_cdc.Serial on two pipes: ``connected``, ``write`` (never blocks: a full pipe drops the
    frame, as a CDC endpoint nobody reads does with write_timeout 0), ``write_timeout``; and what
    the host sent: ``in_waiting``, ``readinto`` (the telecommand receiver's calls)."""

    def __init__(self, fd, fd_in=None):
        self.fd = fd
        self.fd_in = fd_in
        self.connected = True
        self.write_timeout = None
        self.dropped = 0
        os.set_blocking(fd, False)
        if fd_in is not None:
            os.set_blocking(fd_in, False)

    @property
    def in_waiting(self):
        if self.fd_in is None:
            return 0
        import fcntl
        import struct
        import termios
        return struct.unpack("i", fcntl.ioctl(self.fd_in, termios.FIONREAD, b"\0\0\0\0"))[0]

    def readinto(self, buf):
        if self.fd_in is None:
            return 0
        try:
            b = os.read(self.fd_in, len(buf))
        except BlockingIOError:
            return 0
        buf[0:len(b)] = b
        return len(b)

    def write(self, buf):
        try:
            return os.write(self.fd, bytes(buf))
        except BlockingIOError:
            self.dropped += 1
            return 0
        except BrokenPipeError:
            self.connected = False
            return 0


def install_usb_cdc():
    fd = os.environ.get("ADCS_PTY_DATA_FD")
    fd_in = os.environ.get("ADCS_PTY_DATA_IN_FD")
    mod = types.ModuleType("usb_cdc")
    mod.console = None
    mod.data = DataPort(int(fd), int(fd_in) if fd_in else None) if fd else None
    mod.enable = lambda **kw: True
    sys.modules["usb_cdc"] = mod
    return mod


def main(argv=None):
    ap = argparse.ArgumentParser(prog="pty_code.py")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=1200.0, help="simulated seconds")
    ap.add_argument("--pace", type=float, default=0.0, help="wall seconds per simulated second")
    ap.add_argument("--scenario", default="pycubed_1u")
    ns = ap.parse_args(argv)
    install_usb_cdc()
    from boards.twin.adcs_board import Board, MissionComplete
    from boards.twin.mission import load_code_module
    from adcs import config
    board = Board(scenario=ns.scenario, seed=ns.seed, duration_s=ns.duration)
    if ns.pace > 0:
        step = board.wait_until

        def paced(t_ns, _step=step):
            dt = (t_ns - board.time_ns()) / 1e9
            if dt > 0:
                _time.sleep(dt * ns.pace)
            return _step(t_ns)
        board.wait_until = paced
    cfg = config.load()               # the drive's /adcs_config.json; its cal store on the drive too
    code = load_code_module()
    try:
        code.main(board=board, cfg=cfg)
    except MissionComplete:
        print("[twin] mission complete after %.0f simulated s" % ns.duration)


if __name__ == "__main__":
    main(sys.argv[1:])
