"""adafruit_bus_device.i2c_device.I2CDevice stand-in (same signature and locking)."""

import sys as _sys


class I2CDevice:
    def __init__(self, i2c, device_address, probe=True):
        self.i2c = i2c
        self.device_address = device_address
        if probe:
            with self:
                if not self.i2c.probe(device_address):
                    raise ValueError("No I2C device at address: 0x%x" % device_address)

    def readinto(self, buffer, *, start=0, end=_sys.maxsize):
        self.i2c.readfrom_into(self.device_address, buffer, start=start, end=end)

    def write(self, buffer, *, start=0, end=_sys.maxsize):
        self.i2c.writeto(self.device_address, buffer, start=start, end=end)

    def write_then_readinto(self, out_buffer, in_buffer, *, out_start=0, out_end=_sys.maxsize, in_start=0,
                            in_end=_sys.maxsize):
        self.i2c.writeto_then_readfrom(self.device_address, out_buffer, in_buffer, out_start=out_start,
                                       out_end=out_end, in_start=in_start, in_end=in_end)

    def __enter__(self):
        while not self.i2c.try_lock():
            pass
        return self

    def __exit__(self, *exc):
        self.i2c.unlock()
        return False
