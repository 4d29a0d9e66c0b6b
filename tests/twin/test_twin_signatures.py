"""The CircuitPython stand-ins have CircuitPython's signatures (issue 2 §2).

Reference: the ``circuitpython-stubs`` 10.3.1 wheel on PyPI (``<module>-stubs/__init__.pyi``),
transcribed below for every call the flight code and the PyCubed board folder make (and
their neighbours). A keyword that exists only in the stand-in, or a renamed parameter,
would let desktop code pass that fails on the board, so the comparison is exact:
names, order, keyword-only marker and defaults.
"""

import importlib
import inspect
import sys

import pytest

from boards.twin import shimpath

shimpath.activate()

# (module, qualified name, parameters as written in circuitpython-stubs 10.3.1, self omitted)
STUBS = [
    ("busio", "I2C.__init__", "scl, sda, *, frequency=100000, timeout=255"),
    ("busio", "I2C.deinit", ""),
    ("busio", "I2C.probe", "address"),
    ("busio", "I2C.scan", ""),
    ("busio", "I2C.try_lock", ""),
    ("busio", "I2C.unlock", ""),
    ("busio", "I2C.readfrom_into", "address, buffer, *, start=0, end=sys.maxsize"),
    ("busio", "I2C.writeto", "address, buffer, *, start=0, end=sys.maxsize"),
    ("busio", "I2C.writeto_then_readfrom",
     "address, out_buffer, in_buffer, *, out_start=0, out_end=sys.maxsize, in_start=0, in_end=sys.maxsize"),
    ("busio", "SPI.__init__", "clock, MOSI=None, MISO=None, half_duplex=False"),
    ("busio", "SPI.configure", "*, baudrate=100000, polarity=0, phase=0, bits=8"),
    ("busio", "SPI.write", "buffer, *, start=0, end=sys.maxsize"),
    ("busio", "SPI.readinto", "buffer, *, start=0, end=sys.maxsize, write_value=0"),
    ("busio", "SPI.write_readinto",
     "out_buffer, in_buffer, *, out_start=0, out_end=sys.maxsize, in_start=0, in_end=sys.maxsize"),
    ("busio", "UART.read", "nbytes=None"),
    ("busio", "UART.write", "buf"),
    ("digitalio", "DigitalInOut.__init__", "pin"),
    ("digitalio", "DigitalInOut.switch_to_output", "value=False, drive_mode=DriveMode.PUSH_PULL"),
    ("digitalio", "DigitalInOut.switch_to_input", "pull=None"),
    ("digitalio", "DigitalInOut.deinit", ""),
    ("microcontroller", "delay_us", "delay"),
    ("microcontroller", "on_next_reset", "run_mode"),
    ("microcontroller", "reset", ""),
    ("supervisor", "reload", ""),
    ("supervisor", "set_next_code_file",
     "filename, *, working_directory=None, reload_on_success=False, reload_on_error=False, "
     "sticky_on_success=False, sticky_on_error=False, sticky_on_reload=False"),
    ("supervisor", "ticks_ms", ""),
    ("supervisor", "get_previous_traceback", ""),
    ("storage", "mount", "filesystem, mount_path, *, readonly=False"),
    ("storage", "umount", "mount"),
    ("storage", "remount", "mount_path, readonly=False, *, disable_concurrent_write_protection=False"),
    ("storage", "getmount", "mount_path"),
    ("watchdog", "WatchDogTimer.feed", ""),
    ("adafruit_bus_device.i2c_device", "I2CDevice.__init__", "i2c, device_address, probe=True"),
    ("adafruit_bus_device.i2c_device", "I2CDevice.readinto", "buffer, *, start=0, end=sys.maxsize"),
    ("adafruit_bus_device.i2c_device", "I2CDevice.write", "buffer, *, start=0, end=sys.maxsize"),
    ("adafruit_bus_device.i2c_device", "I2CDevice.write_then_readinto",
     "out_buffer, in_buffer, *, out_start=0, out_end=sys.maxsize, in_start=0, in_end=sys.maxsize"),
]


def _default(v, mod):
    if v is sys.maxsize:
        return "sys.maxsize"
    if mod.__name__ == "digitalio":
        for cls in ("DriveMode", "Pull", "Direction"):
            c = getattr(mod, cls, None)
            if c is not None:
                for k, x in vars(c).items():
                    if not k.startswith("_") and x is v:
                        return "%s.%s" % (cls, k)
    return repr(v)


def signature_text(obj, mod):
    parts, star = [], False
    for p in inspect.signature(obj).parameters.values():
        if p.name == "self":
            continue
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            parts.append(("*" if p.kind == p.VAR_POSITIONAL else "**") + p.name)
            continue
        if p.kind == p.KEYWORD_ONLY and not star:
            parts.append("*")
            star = True
        parts.append(p.name if p.default is p.empty else "%s=%s" % (p.name, _default(p.default, mod)))
    return ", ".join(parts)


@pytest.mark.parametrize("modname,qual,expected", STUBS, ids=["%s.%s" % (m, q) for m, q, _ in STUBS])
def test_stand_in_signature_matches_circuitpython_stubs(modname, qual, expected):
    mod = importlib.import_module(modname)
    obj = mod
    for part in qual.split("."):
        obj = getattr(obj, part)
    assert signature_text(obj, mod) == expected


def test_signature_text_sees_a_difference():
    """The comparison is not vacuous: an extra keyword or a renamed parameter changes the text."""
    import busio

    def readfrom_into(self, address, buf, *, start=0, end=sys.maxsize, stop=True):
        pass

    assert signature_text(readfrom_into, busio) != dict(
        (q, e) for m, q, e in STUBS if m == "busio")["I2C.readfrom_into"]


def test_watchdog_modes_and_microcontroller_watchdog():
    import microcontroller
    import watchdog
    assert {"RAISE", "RESET"} <= {k for k in vars(watchdog.WatchDogMode) if not k.startswith("_")}
    w = microcontroller.watchdog
    assert isinstance(w, watchdog.WatchDogTimer)
    assert hasattr(w, "timeout") and hasattr(w, "mode")
