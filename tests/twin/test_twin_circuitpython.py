"""CircuitPython stand-ins: clock quantisation, supervisor ticks, busio fakes, digitalio,
microcontroller (nvm, watchdog, reset)."""

import time

import pytest

from boards.twin import shimpath
from boards.twin.shimpath import Clock, float30

H = 3600 * 10 ** 9


def steps_of_monotonic(clk, around_ns, span_ms=200):
    """Distinct increments of clk.monotonic() while time advances 1 ms at a time."""
    clk.set(around_ns)
    vals = []
    for _ in range(span_ms):
        vals.append(clk.monotonic())
        clk.advance(10 ** 6)
    return sorted({round(b - a, 9) for a, b in zip(vals, vals[1:]) if b != a})


@pytest.mark.parametrize("uptime_ns,step_s", [
    (H // 2, 0.001),                 # < 1.17 h: the 1-ms tick (steps of 1/1024 s ticks rounded to ms)
    (int(1.5 * H), 2 ** -9),         # 1.17-2.3 h: 1.95 ms
    (3 * H, 2 ** -8),                # 3 h: 3.9 ms (adafruit/circuitpython#1290)
    (24 * H, 2 ** -5),               # 1 day: 31 ms
    (7 * 24 * H, 0.25),              # 1 week: 0.25 s
])
def test_monotonic_quantises_like_a_30bit_float(uptime_ns, step_s):
    clk = Clock(simulated=True)
    span = max(200, int(step_s * 1000 * 8))
    steps = steps_of_monotonic(clk, uptime_ns, span_ms=span)
    if step_s == 0.001:
        # 1-ms ticks seen through a float with 0.49-ms spacing at 30 min: error < 1 ms
        assert min(steps) >= 0.00097 and max(steps) <= 0.00196, steps
        clk = Clock(simulated=True, start_ns=uptime_ns)
        assert abs(clk.monotonic() - clk.ticks_ms64() / 1000.0) < 0.001
    else:
        assert steps == [step_s], steps


def test_float30_drops_two_low_bits():
    assert float30(1.0 + 2 ** -23) == 1.0
    assert float30(1.0 + 2 ** -21) == 1.0 + 2 ** -21
    assert float30(-1.0 - 2 ** -22) == -1.0          # toward zero


def test_monotonic_ns_granularity_61us():
    clk = Clock(simulated=True)
    clk.advance(10 ** 9 + 30_000)
    assert clk.monotonic_ns() == 10 ** 9               # 30 us is below one 61.035-us RTC count
    clk.advance(40_000)
    assert clk.monotonic_ns() == 10 ** 9 + 61035       # one count of 1/16384 s
    assert isinstance(clk.monotonic_ns(), int)


def test_ticks_ms_wraps_at_2_29_about_65_s_after_boot():
    clk = Clock(simulated=True)
    t0 = clk.ticks_ms()
    assert 0 < t0 < 2 ** 29
    clk.set(65 * 10 ** 9)
    assert clk.ticks_ms() > t0
    clk.set(66 * 10 ** 9)
    assert clk.ticks_ms() < 1000                       # wrapped
    assert (clk.ticks_ms() - t0) % 2 ** 29 == 66000    # wrap-safe difference (1/1024-s ticks -> ms)


def test_patched_time_follows_twin_clock_and_restores():
    real = time.monotonic_ns
    clk = Clock(simulated=True, start_ns=5 * 10 ** 9)
    slept = []
    clk.on_sleep = lambda a, b: slept.append(b - a)
    import supervisor
    with shimpath.patched_time(clk):
        t0 = time.monotonic_ns()
        time.sleep(0.25)                               # returns at once, advances sim time
        assert time.monotonic_ns() - t0 == 250_000_000 or abs(time.monotonic_ns() - t0 - 250_000_000) < 61036
        assert time.monotonic() == pytest.approx(5.25, abs=2e-3)
        assert isinstance(time.time(), int)            # CircuitPython's time.time() is an int
        assert supervisor.ticks_ms() == clk.ticks_ms()
    assert slept == [250_000_000]
    assert time.monotonic_ns is real


def test_clock_rejects_going_backwards():
    clk = Clock(simulated=True, start_ns=10)
    with pytest.raises(ValueError, match="backwards"):
        clk.set(5)
    with pytest.raises(RuntimeError, match="real-time"):
        Clock(simulated=False).advance(1)


# --- busio ------------------------------------------------------------------------------
@pytest.fixture
def bus():
    import board
    import busio
    busio.detach_all()
    i2c = busio.I2C(board.SCL2, board.SDA2)
    yield busio, i2c
    i2c.deinit()
    busio.detach_all()


def test_register_device_round_trip(bus):
    busio, i2c = bus
    import board
    dev = busio.attach_i2c(board.SCL2, board.SDA2, busio.RegisterDevice(0x49, size=32))
    dev.regs[0x0C:0x0E] = b"\x34\x12"
    assert i2c.try_lock()
    assert i2c.scan() == [0x49]
    buf = bytearray(2)
    i2c.writeto_then_readfrom(0x49, bytes([0x0C]), buf)
    assert bytes(buf) == b"\x34\x12"
    i2c.writeto(0x49, bytes([0x03, 0xAA, 0xBB]))       # register write with auto-increment
    assert dev.regs[3:5] == b"\xaa\xbb"
    i2c.writeto(0x49, bytes([0x03]))
    out = bytearray(4)
    i2c.readfrom_into(0x49, out, start=1, end=3)
    assert bytes(out) == b"\x00\xaa\xbb\x00"
    with pytest.raises(OSError) as e:
        i2c.writeto(0x50, b"\x00")
    assert e.value.errno == 19
    dev.fail_next = 1
    with pytest.raises(OSError):
        i2c.readfrom_into(0x49, out)
    i2c.unlock()


def test_i2c_needs_the_lock_and_bus_device_helper(bus):
    busio, i2c = bus
    import board
    from adafruit_bus_device.i2c_device import I2CDevice
    busio.attach_i2c(board.SCL2, board.SDA2, busio.RegisterDevice(0x66, size=8))
    with pytest.raises(RuntimeError, match="requires lock"):
        i2c.writeto(0x66, b"\x00\x01")
    d = I2CDevice(i2c, 0x66)
    with d:
        d.write(bytes([0x01, 0x7F]))
        r = bytearray(1)
        d.write_then_readinto(bytes([0x01]), r)
    assert r[0] == 0x7F
    with pytest.raises(ValueError, match="No I2C device"):
        I2CDevice(i2c, 0x10)


def test_board_pins_and_singleton():
    import board
    import microcontroller
    assert board.board_id == "pycubed_v05"
    assert board.SDA2 is board.TX2 is microcontroller.pin.PA17
    assert board.SCL is microcontroller.pin.PB13
    i2c = board.I2C()
    assert i2c is board.I2C()
    i2c.deinit()                                 # frees SCL/SDA for busio.I2C(board.SCL, board.SDA) ...
    assert board.I2C() is not i2c                # ... and the next board.I2C() is a new bus, as on the device
    board.I2C().deinit()
    import busio
    busio.I2C(board.SCL, board.SDA).deinit()     # the pins are free again (no leak into other tests)


def test_digitalio_and_spi_chip_select():
    import board
    import busio
    import digitalio
    from adafruit_bus_device.spi_device import SPIDevice

    class Echo:
        def transfer(self, out):
            return bytes((b ^ 0xFF) for b in out)

    busio.attach_spi(board.RF2_CS, Echo())
    cs = digitalio.DigitalInOut(board.RF2_CS)
    spi = busio.SPI(board.SCK, board.MOSI, board.MISO)
    dev = SPIDevice(spi, cs)
    assert cs.value is True                              # idle high
    with dev as s:
        inb = bytearray(2)
        s.write_readinto(b"\x0f\xf0", inb)
    assert bytes(inb) == b"\xf0\x0f"
    with pytest.raises(AttributeError, match="input"):
        cs.switch_to_input()
        cs.value = True
    cs.deinit()
    busio.detach_all()


def test_nvm_watchdog_and_reset():
    import microcontroller
    import watchdog
    assert len(microcontroller.nvm) == 8192
    microcontroller.nvm[0:2] = b"\x01\x02"
    with pytest.raises(ValueError, match="different lengths"):
        microcontroller.nvm[0:2] = b"\x01"
    with pytest.raises(AttributeError):
        microcontroller.nvm.append(1)
    assert isinstance(microcontroller.cpu.temperature, float)
    with pytest.raises(microcontroller.TwinReset):
        microcontroller.reset()
    clk = Clock(simulated=True)
    with shimpath.patched_time(clk):
        wd = microcontroller.watchdog
        wd.feed()                                   # off: silently nothing, as on the device
        with pytest.raises(ValueError, match="set watchdog.timeout"):
            wd.mode = watchdog.WatchDogMode.RESET   # the SAMD51 would run at 8 cycles (7.8 ms)
        wd.timeout = 2.0
        with pytest.raises(NotImplementedError, match="atmel-samd"):
            wd.mode = watchdog.WatchDogMode.RAISE   # not on this chip (WatchDogTimer.c)
        for bad in (16.5, 17, 16.384):
            with pytest.raises(ValueError, match="<= 16"):
                wd.timeout = bad
        with pytest.raises(ValueError, match=">= 0"):
            wd.timeout = -1
        assert not hasattr(wd, "deinit")            # CircuitPython 9/10: feed, timeout, mode only
        # the period: 2**ceil(log2(t * 1024)) cycles of 1.024 kHz
        for t, period in ((8, 8.0), (10, 16.0), (0.5, 0.5), (3, 4.0), (16, 16.0), (0, 8 / 1024)):
            wd.timeout = t
            assert wd.twin_period_s == period, t
        wd.timeout = 10
        wd.mode = watchdog.WatchDogMode.RESET
        time.sleep(15.0)                            # past the 10 s asked, inside the 16 s it runs
        wd.feed()
        with pytest.raises(microcontroller.TwinReset, match="watchdog"):
            time.sleep(16.5)
        assert microcontroller.cpu.reset_reason == microcontroller.ResetReason.WATCHDOG
    assert wd.mode is None


def test_twin_boot_counts_boots_and_sets_the_safe_mode_reason():
    import microcontroller
    import supervisor
    n0 = microcontroller.nvm[0]
    microcontroller.twin_boot("BROWNOUT", safe_mode="BROWNOUT")
    assert microcontroller.nvm[0] == (n0 + 1) & 0xFF           # CIRCUITPY_BOOT_COUNTER
    assert supervisor.runtime.safe_mode_reason == supervisor.SafeModeReason.BROWNOUT
    assert str(microcontroller.cpu.reset_reason) == "microcontroller.ResetReason.BROWNOUT"
    assert microcontroller.watchdog.mode is None
    microcontroller.twin_boot("POWER_ON")
    assert supervisor.runtime.safe_mode_reason == supervisor.SafeModeReason.NONE


def test_micropython_const_and_storage():
    import micropython
    import storage
    assert micropython.const(0x68) == 0x68
    storage.remount("/", readonly=False)
    with pytest.raises(OSError):
        storage.remount("/nope")


def test_circuitpy_drive_maps_device_paths_only(tmp_path):
    import os
    root = tmp_path / "CIRCUITPY"
    root.mkdir()
    (root / "lib").mkdir()
    host_file = tmp_path / "host.txt"
    host_file.write_text("host")
    with shimpath.circuitpy_drive(str(root)):
        with open("/adcs_config.json", "w") as f:
            f.write("{}")
        os.rename("/adcs_config.json", "/adcs_config.bak")
        with open("/sd/log.txt", "w") as f:
            f.write("x")
        assert sorted(os.listdir("/")) == ["adcs_config.bak", "lib", "sd"]
        os.stat("/lib")
        assert open(str(host_file)).read() == "host"      # host paths untouched
        os.remove("/adcs_config.bak")
    assert (root / "sd" / "log.txt").read_text() == "x"
    assert not os.path.exists("/adcs_config.bak") and not os.path.exists("/sd/log.txt")
    assert open is __builtins__["open"] if isinstance(__builtins__, dict) else open is __builtins__.open


def test_shim_names_shadow_nothing_installed():
    """The shim is at the front of sys.path for flight code (and stays there for the rest of a test
    session): none of its top-level names may hide a real module of the host Python or the venv."""
    import importlib.machinery
    import os
    import sys
    names = sorted({n[:-3] if n.endswith(".py") else n for n in os.listdir(shimpath.SHIM)
                    if not n.startswith(("_", ".")) and (n.endswith(".py") or
                                                        os.path.isdir(os.path.join(shimpath.SHIM, n)))})
    assert {"ulab", "board", "busio", "microcontroller", "supervisor"} <= set(names)
    others = [p for p in sys.path if os.path.abspath(p or ".") != shimpath.SHIM]
    hidden = {n: importlib.machinery.PathFinder.find_spec(n, others).origin for n in names
              if importlib.machinery.PathFinder.find_spec(n, others) is not None}
    assert not hidden, hidden
    for n in names:
        assert n not in sys.builtin_module_names, n
