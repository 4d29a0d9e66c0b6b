# TI DRV8830 low-voltage H-bridge as a torque-coil driver.
#
# CONTROL register 0x00: VSET[7:2], IN2 bit 1, IN1 bit 0 (datasheet Sec. 7.6);
# V_out = 4 x 1.285 V x VSET / 64 = 0.0803 V x VSET, valid VSET 0x06..0x3F
# (64 codes, 6..63 usable).  IN1/IN2: 00 coast, 10 (IN1 = 1) forward,
# 01 reverse, 11 brake.  Polarity follows the datasheet (like CedarGrove's
# driver), NOT M. Holliday's small driver, which swaps FORWARD/REVERSE
# (pycubed-hardware.md Sec. 5).
try:
    from micropython import const
except ImportError:
    def const(x):
        return x

from i2cdev import RegisterDevice

_DRV8830_CONTROL = const(0x00)
_DRV8830_FAULT = const(0x01)
_FAULT_CLEAR = const(0x80)

COAST = const(0b00)
FORWARD = const(0b01)     # IN1 = 1, IN2 = 0
REVERSE = const(0b10)     # IN1 = 0, IN2 = 1
BRAKE = const(0b11)

VSET_MIN = const(0x06)
VSET_MAX = const(0x3F)
VOLTS_PER_STEP = 4 * 1.285 / 64.0


class DRV8830:
    def __init__(self, i2c, address):
        self._dev = RegisterDevice(i2c, address)
        self.vset = 0
        self.mode = COAST
        self.coast()
        self.clear_faults()

    def set(self, vset, mode):
        # Write VSET (clipped to 0x06..0x3F, or coast when below) and mode.
        if vset < VSET_MIN or mode == COAST:
            vset = 0
            mode = COAST
        elif vset > VSET_MAX:
            vset = VSET_MAX
        self.vset = vset
        self.mode = mode
        self._dev.write_reg(_DRV8830_CONTROL, (vset << 2) | mode)

    def set_volts(self, volts):
        # Signed voltage: > 0 forward, < 0 reverse; rounds to the 64 steps.
        n = int(abs(volts) / VOLTS_PER_STEP + 0.5)
        self.set(n, FORWARD if volts > 0 else REVERSE)
        return n

    def coast(self):
        self.vset = 0
        self.mode = COAST
        self._dev.write_reg(_DRV8830_CONTROL, 0)

    def fault(self):
        return self._dev.read_reg(_DRV8830_FAULT)

    def clear_faults(self):
        self._dev.write_reg(_DRV8830_FAULT, _FAULT_CLEAR)
