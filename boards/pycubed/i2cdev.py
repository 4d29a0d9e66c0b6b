# Minimal bounded I2C register access on a ``busio.I2C`` (no allocation per
# transfer, bounded bus lock).  Shared by the PyCubed drivers.
#
# Only these ``busio.I2C`` methods are used: ``try_lock()``, ``unlock()``,
# ``writeto(addr, buf, start=, end=)``, ``writeto_then_readfrom(addr, out, in_,
# out_start=, out_end=, in_start=, in_end=)``.
try:
    from micropython import const
except ImportError:  # desktop tests
    def const(x):
        return x

_LOCK_TRIES = const(200)


class I2CError(OSError):
    # Bus could not be locked or the device did not answer.
    pass


class RegisterDevice:
    # One device at ``address`` on ``i2c``; ``buf`` is a shared scratch.

    def __init__(self, i2c, address):
        self.i2c = i2c
        self.address = address
        self._b = bytearray(16)

    def _lock(self):
        i2c = self.i2c
        n = 0
        while not i2c.try_lock():
            n += 1
            if n >= _LOCK_TRIES:
                raise I2CError("I2C bus busy (0x%02x)" % self.address)

    def write_reg(self, reg, value):
        b = self._b
        b[0] = reg & 0xFF
        b[1] = value & 0xFF
        self._lock()
        try:
            self.i2c.writeto(self.address, b, start=0, end=2)
        finally:
            self.i2c.unlock()

    def read_into(self, reg, buf, n):
        # Read ``n`` bytes starting at register ``reg`` into buf[0:n].
        b = self._b
        b[0] = reg & 0xFF
        self._lock()
        try:
            self.i2c.writeto_then_readfrom(self.address, b, buf, out_start=0, out_end=1, in_start=0, in_end=n)
        finally:
            self.i2c.unlock()

    def read_reg(self, reg):
        b = self._b
        b[0] = reg & 0xFF
        self._lock()
        try:
            self.i2c.writeto_then_readfrom(self.address, b, b, out_start=0, out_end=1, in_start=8, in_end=9)
        finally:
            self.i2c.unlock()
        return b[8]


def s16(lo, hi):
    # Little-endian two's-complement int16 from two bytes (no allocation).
    v = lo | (hi << 8)
    if v >= 32768:
        v -= 65536
    return v
