# ams/TAOS TSL2561 light-to-digital converter as a sun-sensor diode.
#
# Adafruit-style register map (TSL2561 datasheet "Register Set", command byte =
# 0x80 | register, 0x20 word bit).  Unlike ``adafruit_tsl2561.lux`` this reads
# the raw channels and tells the three cases apart (pycubed-hardware.md 4.2):
#
# * dark: CH0 at or below ``dark_counts``  -> signal 0.0, valid;
# * saturated: CH0 or CH1 at the clip threshold of the integration time
#   -> invalid (the ADCS must not read it as dark);
# * lit: signal = CH0 / counts_am0 (1.0 = AM0 at normal incidence, C = 1).
try:
    from micropython import const
except ImportError:
    def const(x):
        return x

from i2cdev import RegisterDevice

_TSL2561_COMMAND_BIT = const(0x80)
_TSL2561_WORD_BIT = const(0x20)
_TSL2561_REGISTER_CONTROL = const(0x00)
_TSL2561_REGISTER_TIMING = const(0x01)
_TSL2561_REGISTER_ID = const(0x0A)
_TSL2561_REGISTER_CHAN0_LOW = const(0x0C)
_TSL2561_REGISTER_CHAN1_LOW = const(0x0E)
_TSL2561_CONTROL_POWERON = const(0x03)
_TSL2561_GAIN_16X = const(0x10)

# clip thresholds (raw counts) per integration code, from the Adafruit driver
_CLIP = (4900, 37000, 65000)

DARK = const(0)
LIT = const(1)
SATURATED = const(2)


class TSL2561:
    def __init__(self, i2c, address, integration=0, gain16=False, counts_am0=3000.0, dark_counts=2):
        self._dev = RegisterDevice(i2c, address)
        self._buf = bytearray(4)
        if integration not in (0, 1, 2):
            raise ValueError("TSL2561: integration must be 0 (13.7 ms), 1 (101 ms) or 2 (402 ms)")
        pid = self._dev.read_reg(_TSL2561_COMMAND_BIT | _TSL2561_REGISTER_ID)
        if (pid >> 4) != 0x05:     # data sheet says 0001, reality says 0101 (Adafruit)
            raise RuntimeError("TSL2561 at 0x%02x: part id 0x%02x, expected 0x5x" % (address, pid))
        self._dev.write_reg(_TSL2561_COMMAND_BIT | _TSL2561_REGISTER_CONTROL, _TSL2561_CONTROL_POWERON)
        self._dev.write_reg(_TSL2561_COMMAND_BIT | _TSL2561_REGISTER_TIMING,
                            integration | (_TSL2561_GAIN_16X if gain16 else 0))
        self.clip = _CLIP[integration]
        self.counts_am0 = float(counts_am0)
        self.dark_counts = dark_counts
        self.ch0 = 0
        self.ch1 = 0

    def read_raw(self):
        # Read CH0 (broadband) and CH1 (IR) into self.ch0/ch1.
        b = self._buf
        self._dev.read_into(_TSL2561_COMMAND_BIT | _TSL2561_WORD_BIT | _TSL2561_REGISTER_CHAN0_LOW, b, 4)
        self.ch0 = b[0] | (b[1] << 8)
        self.ch1 = b[2] | (b[3] << 8)

    def read_signal(self):
        # -> (state, signal): DARK/LIT with the normalised signal, or
        # SATURATED with 0.0.
        self.read_raw()
        if self.ch0 >= self.clip or self.ch1 >= self.clip:
            return SATURATED, 0.0
        if self.ch0 <= self.dark_counts:
            return DARK, 0.0
        return LIT, self.ch0 / self.counts_am0
