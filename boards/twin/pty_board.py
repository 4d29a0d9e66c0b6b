"""A CircuitPython board on pseudo-terminals, for testing the ground's board tools without one.

    python -m boards.twin.pty_board --dir DIR [--device FORM | --interp CMD] [--banner-version 10.2.1]
                                    [-- code args]

What it makes under DIR:

* ``DIR/CIRCUITPY/``: the drive (a copy of ``firmware/`` unless it exists) with a
  ``boot_out.txt`` naming CircuitPython, board id ``pycubed_adcs``, a UID;
* ``DIR/ttyACM0`` -> the REPL pty and ``DIR/ttyACM1`` -> the data pty (symlinks to the
  ``/dev/pts/N`` the host side opens, as a board's ``/dev/ttyACM*``);
* ``DIR/board.json``: those paths and this process's pid, written when the ports are up.

It behaves as CircuitPython's supervisor does on the REPL: "Auto-reload is on..." and
``code.py output:``, then runs code.py, whose stdout/stderr become the REPL; Ctrl-C (0x03) from
the host interrupts it (SIGINT: the traceback ends in ``KeyboardInterrupt``), then
"Code done running." and "Press any key to enter the REPL. Use CTRL-D to reload."; a key gives
the banner and the ``>>>`` prompt (lines are echoed, not evaluated: there is no interpreter
behind the prompt), Ctrl-D soft-reboots ("soft reboot") and runs code.py again.  Beacons the
code writes to ``usb_cdc.data`` come out of the data pty, and what the host writes to the data
pty (telecommands, ``adcs command --port DIR/ttyACM1``) can be read there (``$ADCS_PTY_DATA_IN_FD``).

Signals, for tests: SIGUSR1 = a hard reset / replug: both ptys are closed (the host sees the
ports vanish, like a USB unplug), recreated under the same link names after ``--reset-gap`` s,
and the board boots again; SIGUSR2 = line noise: garbage bytes and a truncated status line on
the REPL and a cut-off frame on the data port; SIGTERM ends it.

``--interp`` is the command that runs code.py (a template; ``{python}``, ``{repo}``, ``{drive}``,
``{code}``), by default the CPython twin::

    {python} -m boards.twin.run --clock sim --desktop-imports --drive {drive} {code}

with ``{code}`` = ``boards/twin/pty_code.py`` (the flight's code.py main on the twin board) and
the arguments after ``--`` appended.  ``--device FORM`` (py, mpy, frozen) runs the flight code on
the device interpreter instead (MicroPython + ulab, ``make device``), closed-loop over the
processor-in-the-loop link (``boards/twin/pty_pil.py``: DEVICE_INTERP); any other command works
too: the supervisor only needs a process whose stdout is the REPL and which writes beacons to the
file descriptor in ``$ADCS_PTY_DATA_FD``.
"""
import argparse
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import tty

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEFAULT_INTERP = "{python} -m boards.twin.run --clock sim --desktop-imports --drive {drive} {code}"
DEVICE_INTERP = "{python} -m boards.twin.pty_pil --drive {drive} --form %s"
CODE = os.path.join(REPO, "boards", "twin", "pty_code.py")
BOARD_NAME = "PyCubed ADCS (pty twin)"


def boot_out(version, uid):
    return ("Adafruit CircuitPython %s on 2026-11-02; %s with samd51j19\nBoard ID:pycubed_adcs\nUID:%s\n"
            "boot.py output:\n" % (version, BOARD_NAME, uid))


class PtyPort:
    """One USB CDC channel: the pty master is the board's end; ``link`` names the host's end."""

    def __init__(self, link):
        self.link = link
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if os.path.lexists(link):
            os.remove(link)
        os.symlink(self.path, link)

    def write(self, data):
        """Never blocks: what the host does not read in time is dropped, like a CDC endpoint."""
        try:
            os.write(self.master, data)
        except (BlockingIOError, OSError):
            pass

    def close(self):
        if os.path.lexists(self.link):
            os.remove(self.link)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class PtyBoard:
    def __init__(self, root, interp=DEFAULT_INTERP, code_args=(), version="10.2.1", reset_gap=1.0,
                 uid="5059545457494E30"):
        self.root = os.path.abspath(root)
        self.drive = os.path.join(self.root, "CIRCUITPY")
        self.interp = interp
        self.code_args = list(code_args)
        self.version = version
        self.reset_gap = reset_gap
        self.uid = uid
        self.child = None
        self.state = "off"        # running | waiting | repl
        self.line = ""
        self.lock = threading.RLock()
        self.stop = threading.Event()
        self.pending = []         # signals to act on in the main loop
        if not os.path.isdir(self.drive):
            shutil.copytree(os.path.join(REPO, "firmware"), self.drive, ignore=shutil.ignore_patterns("__pycache__"))
        with open(os.path.join(self.drive, "boot_out.txt"), "w") as f:
            f.write(boot_out(version, uid))
        self.repl = self.data = None
        self.data_in = None       # the pipe to the running code's usb_cdc.data input

    # -- USB ------------------------------------------------------------------------
    def plug(self):
        self.repl = PtyPort(os.path.join(self.root, "ttyACM0"))
        self.data = PtyPort(os.path.join(self.root, "ttyACM1"))
        info = {"repl": self.repl.link, "data": self.data.link, "repl_pty": self.repl.path,
                "data_pty": self.data.path, "pid": os.getpid(), "drive": self.drive}
        tmp = os.path.join(self.root, "board.json.tmp")
        with open(tmp, "w") as f:
            json.dump(info, f)
        os.replace(tmp, os.path.join(self.root, "board.json"))

    def unplug(self):
        for p in (self.repl, self.data):
            if p is not None:
                p.close()
        self.repl = self.data = None

    def say(self, text):
        if self.repl is not None:
            self.repl.write(text.replace("\r\n", "\n").replace("\n", "\r\n").encode())

    # -- code.py --------------------------------------------------------------------------
    def start_code(self, soft=False):
        if soft:
            self.say("\nsoft reboot\n\n")
        self.say("Auto-reload is on. Simply save files over USB to run them or enter REPL to disable.\n"
                 "code.py output:\n")
        cmd = self.interp.format(python=shlex.quote(sys.executable), repo=shlex.quote(REPO),
                                 drive=shlex.quote(self.drive), code=shlex.quote(CODE))
        argv = shlex.split(cmd) + self.code_args
        rd, wr = os.pipe()
        rd_in, wr_in = os.pipe()                 # host -> board on the data port
        env = dict(os.environ, ADCS_PTY_DATA_FD=str(wr), ADCS_PTY_DATA_IN_FD=str(rd_in), PYTHONUNBUFFERED="1",
                   PYTHONWARNINGS="ignore", PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.child = subprocess.Popen(argv, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, pass_fds=(wr, rd_in), env=env, start_new_session=True)
        os.close(wr)
        os.close(rd_in)
        self._close_data_in()
        os.set_blocking(wr_in, False)
        self.data_in = wr_in
        self.state = "running"
        child = self.child
        threading.Thread(target=self._pump, args=(child.stdout.fileno(), "repl", child), daemon=True).start()
        threading.Thread(target=self._pump, args=(rd, "data", child), daemon=True).start()

    def _pump(self, fd, which, child):
        while True:
            try:
                b = os.read(fd, 4096)
            except OSError:
                break
            if not b:
                break
            with self.lock:
                if child is not self.child:
                    continue               # output of a process killed by a reset
                port = self.repl if which == "repl" else self.data
                if port is not None:
                    port.write(b.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n") if which == "repl" else b)
        try:
            os.close(fd) if which == "data" else None
        except OSError:
            pass

    def _close_data_in(self):
        fd = getattr(self, "data_in", None)
        self.data_in = None
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass

    def _forward_data(self):
        # what the host wrote to the data pty goes to the running code (dropped when it is not
        # running or its pipe is full, as a CDC endpoint nobody reads)
        if self.data is None:
            return
        try:
            b = os.read(self.data.master, 4096)
        except (BlockingIOError, OSError):
            return
        if b and self.data_in is not None and self.state == "running":
            try:
                os.write(self.data_in, b)
            except (BlockingIOError, OSError):
                pass

    def kill_code(self):
        self._close_data_in()
        c = self.child
        self.child = None
        if c is not None and c.poll() is None:
            try:
                os.killpg(c.pid, signal.SIGKILL)
            except OSError:
                pass
            c.wait()

    def code_finished(self):
        self.say("\nCode done running.\n\nPress any key to enter the REPL. Use CTRL-D to reload.\n")
        self.state = "waiting"

    # -- the host's keys --------------------------------------------------------------
    def on_key(self, ch):
        if self.state == "running":
            if ch == b"\x03" and self.child is not None:
                os.killpg(self.child.pid, signal.SIGINT)
            return
        if ch == b"\x04":
            self.say("\n")
            self.start_code(soft=True)
            return
        if self.state == "waiting":
            self.state = "repl"
            self.say("\nAdafruit CircuitPython %s on 2026-11-02; %s with samd51j19\n>>> " % (self.version, BOARD_NAME))
            return
        if ch == b"\x03":
            self.line = ""
            self.say("\nKeyboardInterrupt\n>>> ")
        elif ch in (b"\r", b"\n"):
            self.line = ""
            self.say("\n>>> ")
        elif ch in (b"\x7f", b"\x08"):
            if self.line:
                self.line = self.line[:-1]
                self.say("\x08 \x08")
        else:
            t = ch.decode("latin-1")
            if t.isprintable():
                self.line += t
                self.say(t)

    # -- test hooks -----------------------------------------------------------------------
    def noise(self):
        if self.repl is not None:
            self.repl.write(b"\r\n\xff\xfe\x00\x17garbage\x80\x81\r\n[99] MEKF t=12s rate=0.1")
        if self.data is not None:
            self.data.write(b"AB\x01\x00\x00")        # the start of a frame, cut off

    def reset(self):
        self.kill_code()
        self.unplug()
        time.sleep(self.reset_gap)
        self.plug()
        self.start_code()

    # -- main loop ------------------------------------------------------------------------
    def run(self):
        signal.signal(signal.SIGUSR1, lambda *a: self.pending.append("reset"))
        signal.signal(signal.SIGUSR2, lambda *a: self.pending.append("noise"))
        signal.signal(signal.SIGTERM, lambda *a: self.stop.set())
        signal.signal(signal.SIGINT, lambda *a: self.stop.set())
        self.plug()
        self.start_code()
        try:
            while not self.stop.is_set():
                while self.pending:
                    what = self.pending.pop(0)
                    with self.lock:
                        self.reset() if what == "reset" else self.noise()
                with self.lock:
                    if self.state == "running" and self.child is not None and self.child.poll() is not None:
                        time.sleep(0.05)          # let the pumps drain the last output
                        self.code_finished()
                    try:
                        keys = os.read(self.repl.master, 64) if self.repl is not None else b""
                    except (BlockingIOError, OSError):
                        keys = b""
                    for i in range(len(keys)):
                        self.on_key(keys[i:i + 1])
                    self._forward_data()
                self.stop.wait(0.02)
        finally:
            self.kill_code()
            self.unplug()


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    code_args = []
    if "--" in argv:
        i = argv.index("--")
        argv, code_args = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(prog="python -m boards.twin.pty_board", description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", required=True, help="folder for the drive, the port links and board.json")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--interp", default=DEFAULT_INTERP, help="command that runs code.py (template, see above)")
    g.add_argument("--device", choices=("py", "mpy", "frozen"), default=None,
                   help="run the flight code on the device interpreter (make device) in this form")
    ap.add_argument("--banner-version", default="10.2.1", help="CircuitPython version in boot_out.txt and the banner")
    ap.add_argument("--reset-gap", type=float, default=1.0, help="seconds the ports stay away on a reset (SIGUSR1)")
    ns = ap.parse_args(argv)
    os.makedirs(ns.dir, exist_ok=True)
    interp = DEVICE_INTERP % ns.device if ns.device else ns.interp
    PtyBoard(ns.dir, interp, code_args, ns.banner_version, ns.reset_gap).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
