"""CircuitPython ``supervisor`` stand-in driven by the twin clock (boards.twin.shimpath.clock)."""

from boards.twin import shimpath as _sp


class TwinReload(SystemExit):
    """supervisor.reload() was called (the board would restart code.py)."""


class RunReason:
    STARTUP = "STARTUP"
    AUTO_RELOAD = "AUTO_RELOAD"
    SUPERVISOR_RELOAD = "SUPERVISOR_RELOAD"
    REPL_RELOAD = "REPL_RELOAD"


class SafeModeReason:
    """CircuitPython 9/10 shared-bindings/supervisor/SafeModeReason.c (all of them)."""
    NONE = "supervisor.SafeModeReason.NONE"
    BROWNOUT = "supervisor.SafeModeReason.BROWNOUT"
    FLASH_WRITE_FAIL = "supervisor.SafeModeReason.FLASH_WRITE_FAIL"
    GC_ALLOC_OUTSIDE_VM = "supervisor.SafeModeReason.GC_ALLOC_OUTSIDE_VM"
    HARD_FAULT = "supervisor.SafeModeReason.HARD_FAULT"
    INTERRUPT_ERROR = "supervisor.SafeModeReason.INTERRUPT_ERROR"
    LVGL_OUT_OF_MEMORY = "supervisor.SafeModeReason.LVGL_OUT_OF_MEMORY"
    NLR_JUMP_FAIL = "supervisor.SafeModeReason.NLR_JUMP_FAIL"
    NO_CIRCUITPY = "supervisor.SafeModeReason.NO_CIRCUITPY"
    NO_HEAP = "supervisor.SafeModeReason.NO_HEAP"
    PROGRAMMATIC = "supervisor.SafeModeReason.PROGRAMMATIC"
    SDK_FATAL_ERROR = "supervisor.SafeModeReason.SDK_FATAL_ERROR"
    STACK_OVERFLOW = "supervisor.SafeModeReason.STACK_OVERFLOW"
    USB_BOOT_DEVICE_NOT_INTERFACE_ZERO = "supervisor.SafeModeReason.USB_BOOT_DEVICE_NOT_INTERFACE_ZERO"
    USB_TOO_MANY_ENDPOINTS = "supervisor.SafeModeReason.USB_TOO_MANY_ENDPOINTS"
    USB_TOO_MANY_INTERFACE_NAMES = "supervisor.SafeModeReason.USB_TOO_MANY_INTERFACE_NAMES"
    USER = "supervisor.SafeModeReason.USER"
    WATCHDOG = "supervisor.SafeModeReason.WATCHDOG"


class Runtime:
    def __init__(self):
        self.usb_connected = False
        self.serial_connected = False
        self.serial_bytes_available = 0
        self.run_reason = RunReason.STARTUP
        self.safe_mode_reason = SafeModeReason.NONE
        self.autoreload = True
        self.ble_workflow = False
        self.rgb_status_brightness = 255


runtime = Runtime()
_next_code = None


def ticks_ms():
    """Milliseconds since power-on plus an offset, wrapping at 2**29 (first wrap ~65 s)."""
    return _sp.clock.ticks_ms()


def reload():
    raise TwinReload("supervisor.reload()")


def set_next_code_file(filename, *, working_directory=None, reload_on_success=False, reload_on_error=False,
                       sticky_on_success=False, sticky_on_error=False, sticky_on_reload=False):
    global _next_code
    _next_code = filename


def get_previous_traceback():
    return None


def get_setting(key, default=None):
    return default


def disable_ble_workflow():
    runtime.ble_workflow = False
