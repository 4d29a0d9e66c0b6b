"""The device-like interpreter built by ``make device`` (boards/micropython/README.md), from the
desktop: where it is, a CIRCUITPY-like drive for each deployment form, and a tape replay.

    from boards.micropython import interp
    interp.exe()                  # build/micropython/micropython (adcs32), or None
    interp.exe(frozen=True)       # .../micropython-frozen (adcs32f), or None
    interp.require()              # the same, or pytest-style failure text naming `make device`
    interp.replay(tape, out, form="py", heap=300 * 1024)   # -> ReplayRun

Forms: ``py`` (firmware/lib as .py on the drive, as `adcs deploy` copies it), ``mpy`` (the same
compiled by the build's mpy-cross), ``frozen`` (the flight code frozen into the interpreter as
``ground/firmware_stage.py`` stages it; the drive holds only ``/lib/adcs/igrf14.txt``).
Desktop (CPython) side.
"""
import os
import shutil
import subprocess
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
BUILD = os.environ.get("ADCS_MICROPYTHON_BUILD", os.path.join(REPO, "build", "micropython"))
FIRMWARE = os.path.join(REPO, "firmware")
REPLAY = os.path.join(REPO, "boards", "replay")
CP_COMPAT = os.path.join(HERE, "circuitpython")
FORMS = ("py", "mpy", "frozen")
BUILD_HINT = "build it with `make device` (boards/micropython/build.sh, a few minutes)"


def _path(name):
    p = os.path.join(BUILD, name)
    return p if os.path.exists(p) else None


def exe(frozen=False):
    """The built interpreter (adcs32, or adcs32f with ``frozen``), or None."""
    return _path("micropython-frozen" if frozen else "micropython")


def mpy_cross():
    return _path("mpy-cross")


def require(frozen=False):
    """The interpreter's path; raises FileNotFoundError naming ``make device`` when missing."""
    e = exe(frozen)
    if e is None:
        raise FileNotFoundError("device interpreter %s not built: %s"
                                % (os.path.join(BUILD, "micropython-frozen" if frozen else "micropython"), BUILD_HINT))
    return e


def _mpy(src, dst):
    cross = mpy_cross()
    if cross is None:
        raise FileNotFoundError("mpy-cross not built: " + BUILD_HINT)
    subprocess.run([cross, "-o", dst, src], check=True, capture_output=True, text=True)


def make_drive(form, root):
    """Lay out ``root`` like the CIRCUITPY drive for ``form`` (py, mpy, frozen), with the replay
    harness (boards/replay) at the top, compiled to .mpy so that it costs little heap."""
    if form not in FORMS:
        raise ValueError("form must be one of %s, got %r" % (", ".join(FORMS), form))
    lib = os.path.join(root, "lib", "adcs")
    os.makedirs(lib, exist_ok=True)
    src = os.path.join(FIRMWARE, "lib", "adcs")
    for name in sorted(os.listdir(src)):
        p = os.path.join(src, name)
        if not os.path.isfile(p):
            continue
        if not name.endswith(".py"):
            shutil.copyfile(p, os.path.join(lib, name))           # igrf14.txt
        elif form == "py":
            shutil.copyfile(p, os.path.join(lib, name))
        elif form == "mpy":
            _mpy(p, os.path.join(lib, name[:-3] + ".mpy"))
    if form != "frozen":
        shutil.copyfile(os.path.join(FIRMWARE, "code.py"), os.path.join(root, "code.py"))
    shutil.copyfile(os.path.join(REPLAY, "replay_main.py"), os.path.join(root, "replay_main.py"))
    _mpy(os.path.join(REPLAY, "adcs_board.py"), os.path.join(root, "replay_board.mpy"))
    _mpy(os.path.join(REPLAY, "flight_out.py"), os.path.join(root, "flight_out.mpy"))
    for name in ("time", "microcontroller", "watchdog"):
        _mpy(os.path.join(CP_COMPAT, name + ".py"), os.path.join(root, name + ".mpy"))
    return root


class ReplayRun:
    """One replay: ``status`` (end, divergence, exception, returned, crashed), ``cycles``,
    ``mem_free``/``mem_alloc`` after the run, ``returncode``, ``stdout``, ``stderr``, ``out``; with
    ``probe_every``: ``mem_free_min`` (smallest gc.mem_free() after a cycle's collection, bytes),
    ``max_block`` (largest allocated block seen, bytes) and ``max_free_min`` (smallest
    largest-free-block seen, bytes), from micropython.mem_info() (16-byte blocks)."""

    def __init__(self, rc, stdout, stderr, out):
        self.returncode, self.stdout, self.stderr, self.out = rc, stdout, stderr, out
        self.status, self.cycles, self.mem_free, self.mem_alloc = "crashed", 0, None, None
        self.mem_free_min = self.max_block = self.max_free_min = None
        for line in stdout.splitlines():
            p = line.split()
            if len(p) == 6 and p[0] == "REPLAY":
                self.status, self.cycles, self.mem_free, self.mem_alloc = p[1], int(p[2]), int(p[3]), int(p[4])
                self.mem_free_min = None if int(p[5]) < 0 else int(p[5])
            elif "max blk sz:" in line and "max free sz:" in line:
                blk = int(line.split("max blk sz:")[1].split(",")[0]) * 16
                fre = int(line.split("max free sz:")[1].split(",")[0]) * 16
                self.max_block = blk if self.max_block is None else max(self.max_block, blk)
                self.max_free_min = fre if self.max_free_min is None else min(self.max_free_min, fre)

    @property
    def ok(self):
        return self.status == "end"

    def __repr__(self):
        return "ReplayRun(status=%r, cycles=%d, rc=%r)" % (self.status, self.cycles, self.returncode)


def replay(tape, out, form="py", heap=300 * 1024, timeout=1800, drive=None, probe_every=0):
    """Play ``tape`` through firmware/code.py's main() on the device interpreter (``form``) in a
    heap of ``heap`` bytes; the flight outputs go to ``out``.  -> :class:`ReplayRun`."""
    e = require(frozen=(form == "frozen"))
    # The tape and the output are read and written as work/tape and work/out, a folder of a fixed
    # name length: the paths are strings on the device heap (sys.argv), so the caller's path
    # lengths (a test's tmp_path: /tmp/pytest-of-U/pytest-N/...) would otherwise move every block
    # after them, and in a heap cut close to the flight's need decide whether a run fits.
    work = tempfile.mkdtemp(prefix="adcs_replay_")
    tmp = None
    if drive is None:
        tmp = tempfile.mkdtemp(prefix="adcs_drive_")
        drive = make_drive(form, tmp)
    w_tape, w_out = os.path.join(work, "tape"), os.path.join(work, "out")
    try:
        shutil.copyfile(tape, w_tape)
        cmd = [e, "-X", "heapsize=%d" % int(heap), os.path.join(drive, "replay_main.py"),
               w_tape, w_out, os.path.abspath(drive), form]
        if probe_every:
            cmd.append(str(int(probe_every)))
        env = dict(os.environ)
        env.pop("MICROPYPATH", None)
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        if os.path.exists(w_out):
            shutil.move(w_out, out)
        return ReplayRun(p.returncode, p.stdout, p.stderr, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
