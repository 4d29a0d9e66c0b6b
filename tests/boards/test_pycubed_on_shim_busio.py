"""The PyCubed Board built exactly as on the device (``Board()`` opens
board.SCL/SDA and SCL2/SDA2 with busio) on the twin shim's busio, with
register-map devices answering at the thesis 1U addresses."""
import math
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
from boards.twin import shimpath  # noqa: E402

shimpath.activate()
# the PyCubed modules must win over anything else named alike
sys.path.insert(0, os.path.join(ROOT, "boards", "pycubed"))


@pytest.fixture
def devices():
    import board
    import busio
    busio.detach_all()
    b1 = (board.SCL, board.SDA)
    b2 = (board.SCL2, board.SDA2)
    imu = busio.attach_i2c(*b1, busio.RegisterDevice(0x68))
    imu.regs[0x00] = 0xD8
    sun = {}
    for bus, tag in ((b2, "+"), (b1, "-")):
        for addr in (0x49, 0x39, 0x29):
            d = busio.attach_i2c(*bus, busio.RegisterDevice(addr))
            d.regs[0x8A] = 0x50                    # ID read as COMMAND | 0x0A
            sun[(tag, addr)] = d
    coils = {}
    for bus, addrs in ((b2, (0x66, 0x62, 0x60)), (b1, (0x66, 0x64, 0x60))):
        for a in addrs:
            coils[(bus, a)] = busio.attach_i2c(*bus, busio.RegisterDevice(a))
    yield imu, sun, coils
    busio.detach_all()


def test_board_on_shim_busio(devices):
    import adcs_board
    imu, sun, coils = devices
    b = adcs_board.Board(sleep=lambda s: None)
    assert all(b.hardware.values()), b.errors
    # gyro: 655 LSB on chip z = 10 deg/s at +-500 deg/s; z_S -> body (R_y(45) z = [s45, 0, c45])
    imu.regs[0x10:0x12] = (655).to_bytes(2, "little", signed=True)
    out = [0.0] * 3
    assert b.read_gyro(out)
    w = math.radians(655 * 500 / 32768)
    assert out == pytest.approx([w * math.sin(math.pi / 4), 0.0, w * math.cos(math.pi / 4)], rel=1e-6)
    # +X diode (I2C2 0x49): CH0 via COMMAND|WORD|0x0C = 0xAC
    sun[("+", 0x49)].regs[0xAC:0xAE] = (1500).to_bytes(2, "little")
    s = [0.0] * 6
    assert b.read_sun(s) and s[0] == pytest.approx(0.5)
    # the bus was left unlocked after every transfer
    b.set_dipole([0.0, 0.03, 0.0])
    import board
    assert coils[((board.SCL2, board.SDA2), 0x62)].regs[0] >> 2 > 6
    assert b.read_mag([0.0] * 3)
    b.deinit()
    assert coils[((board.SCL2, board.SDA2), 0x62)].regs[0] == 0        # coast after deinit


def test_dead_imu_on_shim_bus_degrades(devices):
    import adcs_board
    imu, sun, coils = devices
    imu.fail_next = 10 ** 6
    b = adcs_board.Board(sleep=lambda s: None)
    assert b.hardware["IMU"] is False and b.read_gyro([0.0] * 3) is False
    assert b.hardware["SUN0"] is True
    b.deinit()


def test_board_leaves_the_watchdog_to_the_flight_application(devices):
    # one owner: adcs/checkpoint.py Watchdog (config watchdog_s) arms and feeds it
    import adcs_board
    import microcontroller
    b = adcs_board.Board(sleep=lambda s: None)
    assert "WATCHDOG" not in b.hardware and microcontroller.watchdog.mode is None
    b.deinit()
