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
    POWER_ON = "POWER_ON"
    BROWNOUT = "BROWNOUT"
    SOFTWARE = "SOFTWARE"
    DEEP_SLEEP_ALARM = "DEEP_SLEEP_ALARM"
    RESET_PIN = "RESET_PIN"
    WATCHDOG = "WATCHDOG"
    UNKNOWN = "UNKNOWN"
    RESCUE_DEBUG = "RESCUE_DEBUG"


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
    """``microcontroller.watchdog``; expiry is checked against the twin clock."""

    def __init__(self):
        self._timeout = None
        self._mode = None
        self._last = 0

    @property
    def timeout(self):
        return self._timeout

    @timeout.setter
    def timeout(self, value):
        if value <= 0:
            raise ValueError("timeout must be positive")
        if value > 16.384:
            raise ValueError("timeout exceeds maximum (16.384 s on SAMD51)")
        self._timeout = float(value)
        self.feed()

    @property
    def mode(self):
        return self._mode

    @mode.setter
    def mode(self, value):
        import watchdog
        if value is not None and value not in (watchdog.WatchDogMode.RAISE, watchdog.WatchDogMode.RESET):
            raise TypeError("mode must be a WatchDogMode or None")
        if value is not None and self._timeout is None:
            raise ValueError("set watchdog.timeout before watchdog.mode")
        self._mode = value
        self.feed()

    def feed(self):
        self._check()
        self._last = _clock().now_ns()

    def deinit(self):
        self._mode = None

    def _check(self):
        if self._mode is None or self._timeout is None:
            return
        import watchdog
        if _clock().now_ns() - self._last > self._timeout * 1e9:
            mode, self._mode = self._mode, None
            if mode == watchdog.WatchDogMode.RESET:
                cpu.reset_reason = ResetReason.WATCHDOG
                raise TwinReset("watchdog expired (RESET)")
            raise watchdog.WatchDogTimeout("watchdog expired")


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
