"""Put the strict CircuitPython/ulab shim and firmware/lib on sys.path (desktop twin only).

``activate()`` is idempotent: it moves ``boards/twin/shim`` and ``firmware/lib`` to the
FRONT of ``sys.path`` (shim first), appends the repo root at the END if missing (so the
shim can import its accountant ``boards.twin.heap``), and installs ``gc.mem_free`` /
``gc.mem_alloc`` (absent in CPython) reporting from the accountant.  Nothing is
shadowed globally except by this explicit call: CPython's ``time``, ``os`` and ``gc``
modules are never replaced (see ``patched_time``).
"""

import gc
import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHIM = os.path.join(REPO, "boards", "twin", "shim")
FIRMWARE_LIB = os.path.join(REPO, "firmware", "lib")


def activate():
    """Idempotently put the shim and firmware/lib at the front of sys.path."""
    for p in (FIRMWARE_LIB, SHIM):          # inserted in reverse: SHIM ends up first
        while p in sys.path:
            sys.path.remove(p)
        sys.path.insert(0, p)
    if REPO not in sys.path:
        sys.path.append(REPO)
    install_gc()
    quiet_numpy()
    return [SHIM, FIRMWARE_LIB]


def quiet_numpy():
    """numpy's floating-point warnings off in the calling thread (numpy keeps this state per
    thread/context).  ulab never warns (inf and nan are plain values there); the shim's operators
    used to enter ``np.errstate(all="ignore")`` around every operation, which cost about as much
    as the operation itself, so a thread that runs flight code sets it once (activate(), and the
    mission runner in its own thread).  Values are not affected: errstate only decides whether
    numpy reports an inf/nan it has made."""
    import numpy
    numpy.seterr(all="ignore")


def install_gc():
    """Give CPython's gc the CircuitPython functions mem_free()/mem_alloc() (from the accountant)."""
    from boards.twin import heap
    if getattr(gc, "mem_free", None) is not heap.mem_free:
        gc.mem_free = heap.mem_free
        gc.mem_alloc = heap.mem_alloc


# --------------------------------------------------------------------------------------
# The twin's clock.  CircuitPython's time functions are derived from the SAMD51 RTC
# (16384 counts/s, 1/1024-s ticks): monotonic_ns() has ~61 µs granularity, monotonic()
# is a 30-bit float of whole milliseconds (resolution degrades with uptime), and
# supervisor.ticks_ms() wraps at 2**29.  Flight code calls time.monotonic_ns() etc.;
# the real CPython ``time`` module is patched only inside ``patched_time()`` (used by
# ``python -m boards.twin.run`` and by tests/twins that want it), never globally.

import contextlib  # noqa: E402
import time as _time  # noqa: E402

RTC_HZ = 16384                  # monotonic_ns granularity 1e9/16384 ns ≈ 61.04 µs
TICK_HZ = 1024                  # supervisor tick
TICKS_PERIOD = 1 << 29          # supervisor.ticks_ms() wraps here
TICKS_OFFSET = TICKS_PERIOD - 65536   # first wrap ~65.5 s after power-on
J2000_UNIX_S = 946728000        # 2000-01-01T12:00:00 UTC
_real_monotonic_ns = _time.monotonic_ns
_real_sleep = _time.sleep


class Clock:
    """Time since power-on as the board sees it.

    ``simulated=True`` (default): time stands still until :meth:`advance`/:meth:`set`
    or a flight-code ``time.sleep`` (which advances it, and calls ``on_sleep``).
    ``simulated=False``: real elapsed time (``time.monotonic_ns`` of the host).
    """

    def __init__(self, simulated=True, start_ns=0, rtc_unix_s=J2000_UNIX_S):
        self.simulated = bool(simulated)
        self._t = int(start_ns)
        self._real0 = _real_monotonic_ns() - int(start_ns)
        self.rtc_unix_s = int(rtc_unix_s)    # RTC reading (Unix s) at power-on
        self.on_sleep = None                 # callable(t_from_ns, t_to_ns) for the twin

    # exact time (not what the board reports)
    def now_ns(self):
        if self.simulated:
            return self._t
        return _real_monotonic_ns() - self._real0

    def advance(self, dt_ns):
        if not self.simulated:
            raise RuntimeError("cannot advance a real-time clock")
        dt_ns = int(dt_ns)
        if dt_ns < 0:
            raise ValueError("clock cannot run backwards (dt_ns=%d)" % dt_ns)
        self._t += dt_ns
        _check_watchdog()

    def set(self, t_ns):
        if int(t_ns) < self.now_ns():
            raise ValueError("clock cannot run backwards")
        self.advance(int(t_ns) - self._t)

    # what CircuitPython reports
    def monotonic_ns(self):
        t = self.now_ns()
        return (t * RTC_HZ // 1_000_000_000) * 1_000_000_000 // RTC_HZ

    def ticks_ms64(self):
        return (self.now_ns() * TICK_HZ // 1_000_000_000) * 1000 // TICK_HZ

    def monotonic(self):
        return float30(self.ticks_ms64() / 1000.0)

    def ticks_ms(self):
        return (self.ticks_ms64() + TICKS_OFFSET) % TICKS_PERIOD

    def time(self):
        """time.time() on CircuitPython: an int of RTC seconds."""
        return self.rtc_unix_s + self.now_ns() // 1_000_000_000

    def sleep(self, seconds):
        if seconds < 0:
            raise ValueError("sleep length must be non-negative")
        if not self.simulated:
            _real_sleep(seconds)
            _check_watchdog()
            return
        t0 = self._t
        self.advance(int(round(seconds * 1e9)))
        if self.on_sleep is not None:
            self.on_sleep(t0, self._t)


def float30(x):
    """A Python float as CircuitPython's REPR_C 30-bit float (float32, low 2 bits cleared)."""
    import struct
    (u,) = struct.unpack("<I", struct.pack("<f", x))
    if (u & 0x7F800000) != 0x7F800000:
        u &= 0xFFFFFFFC
    return struct.unpack("<f", struct.pack("<I", u))[0]


clock = Clock()


def set_clock(new_clock):
    """Replace the process-wide twin clock (returns the old one)."""
    global clock
    old, clock = clock, new_clock
    return old


def _check_watchdog():
    wd = sys.modules.get("microcontroller")
    if wd is not None and hasattr(wd, "watchdog"):
        wd.watchdog._check()


@contextlib.contextmanager
def patched_time(clk=None):
    """Within the block, ``time.monotonic_ns/monotonic/sleep/time`` follow the twin clock.

    The real module object is patched and restored afterwards (process-wide while the
    block runs).  ``time.perf_counter`` etc. are left alone.
    """
    global clock
    old_clock = clock
    if clk is not None:
        clock = clk
    saved = {n: getattr(_time, n) for n in ("monotonic_ns", "monotonic", "sleep", "time")}
    _time.monotonic_ns = lambda: clock.monotonic_ns()
    _time.monotonic = lambda: clock.monotonic()
    _time.sleep = lambda s: clock.sleep(s)
    _time.time = lambda: clock.time()
    try:
        yield clock
    finally:
        for n, f in saved.items():
            setattr(_time, n, f)
        clock = old_clock


# --------------------------------------------------------------------------------------
# The CIRCUITPY drive.  Flight code opens device-absolute paths ("/adcs_config.json",
# "/sd/log.txt", "/flight").  Inside ``circuitpy_drive(root)`` those paths are mapped
# into the host folder ``root``; host paths are left alone.  A path "/X/..." is a drive
# path when it is "/", has a single component ("/file"), starts with "/sd", or when X
# exists in ``root`` (e.g. "/lib").  ``open``, ``os.stat/listdir/remove/unlink/rename/
# mkdir/rmdir/statvfs`` are patched for the block (process-wide while it runs).

import builtins as _builtins  # noqa: E402

_FS_FUNCS = ("stat", "listdir", "remove", "unlink", "rename", "mkdir", "rmdir", "statvfs")


def drive_path(path, root):
    """Host path of device path ``path`` on a drive rooted at ``root`` (unchanged if not a drive path)."""
    if not isinstance(path, str) or not path.startswith("/") or path.startswith("//"):
        return path
    parts = [p for p in path.split("/") if p]
    if not parts:
        return root
    if len(parts) == 1 or parts[0] == "sd" or os.path.lexists(os.path.join(root, parts[0])):
        return os.path.join(root, *parts)
    return path


@contextlib.contextmanager
def circuitpy_drive(root):
    """Within the block, device-absolute paths refer to files under ``root``."""
    root = os.path.abspath(root)
    os.makedirs(os.path.join(root, "sd"), exist_ok=True)
    real_open = _builtins.open
    saved = {n: getattr(os, n) for n in _FS_FUNCS if hasattr(os, n)}

    def _open(file, *args, **kwargs):
        return real_open(drive_path(file, root), *args, **kwargs)

    def _wrap1(f):
        def g(path=".", *args, **kwargs):
            return f(drive_path(path, root), *args, **kwargs)
        return g

    def _rename(src, dst):
        return saved["rename"](drive_path(src, root), drive_path(dst, root))

    _builtins.open = _open
    for n, f in saved.items():
        setattr(os, n, _rename if n == "rename" else _wrap1(f))
    try:
        yield root
    finally:
        _builtins.open = real_open
        for n, f in saved.items():
            setattr(os, n, f)


# --------------------------------------------------------------------------------------
# Imports the board can satisfy.  CircuitPython on the pycubed_v05 has exactly these modules
# (the "Included modules" of its board page in circuitpython-stubs 10.3.1, the core gc and
# micropython, and the frozen adafruit_register/neopixel); anything else (numpy, typing,
# itertools, functools, copy, datetime, logging, ...) raises ImportError on the device.
# The gate's lint (tests/twin/flightlint.py) uses the same list.

CIRCUITPY_MODULES = frozenset((
    "_asyncio _pixelmap adafruit_bus_device adafruit_pixelbuf aesio alarm analogio array atexit audiocore "
    "audioio audiomixer audiomp3 binascii bitbangio board builtins busio codeop collections countio "
    "digitalio errno floppyio frequencyio getpass i2ctarget io json locale math microcontroller msgpack "
    "neopixel_write nvm onewireio os pulseio pwmio rainbowio random re rotaryio rtc samd sdcardio select "
    "spitarget storage struct supervisor synthio sys time touchio traceback ulab usb_cdc usb_hid usb_midi "
    "warnings watchdog zlib "
    "gc micropython "
    "adafruit_register neopixel").split())


def _under(path, roots):
    path = os.path.abspath(path)
    for r in roots:
        if path == r or path.startswith(r + os.sep):
            return True
    return False


def _host_dirs():
    """Where CPython itself and installed packages live (never flight code, even when a root such
    as the repo folder contains the virtual environment)."""
    import site
    import sysconfig
    dirs = {sys.prefix, sys.base_prefix, sys.exec_prefix}
    for key in ("stdlib", "platstdlib", "purelib", "platlib"):
        p = sysconfig.get_paths().get(key)
        if p:
            dirs.add(p)
    try:
        dirs.update(site.getsitepackages())
    except AttributeError:
        pass
    return [os.path.abspath(d) for d in dirs if d]


@contextlib.contextmanager
def device_imports(roots):
    """Within the block, code whose file lies under one of ``roots`` (the script's folder,
    firmware/lib, the drive) may import only what the board has: a CircuitPython module
    (:data:`CIRCUITPY_MODULES`) or a module that itself lives under ``roots`` or the shim.
    Anything else raises ``ImportError`` naming the module, as on the device.  Imports made
    by the shim, the twin and the host Python (stdlib, site-packages) are never affected, even
    when a root contains them (a script in the repo folder: the venv lives there too)."""
    import importlib.util
    roots = [os.path.abspath(r) for r in roots]
    host = _host_dirs() + [os.path.join(REPO, "boards", "twin")]      # the shim and the twin itself
    allowed = roots + [SHIM]
    real_import = _builtins.__import__
    verdict = {}

    def _flight_file(f):
        return _under(f, roots) and not _under(f, host)

    def _ok(top):
        if top in CIRCUITPY_MODULES:
            return True
        if top not in verdict:
            ok = False
            try:
                spec = importlib.util.find_spec(top)
            except (ImportError, ValueError):
                spec = None
            if spec is not None:
                locs = list(spec.submodule_search_locations or []) + ([spec.origin] if spec.origin else [])
                ok = any(_under(loc, SHIM) or (_under(loc, allowed) and not _under(loc, host))
                         for loc in locs if loc and os.path.exists(loc))
            verdict[top] = ok
        return verdict[top]

    def _import(name, globals=None, locals=None, fromlist=(), level=0):
        if level == 0 and globals is not None:
            f = globals.get("__file__")
            if f and _flight_file(f) and not _ok(name.split(".")[0]):
                raise ImportError("no module named '%s' on the board (CircuitPython 9.2/10, pycubed_v05 has "
                                  "no such module; the twin refuses it)" % name)
        return real_import(name, globals, locals, fromlist, level)

    _builtins.__import__ = _import
    try:
        yield
    finally:
        _builtins.__import__ = real_import
