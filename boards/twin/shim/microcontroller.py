"""CircuitPython ``microcontroller`` stand-in for the desktop twin (pycubed_v05, SAMD51J19A).

Signatures follow circuitpython-stubs.  Twin extras (not on the device) are prefixed
``twin_`` or documented: ``TwinReset`` is raised by ``reset()`` and by an expired
watchdog in RESET mode so the runner can stop the script like a reboot would.
"""



def _clock():
    # imported lazily so that board/busio/microcontroller also load under real MicroPython
    from boards.twin import shimpath
    return shimpath.clock

NVM_SIZE = 8192   # CIRCUITPY_INTERNAL_NVM_SIZE for pycubed_v05 (pycubed-hardware.md §1)


class TwinReset(SystemExit):
    """The board would reset here (microcontroller.reset() or a watchdog RESET)."""


class Pin:
    """A microcontroller pin (compared by identity, like on the device)."""

    __slots__ = ("_name",)

    def __init__(self, name):
        self._name = name

    def __repr__(self):
        return "microcontroller.pin.%s" % self._name

    def __hash__(self):
        return hash(self._name)


class _PinNamespace:
    pass


pin = _PinNamespace()
for _n in ("PA02 PA04 PA05 PA06 PA07 PA12 PA13 PA14 PA15 PA16 PA17 PA18 PA19 PA20 PA21 PA22 PA23 PA27 "
           "PB00 PB01 PB02 PB03 PB04 PB05 PB06 PB07 PB08 PB09 PB12 PB13 PB14 PB15 PB16 PB17 PB22 PB23 "
           "PB30 PB31").split():
    setattr(pin, _n, Pin(_n))


class ResetReason:
    POWER_ON = "microcontroller.ResetReason.POWER_ON"
    BROWNOUT = "microcontroller.ResetReason.BROWNOUT"
    SOFTWARE = "microcontroller.ResetReason.SOFTWARE"
    DEEP_SLEEP_ALARM = "microcontroller.ResetReason.DEEP_SLEEP_ALARM"
    RESET_PIN = "microcontroller.ResetReason.RESET_PIN"
    WATCHDOG = "microcontroller.ResetReason.WATCHDOG"
    UNKNOWN = "microcontroller.ResetReason.UNKNOWN"
    RESCUE_DEBUG = "microcontroller.ResetReason.RESCUE_DEBUG"


class RunMode:
    NORMAL = "NORMAL"
    SAFE_MODE = "SAFE_MODE"
    UF2 = "UF2"
    BOOTLOADER = "BOOTLOADER"


class Processor:
    """``microcontroller.cpu``: the twin sets ``temperature``/``voltage`` as it likes."""

    def __init__(self):
        self.frequency = 120000000
        self.temperature = 25.0
        self.voltage = 3.3
        self.reset_reason = ResetReason.POWER_ON
        self.uid = bytearray(b"\x50\x59\x43\x55\x42\x45\x44\x30\x35\x54\x57\x49\x4e\x00\x00\x01")


cpu = Processor()
cpus = (cpu,)


class _NVM(bytearray):
    """Fixed-size byte array like nvm.ByteArray (slices must keep the length)."""

    def __setitem__(self, key, value):
        if isinstance(key, slice):
            n = len(range(*key.indices(len(self))))
            if len(value) != n:
                raise ValueError("Slice and value different lengths.")
        bytearray.__setitem__(self, key, value)
        self.twin_writes += 1

    def __delitem__(self, key):
        raise TypeError("'ByteArray' object doesn't support item deletion")

    def _fixed(self, *a, **k):
        raise AttributeError("nvm.ByteArray has a fixed size")

    append = extend = insert = pop = remove = clear = _fixed

    def __iadd__(self, other):
        raise TypeError("nvm.ByteArray has a fixed size")


nvm = _NVM(NVM_SIZE)
nvm.twin_writes = 0   # how many writes (flash erase/rewrite cycles on the device)


class WatchDogTimer:
    """``microcontroller.watchdog`` as the atmel-samd port implements it (CircuitPython 9/10,
    ports/atmel-samd/common-hal/watchdog/WatchDogTimer.c), checked against the twin clock:

    * ``timeout`` is a float of seconds, at most 16 (ValueError above: the device's check is
      ``int(timeout) <= 16``; the twin refuses 16 < t < 17 too, which would program a reserved
      period); setting it feeds and, in RESET mode, reprograms the period;
    * the hardware period is 2**ceil(log2(timeout * 1024)) cycles of the 1.024 kHz clock (at
      least 8): 8 s is exact, 10 s gives 16 s, 0.5 s gives 0.5 s; ``twin_period_s`` reports it,
      and expiry is checked against it;
    * ``mode``: ``WatchDogMode.RESET`` or None; ``RAISE`` raises NotImplementedError (not on
      this chip); RESET without a timeout set is refused (the device would run at 8 cycles,
      7.8 ms, and reset at once);
    * ``feed()`` silently does nothing when the watchdog is off; there is no ``deinit`` (set
      ``mode = None``).
    An expiry in RESET mode sets ``cpu.reset_reason = WATCHDOG`` and raises :class:`TwinReset`.
    """

    def __init__(self):
        self._timeout = 0.0
        self._set = False
        self._mode = None
        self._last = 0

    @property
    def timeout(self):
        return self._timeout

    @timeout.setter
    def timeout(self, value):
        value = float(value)
        if int(value) < 0:
            raise ValueError("timeout must be >= 0")
        if value > 16:
            raise ValueError("timeout must be <= 16")
        self._timeout = value
        self._set = True
        self._last = _clock().now_ns()

    @property
    def twin_period_s(self):
        cyc = max(8, int(self._timeout * 1024))
        return (1 << (cyc - 1).bit_length()) / 1024.0

    @property
    def mode(self):
        return self._mode

    @mode.setter
    def mode(self, value):
        import watchdog
        if value is None:
            self._mode = None
            return
        if value == watchdog.WatchDogMode.RAISE:
            raise NotImplementedError("watchdog RAISE mode is not implemented on atmel-samd (SAMD51)")
        if value != watchdog.WatchDogMode.RESET:
            raise TypeError("mode must be WatchDogMode.RESET or None")
        if not self._set:
            raise ValueError("set watchdog.timeout before watchdog.mode (the SAMD51 would reset within 8 ms)")
        if self._mode is None:
            self._last = _clock().now_ns()
        self._mode = value

    def feed(self):
        if self._mode is None:
            return
        self._check()
        self._last = _clock().now_ns()

    def _check(self):
        if self._mode is None:
            return
        if _clock().now_ns() - self._last > self.twin_period_s * 1e9:
            self._mode = None
            cpu.reset_reason = ResetReason.WATCHDOG
            raise TwinReset("watchdog expired (RESET)")

    def _twin_off(self):
        # a reset of the chip: the watchdog is off until the code arms it again
        self._mode = None
        self._set = False
        self._timeout = 0.0


watchdog = WatchDogTimer()
_next_run_mode = RunMode.NORMAL


def delay_us(delay):
    _clock().sleep(delay * 1e-6)


def disable_interrupts():
    pass


def enable_interrupts():
    pass


def on_next_reset(run_mode):
    global _next_run_mode
    _next_run_mode = run_mode


def reset():
    cpu.reset_reason = ResetReason.SOFTWARE
    raise TwinReset("microcontroller.reset()")


def twin_boot(reason, safe_mode=None):
    """Twin only: the chip comes out of a reset (``reason`` a ResetReason name).  The watchdog is
    off, the firmware's boot counter ``nvm[0]`` goes up by one (CIRCUITPY_BOOT_COUNTER, pycubed_v05;
    one page erase on the device) and ``supervisor.runtime.safe_mode_reason`` is set
    (``safe_mode``: a SafeModeReason name, e.g. "BROWNOUT", or None for a normal boot).  RAM is
    the runner's to clear (boards/twin/mission.py)."""
    import supervisor
    watchdog._twin_off()
    cpu.reset_reason = getattr(ResetReason, reason)
    nvm[0] = (nvm[0] + 1) & 0xFF
    supervisor.runtime.safe_mode_reason = getattr(supervisor.SafeModeReason, safe_mode or "NONE")
