# CircuitPython's `watchdog` module names on the MicroPython unix port (the replay drive; see
# microcontroller.py beside it).


class WatchDogMode:
    RAISE = "watchdog.WatchDogMode.RAISE"
    RESET = "watchdog.WatchDogMode.RESET"


class WatchDogTimeout(Exception):
    pass
