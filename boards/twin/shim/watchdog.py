"""CircuitPython ``watchdog`` stand-in (the timer itself is ``microcontroller.watchdog``)."""


class WatchDogTimeout(Exception):
    """Raised when the watchdog expires in RAISE mode."""


class WatchDogMode:
    RAISE = "RAISE"
    RESET = "RESET"


def __getattr__(name):
    if name == "WatchDogTimer":
        import microcontroller
        return type(microcontroller.watchdog)
    raise AttributeError("module 'watchdog' has no attribute %r" % name)
