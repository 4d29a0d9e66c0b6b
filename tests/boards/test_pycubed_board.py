"""PyCubed drivers and Board against fake register-map devices (datasheet
protocols), checked against independent references (scipy rotations, the
datasheet scale formulas)."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fakes import FakeBMX160, FakeI2C, FakeTSL2561, thesis_buses


class Clock:
    def __init__(self):
        self.t = 5_000_000_000
        self.slept = []

    def mono(self):
        return self.t

    def sleep(self, s):
        self.slept.append(s)
        self.t += int(round(s * 1e9))


def make_board():
    import adcs_board
    i1, i2, imu, sun, coils = thesis_buses()
    clk = Clock()
    b = adcs_board.Board(i1, i2, sleep=clk.sleep, monotonic_ns=clk.mono, epoch_ns=10**18)
    return b, i1, i2, imu, sun, coils, clk


R_BP = Rotation.from_euler("y", 45, degrees=True).as_matrix()   # panel -> body, independent of pycubed_def


def test_all_devices_found_and_bmx_initialised():
    b, i1, i2, imu, sun, coils, clk = make_board()
    assert all(b.hardware.values()), b.errors
    assert len(b.hardware) == 1 + 6 + 6
    # soft reset first, then accel/gyro normal mode and the mag interface (datasheet CMD codes)
    assert imu.commands[0] == 0xB6
    assert 0x15 in imu.commands and 0x1A in imu.commands
    assert imu.regs[0x43] == 0x02          # GYR_RANGE = +-500 deg/s
    assert not i1.locked and not i2.locked


def test_gyro_scale_and_rotation_into_body():
    b, i1, i2, imu, *_ = make_board()
    # 65.536 LSB per deg/s at +-500 deg/s: 656 LSB ~ 10.01 deg/s
    imu.set_gyro_raw(656, -328, 0)
    out = [0.0, 0.0, 0.0]
    assert b.read_gyro(out)
    w_S = np.radians(np.array([656, -328, 0]) * 500.0 / 32768.0)
    np.testing.assert_allclose(out, R_BP @ w_S, rtol=1e-6, atol=1e-9)


def test_mag_decoding_and_overflow():
    b, i1, i2, imu, *_ = make_board()
    imu.set_mag_raw(100, -200, 300)
    out = [0.0, 0.0, 0.0]
    assert b.read_mag(out)
    m_S = np.array([100 * 1300 / 4096, -200 * 1300 / 4096, 300 * 2500 / 16384])
    np.testing.assert_allclose(out, R_BP @ m_S, rtol=1e-6)
    prev = list(out)
    imu.set_mag_raw(-4096, 0, 0)         # BMM150 x/y overflow sentinel
    assert not b.read_mag(out)
    assert out == prev


def test_wrong_chip_id_degrades_not_raises():
    import adcs_board
    i1, i2, imu, sun, coils = thesis_buses()
    imu.regs[0] = 0xD1
    clk = Clock()
    b = adcs_board.Board(i1, i2, sleep=clk.sleep, monotonic_ns=clk.mono, epoch_ns=0)
    assert b.hardware["IMU"] is False and "chip id" in b.errors["IMU"]
    out = [1.0, 2.0, 3.0]
    assert not b.read_gyro(out) and out == [1.0, 2.0, 3.0]
    assert not b.read_mag(out)


def test_sun_lit_dark_saturated():
    b, i1, i2, imu, sun, coils, clk = make_board()
    sun[0].set_channels(1500, 200)      # lit: 0.5 of AM0 counts
    sun[1].set_channels(0, 0)           # dark
    sun[2].set_channels(4900, 900)      # at the 13.7-ms clip: saturated
    for j in (3, 4, 5):
        sun[j].set_channels(300, 10)
    out = [9.0] * 6
    assert b.read_sun(out)
    assert out[0] == pytest.approx(0.5)
    assert out[1] == 0.0
    assert out[2] == 9.0                # saturated: untouched, flagged
    assert b.sun_valid == 0b111011 and b.sun_saturated == 0b000100
    assert out[3] == pytest.approx(0.1)


def test_sun_bus_failure():
    b, i1, i2, *_ = make_board()
    i1.fail_addresses.update({0x49, 0x39, 0x29})
    i2.fail_addresses.update({0x49, 0x39, 0x29})
    assert not b.read_sun([0.0] * 6)


def _volts(vset):
    return 4 * 1.285 * vset / 64          # DRV8830 datasheet Eq. 1


def test_coils_split_dipole_with_datasheet_polarity():
    import pycubed_def as D
    b, i1, i2, imu, sun, coils, clk = make_board()
    m_B = np.array([0.03, -0.02, 0.0])
    b.set_dipole(m_B)
    m_P = R_BP.T @ m_B
    for k, (bus, addr, axis, face, wiring) in enumerate(D.COILS):
        frac = m_P[axis] / D.COIL_DIPOLE_MAX_AM2[axis]
        want_v = abs(frac) * 5.06
        vset = coils[k].vset
        if want_v < _volts(6):
            assert coils[k].in_bits == 0 and vset == 0
            continue
        assert abs(_volts(vset) - want_v) <= _volts(1) / 2 + 1e-9
        # datasheet: IN1 = 1 (bit 0) forward; positive dipole -> forward with wiring +1
        assert coils[k].in_bits == (0b01 if frac * wiring > 0 else 0b10)
    b.coils_off()
    assert all(c.regs[0] == 0 for c in coils)


def test_coil_saturation_and_small_command():
    b, i1, i2, imu, sun, coils, clk = make_board()
    b.set_dipole([0.0, 5.0, 0.0])         # far beyond 0.053 A m^2
    assert coils[2].vset == 0x3F and coils[3].vset == 0x3F
    b.set_dipole([0.0, 1e-4, 0.0])        # below VSET 6 -> coast
    assert coils[2].regs[0] == 0


def test_bus_lock_is_bounded():
    b, i1, *_ = make_board()
    i1.lock_refusals = 10 ** 9
    assert not b.read_gyro([0.0] * 3)     # gives up (I2CError is an OSError), no hang
    i1.lock_refusals = 0
    assert b.read_gyro([0.0] * 3)


def test_time_and_wait_until_integer_ns():
    b, *_, clk = make_board()
    t0 = b.time_ns()
    assert t0 == 10 ** 18 and isinstance(t0, int)
    b.wait_until(t0 + 250_000_000)
    assert b.time_ns() == t0 + 250_000_000
    assert b.read_position([0.0] * 3) is False


def test_tsl2561_rejects_wrong_part():
    import tsl2561
    bus = FakeI2C()
    bus.attach(FakeTSL2561(0x39, part_id=0x10))
    with pytest.raises(RuntimeError, match="part id"):
        tsl2561.TSL2561(bus, 0x39)


def test_drv8830_rounding_to_64_steps():
    import drv8830
    from fakes import FakeDRV8830
    bus = FakeI2C()
    dev = bus.attach(FakeDRV8830(0x60))
    d = drv8830.DRV8830(bus, 0x60)
    n = d.set_volts(-2.5)
    assert n == round(2.5 / _volts(1)) and dev.vset == n and dev.in_bits == 0b10
    d.set_volts(9.0)
    assert dev.vset == 0x3F


def test_bmx_gyro_range_validation():
    import bmx160
    bus = FakeI2C()
    bus.attach(FakeBMX160())
    with pytest.raises(ValueError, match="gyro_range_dps"):
        bmx160.BMX160(bus, 0x68, gyro_range_dps=300, sleep=lambda s: None)
