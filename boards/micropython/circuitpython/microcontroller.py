# CircuitPython's `microcontroller` on the MicroPython unix port, for the replay drive
# (boards/micropython/interp.py puts it there): what the flight code reads at boot.  The replay
# replays a twin mission that started at power-on, so the reset cause is POWER_ON; the NVM is an
# erased 8 KB page (the flight's store writes to the drive first, adcs/persist.py); the watchdog
# keeps its settings and counts feeds but never expires (the replay has no real time: the
# twin's boards/twin/shim/microcontroller.py is the one that checks the SAMD51 behaviour).


class ResetReason:
    POWER_ON = "microcontroller.ResetReason.POWER_ON"
    SOFTWARE = "microcontroller.ResetReason.SOFTWARE"
    WATCHDOG = "microcontroller.ResetReason.WATCHDOG"
    BROWNOUT = "microcontroller.ResetReason.BROWNOUT"


class _Cpu:
    reset_reason = ResetReason.POWER_ON


class _WatchDog:
    def __init__(self):
        self.timeout = 0.0
        self.mode = None
        self.feeds = 0

    def feed(self):
        if self.mode is not None:
            self.feeds += 1


cpu = _Cpu()
nvm = bytearray(b"\xff" * 8192)
watchdog = _WatchDog()


def reset():
    raise SystemExit("microcontroller.reset()")
