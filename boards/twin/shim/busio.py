"""CircuitPython ``busio`` stand-in with pluggable fake devices (desktop twin).

Fake I2C devices are attached per bus, keyed by the (SCL, SDA) pins and the 7-bit
address::

    import board, busio
    dev = busio.RegisterDevice(0x68, size=128)       # a register-map fake
    busio.attach_i2c(board.SCL, board.SDA, dev)
    i2c = busio.I2C(board.SCL, board.SDA)

A device is any object with ``address``, ``write(data: bytes)`` (one I2C write
transaction) and ``read(n) -> bytes`` (one read transaction).  ``writeto_then_readfrom``
is a write followed by a read (repeated start).  Like CircuitPython, transfers need the
lock (``RuntimeError: Function requires lock``) and a missing device raises
``OSError: [Errno 19] No such device``.  ``fail_next`` on a device injects bus errors.
"""

import sys as _sys

_I2C_DEVICES = {}   # (scl, sda) -> {address: device}
_SPI_DEVICES = {}   # cs pin -> device with transfer(out: bytes) -> bytes


def attach_i2c(scl, sda, device):
    """Attach a fake device to the I2C bus on (scl, sda) at ``device.address``."""
    addr = int(device.address)
    if not 0 <= addr <= 0x7F:
        raise ValueError("I2C address must be 7-bit, got 0x%x" % addr)
    _I2C_DEVICES.setdefault((scl, sda), {})[addr] = device
    return device


def detach_all():
    """Remove every fake device (tests call this in teardown)."""
    _I2C_DEVICES.clear()
    _SPI_DEVICES.clear()


def attach_spi(cs_pin, device):
    """Attach a fake SPI device selected by ``cs_pin`` (``transfer(out_bytes) -> in_bytes``)."""
    _SPI_DEVICES[cs_pin] = device
    return device


class RegisterDevice:
    """Register-map fake: a write sets the register pointer (first byte) and writes the
    rest from there; a read returns bytes from the pointer.  The pointer auto-increments.
    Override ``on_write(reg, value)`` / ``on_read(reg) -> int or None`` for live values."""

    def __init__(self, address, regs=None, size=256, auto_increment=True):
        self.address = int(address)
        self.regs = bytearray(size) if regs is None else bytearray(regs)
        self.pointer = 0
        self.auto_increment = auto_increment
        self.fail_next = 0          # raise OSError(5) on the next N transactions
        self.log = []               # ('w', bytes) / ('r', bytes)

    def _maybe_fail(self):
        if self.fail_next:
            self.fail_next -= 1
            raise OSError(5, "Input/output error")

    def on_write(self, reg, value):
        self.regs[reg] = value

    def on_read(self, reg):
        return None

    def write(self, data):
        self._maybe_fail()
        data = bytes(data)
        self.log.append(("w", data))
        if not data:
            return
        self.pointer = data[0] % len(self.regs)
        for b in data[1:]:
            self.on_write(self.pointer, b)
            if self.auto_increment:
                self.pointer = (self.pointer + 1) % len(self.regs)

    def read(self, n):
        self._maybe_fail()
        out = bytearray(n)
        for i in range(n):
            v = self.on_read(self.pointer)
            out[i] = self.regs[self.pointer] if v is None else (v & 0xFF)
            if self.auto_increment:
                self.pointer = (self.pointer + 1) % len(self.regs)
        self.log.append(("r", bytes(out)))
        return bytes(out)


def _span(buf, start, end):
    n = len(buf)
    end = n if end > n else end
    if start < 0 or start > end:
        raise ValueError("start/end out of range")
    return start, end


class I2C:
    """busio.I2C(scl, sda, *, frequency=100000, timeout=255)."""

    def __init__(self, scl, sda, *, frequency=100000, timeout=255):
        if scl is sda:
            raise ValueError("Invalid pins")
        key = (scl, sda)
        if key in _OPEN:
            raise ValueError("%r in use" % (scl,))
        self._key = key
        self.frequency = frequency
        self._locked = False
        self._deinited = False
        _OPEN.add(key)

    def deinit(self):
        if not self._deinited:
            _OPEN.discard(self._key)
            self._deinited = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.deinit()

    def _check(self):
        if self._deinited:
            raise ValueError("Object has been deinitialized and can no longer be used. Create a new object.")
        if not self._locked:
            raise RuntimeError("Function requires lock")

    def _dev(self, address):
        dev = _I2C_DEVICES.get(self._key, {}).get(address)
        if dev is None:
            raise OSError(19, "No such device")
        return dev

    def try_lock(self):
        if self._deinited:
            raise ValueError("Object has been deinitialized and can no longer be used. Create a new object.")
        if self._locked:
            return False
        self._locked = True
        return True

    def unlock(self):
        self._locked = False

    def probe(self, address):
        self._check()
        return address in _I2C_DEVICES.get(self._key, {})

    def scan(self):
        self._check()
        return sorted(_I2C_DEVICES.get(self._key, {}))

    def readfrom_into(self, address, buffer, *, start=0, end=_sys.maxsize):
        self._check()
        s, e = _span(buffer, start, end)
        data = self._dev(address).read(e - s)
        buffer[s:e] = data

    def writeto(self, address, buffer, *, start=0, end=_sys.maxsize):
        self._check()
        s, e = _span(buffer, start, end)
        self._dev(address).write(bytes(buffer[s:e]))

    def writeto_then_readfrom(self, address, out_buffer, in_buffer, *, out_start=0, out_end=_sys.maxsize,
                              in_start=0, in_end=_sys.maxsize):
        self._check()
        s, e = _span(out_buffer, out_start, out_end)
        si, ei = _span(in_buffer, in_start, in_end)
        dev = self._dev(address)
        dev.write(bytes(out_buffer[s:e]))
        in_buffer[si:ei] = dev.read(ei - si)


_OPEN = set()


class SPI:
    """busio.SPI(clock, MOSI=None, MISO=None, half_duplex=False); the device is chosen by
    whichever attached chip-select pin is currently driven low (digitalio)."""

    def __init__(self, clock, MOSI=None, MISO=None, half_duplex=False):
        self._locked = False
        self._deinited = False
        self.frequency = 100000
        self._pins = (clock, MOSI, MISO)

    def deinit(self):
        self._deinited = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.deinit()

    def configure(self, *, baudrate=100000, polarity=0, phase=0, bits=8):
        self._check()
        self.frequency = baudrate

    def try_lock(self):
        if self._locked:
            return False
        self._locked = True
        return True

    def unlock(self):
        self._locked = False

    def _check(self):
        if self._deinited:
            raise ValueError("Object has been deinitialized and can no longer be used. Create a new object.")
        if not self._locked:
            raise RuntimeError("Function requires lock")

    def _selected(self):
        import digitalio
        for pin, dev in _SPI_DEVICES.items():
            if digitalio._pin_level(pin) is False:
                return dev
        return None

    def _xfer(self, out):
        dev = self._selected()
        if dev is None:
            return bytes(len(out))
        r = bytes(dev.transfer(bytes(out)))
        if len(r) != len(out):
            raise RuntimeError("fake SPI device returned %d bytes for %d" % (len(r), len(out)))
        return r

    def write(self, buffer, *, start=0, end=_sys.maxsize):
        self._check()
        s, e = _span(buffer, start, end)
        self._xfer(buffer[s:e])

    def readinto(self, buffer, *, start=0, end=_sys.maxsize, write_value=0):
        self._check()
        s, e = _span(buffer, start, end)
        buffer[s:e] = self._xfer(bytes([write_value]) * (e - s))

    def write_readinto(self, out_buffer, in_buffer, *, out_start=0, out_end=_sys.maxsize, in_start=0,
                       in_end=_sys.maxsize):
        self._check()
        s, e = _span(out_buffer, out_start, out_end)
        si, ei = _span(in_buffer, in_start, in_end)
        if e - s != ei - si:
            raise ValueError("buffer slices must be of equal length")
        in_buffer[si:ei] = self._xfer(out_buffer[s:e])


class UART:
    """busio.UART stand-in: bytes written are kept in ``twin_tx``; feed input with ``twin_feed``."""

    class Parity:
        ODD = "ODD"
        EVEN = "EVEN"

    def __init__(self, tx=None, rx=None, *, rts=None, cts=None, rs485_dir=None, rs485_invert=False,
                 baudrate=9600, bits=8, parity=None, stop=1, timeout=1, receiver_buffer_size=64):
        self.baudrate = baudrate
        self.timeout = timeout
        self.twin_tx = bytearray()
        self._rx = bytearray()

    def twin_feed(self, data):
        self._rx.extend(data)

    @property
    def in_waiting(self):
        return len(self._rx)

    def read(self, nbytes=None):
        if not self._rx:
            return None
        n = len(self._rx) if nbytes is None else nbytes
        out, self._rx = bytes(self._rx[:n]), self._rx[n:]
        return out

    def readinto(self, buf):
        d = self.read(len(buf))
        if d is None:
            return None
        buf[:len(d)] = d
        return len(d)

    def readline(self):
        i = self._rx.find(b"\n")
        if i < 0:
            return self.read()
        return self.read(i + 1)

    def write(self, buf):
        self.twin_tx.extend(buf)
        return len(buf)

    def reset_input_buffer(self):
        self._rx = bytearray()

    def deinit(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.deinit()
