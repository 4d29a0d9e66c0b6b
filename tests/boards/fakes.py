"""Fake register-map I2C devices on a busio.I2C stand-in, for the PyCubed
driver tests.  Each fake answers the datasheet protocol: a write of
[reg, value...] sets registers (auto-increment), a write of [reg] followed by
a read returns registers from reg on."""


class FakeI2C:
    """busio.I2C-compatible bus holding fake devices by address."""

    def __init__(self):
        self.devices = {}
        self.locked = False
        self.lock_refusals = 0      # try_lock() answers False this many times
        self.fail_addresses = set()  # devices that NACK (OSError)

    def attach(self, dev):
        self.devices[dev.address] = dev
        return dev

    def try_lock(self):
        if self.lock_refusals > 0:
            self.lock_refusals -= 1
            return False
        if self.locked:
            return False
        self.locked = True
        return True

    def unlock(self):
        assert self.locked, "unlock() without lock"
        self.locked = False

    def scan(self):
        return sorted(self.devices)

    def _dev(self, address):
        assert self.locked, "bus used without try_lock()"
        if address in self.fail_addresses or address not in self.devices:
            raise OSError(19, "No such device 0x%02x" % address)
        return self.devices[address]

    def writeto(self, address, buf, *, start=0, end=None):
        dev = self._dev(address)
        data = bytes(buf[start:end if end is not None else len(buf)])
        dev.write(data)

    def writeto_then_readfrom(self, address, out, in_, *, out_start=0, out_end=None, in_start=0, in_end=None):
        dev = self._dev(address)
        data = bytes(out[out_start:out_end if out_end is not None else len(out)])
        n = (in_end if in_end is not None else len(in_)) - in_start
        got = dev.read(data, n)
        for i in range(n):
            in_[in_start + i] = got[i]


class RegisterMap:
    """256 8-bit registers with auto-increment; subclasses hook writes."""

    def __init__(self, address):
        self.address = address
        self.regs = bytearray(256)
        self.writes = []           # (reg, value) in order

    def reg_of(self, cmd):
        return cmd

    def write(self, data):
        reg = self.reg_of(data[0])
        for i, v in enumerate(data[1:]):
            self.writes.append((reg + i, v))
            self.on_write(reg + i, v)

    def on_write(self, reg, value):
        self.regs[reg] = value

    def read(self, data, n):
        reg = self.reg_of(data[0])
        return bytes(self.regs[(reg + i) & 0xFF] for i in range(n))

    def set16(self, reg, value):
        value &= 0xFFFF
        self.regs[reg] = value & 0xFF
        self.regs[reg + 1] = value >> 8


class FakeBMX160(RegisterMap):
    def __init__(self, address=0x68, chip_id=0xD8):
        super().__init__(address)
        self.regs[0x00] = chip_id
        self.commands = []

    def on_write(self, reg, value):
        if reg == 0x7E:
            self.commands.append(value)
            return
        if reg == 0x00:
            return  # read-only
        self.regs[reg] = value

    def set_gyro_raw(self, x, y, z):
        self.set16(0x0C, x); self.set16(0x0E, y); self.set16(0x10, z)

    def set_mag_raw(self, x13, y13, z15):
        """Store de-justified values as the left-justified BMM150 words."""
        self.set16(0x04, x13 << 3); self.set16(0x06, y13 << 3); self.set16(0x08, z15 << 1)


class FakeTSL2561(RegisterMap):
    def __init__(self, address, part_id=0x50):
        super().__init__(address)
        self.regs[0x0A] = part_id

    def reg_of(self, cmd):
        assert cmd & 0x80, "TSL2561 command byte without COMMAND bit"
        return cmd & 0x0F

    def set_channels(self, ch0, ch1):
        self.set16(0x0C, ch0); self.set16(0x0E, ch1)


class FakeDRV8830(RegisterMap):
    def __init__(self, address):
        super().__init__(address)

    def on_write(self, reg, value):
        if reg == 0x01:
            if value & 0x80:
                self.regs[0x01] = 0
            return
        self.regs[reg] = value

    @property
    def vset(self):
        return self.regs[0] >> 2

    @property
    def in_bits(self):
        return self.regs[0] & 0x03


def thesis_buses():
    """Two buses populated like the thesis 1U (pycubed-hardware.md 3.1)."""
    i1, i2 = FakeI2C(), FakeI2C()
    imu = i1.attach(FakeBMX160())
    sun = [None] * 6
    coils = [None] * 6
    for j, (bus, addr) in enumerate(((i2, 0x49), (i1, 0x49), (i2, 0x39), (i1, 0x39), (i2, 0x29), (i1, 0x29))):
        sun[j] = bus.attach(FakeTSL2561(addr))
    for k, (bus, addr) in enumerate(((i2, 0x66), (i1, 0x66), (i2, 0x62), (i1, 0x64), (i2, 0x60), (i1, 0x60))):
        coils[k] = bus.attach(FakeDRV8830(addr))
    return i1, i2, imu, sun, coils
