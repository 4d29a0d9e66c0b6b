"""Flight modules that need no ulab RUN under the real MicroPython 1.29 (issue 2 §3) and give the
same results as under CPython: the PyCubed board (adcs_board + BMX160/TSL2561/DRV8830 drivers) on the
twin's busio register fakes, and the scalar pointing laws. (Telemetry, config parsing and the
I2C register helper are run the same way in test_twin_run.py.)"""

import os
import subprocess
import sys

import pytest

from tests.twin.mpy import FIRMWARE_LIB, PYCUBED_BOARD, REPO, run_micropython

SHIM = os.path.join(REPO, "boards", "twin", "shim")

BOARD_PROBE = r"""
import board
import busio
busio.detach_all()
b1 = (board.SCL, board.SDA)
b2 = (board.SCL2, board.SDA2)
imu = busio.attach_i2c(b1[0], b1[1], busio.RegisterDevice(0x68))
imu.regs[0x00] = 0xD8
sun = {}
for bus, tag in ((b2, "+"), (b1, "-")):
    for addr in (0x49, 0x39, 0x29):
        d = busio.attach_i2c(bus[0], bus[1], busio.RegisterDevice(addr))
        d.regs[0x8A] = 0x50
        sun[(tag, addr)] = d
coils = []
for bus, addrs in ((b2, (0x66, 0x62, 0x60)), (b1, (0x66, 0x64, 0x60))):
    for a in addrs:
        coils.append(busio.attach_i2c(bus[0], bus[1], busio.RegisterDevice(a)))
import adcs_board
b = adcs_board.Board(sleep=lambda s: None, monotonic_ns=lambda: 0, epoch_ns=0)   # MicroPython unix: no monotonic_ns
print("hw", sorted(k for k in b.hardware if b.hardware[k]), sorted(b.errors))
imu.regs[0x10] = 655 & 0xFF
imu.regs[0x11] = (655 >> 8) & 0xFF
g = [0.0] * 3
print("gyro", b.read_gyro(g), ["%.6e" % v for v in g])
for i, v in enumerate((0x40, 0x06, 0x80, 0xFC, 0x22, 0x11)):   # BMM150 x, y (13 bit), z (15 bit) words
    imu.regs[0x04 + i] = v
m = [0.0] * 3
print("mag", b.read_mag(m), ["%.6e" % v for v in m])
sun[("+", 0x49)].regs[0xAC] = 1500 & 0xFF
sun[("+", 0x49)].regs[0xAD] = 1500 >> 8
s = [0.0] * 6
print("sun", b.read_sun(s), ["%.6f" % v for v in s], b.sun_valid, b.sun_saturated)
b.set_dipole([0.0, 0.03, -0.01])
print("vset", b.vset, [c.regs[0] for c in coils])
b.coils_off()
print("off", [c.regs[0] for c in coils])
imu.fail_next = 1000
print("dead imu", b.read_gyro(g))
b.deinit()
"""

POINTING_PROBE = r"""
import math
from adcs.pointing import MagPointing, SpinPointing, nadir_target
p = MagPointing([2e-3, 2e-3, 2.2e-3], 0.1)
out = [0.0] * 3
h = math.sqrt(0.5)
ok = p.command([h, 0.0, 0.0, h], [0.01, -0.02, 0.005], [20.0, -5.0, 30.0], [1.0, 0.0, 0.0, 0.0],
               [0.0, 0.0, 0.0], out)
print("mag", ok, ["%.6e" % v for v in out], "%.6f" % p.error_rad, p.saturated)
print("weak field", p.command([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0],
                              [h, h, 0.0, 0.0], [0.0, 0.0, 0.0], out), out)
q = [0.0] * 4
w = [0.0] * 3
r = nadir_target([6778.0, 0.0, 0.0], [0.0, 7.67, 0.0], q, w)
print("nadir", r, ["%.6f" % v for v in q], ["%.6e" % v for v in w])
sp = SpinPointing([2e-3, 2e-3, 2.2e-3], 0.1)
ok = sp.command([0.001, 0.002, 0.05], [20.0, -5.0, 30.0], [0.6, 0.0, 0.8], out)
print("spin", ok, ["%.6e" % v for v in out])
try:
    MagPointing([2e-3, -1.0, 2e-3], 0.1)
except ValueError as e:
    print("ValueError", str(e).split(":")[0])
"""


def _cpython(code, path):
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, PYTHONPATH=os.pathsep.join(path)))
    assert p.returncode == 0, p.stderr
    return p.stdout


def test_pycubed_board_and_drivers_run_identically_under_micropython():
    if not os.path.exists(os.path.join(PYCUBED_BOARD, "adcs_board.py")):
        pytest.skip("boards/pycubed/adcs_board.py not present")
    path = [SHIM, PYCUBED_BOARD]
    mp = run_micropython(BOARD_PROBE, path=path)
    cp = _cpython(BOARD_PROBE, path)
    assert mp.splitlines() == cp.splitlines()
    lines = dict(line.split(" ", 1) for line in mp.splitlines())
    assert lines["hw"].startswith("['COIL0', 'COIL1', 'COIL2', 'COIL3', 'COIL4', 'COIL5', 'I2C1', 'I2C2', 'IMU'")
    assert lines["gyro"].startswith("True") and lines["sun"].startswith("True")
    assert lines["dead"] == "imu False"
    assert lines["off"] == "[0, 0, 0, 0, 0, 0]" and lines["vset"] != "[0, 0, 0, 0, 0, 0]"
    assert "0.000000e+00', '0.000000e+00', '0.000000e+00" not in lines["mag"]


def test_pointing_laws_run_identically_under_micropython():
    if not os.path.exists(os.path.join(FIRMWARE_LIB, "adcs", "pointing.py")):
        pytest.skip("firmware/lib/adcs/pointing.py not present")
    mp = run_micropython(POINTING_PROBE, path=[FIRMWARE_LIB])
    cp = _cpython(POINTING_PROBE, [FIRMWARE_LIB])
    assert mp.splitlines() == cp.splitlines()
    assert mp.splitlines()[0].startswith("mag True")
    assert mp.splitlines()[-1] == "ValueError MagPointing"


HEAP_PROBE = r"""
import gc
import adcs.telemetry as t
p = t.BeaconPacker()
for i in range(100):
    b = p.pack()          # the flight-side packer in a loop: no growth
gc.collect()
print(len(b), p.seq)
"""


def test_telemetry_packer_runs_under_a_micropython_heap_limit():
    """`-X heapsize=` is in force: the import + 100 beacons fit in 128 KiB (64-bit unix port,
    larger objects than the 32-bit board), and the same code fails with MemoryError at 8 KiB."""
    if not os.path.exists(os.path.join(FIRMWARE_LIB, "adcs", "telemetry.py")):
        pytest.skip("firmware/lib/adcs/telemetry.py not present")
    n, seq = run_micropython(HEAP_PROBE, path=[FIRMWARE_LIB], heapsize="128k").split()
    assert int(n) > 8 and seq == "100"
    rc, out, err = run_micropython(HEAP_PROBE, path=[FIRMWARE_LIB], heapsize="8k", check=False)
    assert rc != 0 and "MemoryError" in out + err
