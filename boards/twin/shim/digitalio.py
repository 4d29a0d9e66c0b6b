"""CircuitPython ``digitalio`` stand-in.  The twin reads/writes pin levels through
``twin_levels`` (pin -> bool) and ``twin_set_input(pin, level)``."""

twin_levels = {}     # driven/observed level per pin
_in_use = set()


def _pin_level(pin):
    return twin_levels.get(pin)


def twin_set_input(pin, level):
    """What an input pin reads (set by the twin / a test)."""
    twin_levels[pin] = bool(level)


class Direction:
    INPUT = "INPUT"
    OUTPUT = "OUTPUT"


class Pull:
    UP = "UP"
    DOWN = "DOWN"


class DriveMode:
    PUSH_PULL = "PUSH_PULL"
    OPEN_DRAIN = "OPEN_DRAIN"


class DigitalInOut:
    """digitalio.DigitalInOut(pin): input with no pull by default."""

    def __init__(self, pin):
        if pin in _in_use:
            raise ValueError("%r in use" % (pin,))
        _in_use.add(pin)
        self._pin = pin
        self._direction = Direction.INPUT
        self._pull = None
        self._drive = DriveMode.PUSH_PULL
        self._deinited = False

    def deinit(self):
        if not self._deinited:
            _in_use.discard(self._pin)
            self._deinited = True

    def deinited(self):
        return self._deinited

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.deinit()

    def _check(self):
        if self._deinited:
            raise ValueError("Object has been deinitialized and can no longer be used. Create a new object.")

    def switch_to_output(self, value=False, drive_mode=DriveMode.PUSH_PULL):
        self._check()
        self._direction = Direction.OUTPUT
        self._drive = drive_mode
        twin_levels[self._pin] = bool(value)

    def switch_to_input(self, pull=None):
        self._check()
        self._direction = Direction.INPUT
        self._pull = pull

    @property
    def direction(self):
        return self._direction

    @direction.setter
    def direction(self, value):
        if value == Direction.OUTPUT:
            self.switch_to_output()
        elif value == Direction.INPUT:
            self.switch_to_input()
        else:
            raise ValueError("invalid direction")

    @property
    def value(self):
        self._check()
        v = twin_levels.get(self._pin)
        if v is None:
            return self._pull == Pull.UP
        return v

    @value.setter
    def value(self, val):
        self._check()
        if self._direction != Direction.OUTPUT:
            raise AttributeError("Cannot set value when direction is input.")
        twin_levels[self._pin] = bool(val)

    @property
    def pull(self):
        return self._pull

    @pull.setter
    def pull(self, pul):
        if self._direction == Direction.OUTPUT:
            raise AttributeError("Pull not used when direction is output.")
        self._pull = pul

    @property
    def drive_mode(self):
        return self._drive

    @drive_mode.setter
    def drive_mode(self, mode):
        if self._direction != Direction.OUTPUT:
            raise AttributeError("Drive mode not used when direction is input.")
        self._drive = mode
