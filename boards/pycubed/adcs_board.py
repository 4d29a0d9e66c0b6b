# ``adcs_board.Board`` for the PyCubed v05 mainboard and the thesis 1U panels
# (boards/README.md interface).  CircuitPython: ``board``, ``busio``, ``time``.
#
# * gyro + magnetometer: BMX160 on I2C1 (bmx160.py), rotated into B by the
#   ``dcm_BS`` of pycubed_def.py;
# * sun: six TSL2561 (tsl2561.py), + faces on I2C2, - faces on I2C1, in the
#   README diode order; a saturated diode is *invalid* (``sun_valid`` bit
#   cleared, value left at its previous reading), never "dark";
# * coils: six DRV8830 (drv8830.py); the per-axis dipole is split over the two
#   opposite-face coils, each driven at the same VSET (64 steps);
# * time: ``t_ns = epoch_ns + (monotonic_ns() - mono0)``; the epoch comes from
#   /adcs_time.json (uplinked) or pycubed_def.DEFAULT_EPOCH_NS;
# * position: no GPS on this build -> read_position returns False and the ADCS
#   uses its on-board propagator.
#
# Every device is brought up inside try/except: a dead device is recorded in
# ``hardware`` and its read_* returns False; nothing here raises in the loop.
import time

import pycubed_def as D
from bmx160 import BMX160
from drv8830 import DRV8830
from tsl2561 import TSL2561, LIT, DARK

try:
    from micropython import const
except ImportError:
    def const(x):
        return x


def _rotate(dcm, s0, s1, s2, out):
    # out = dcm (3x3 nested tuples) @ s, written in place.
    r = dcm[0]
    out[0] = r[0] * s0 + r[1] * s1 + r[2] * s2
    r = dcm[1]
    out[1] = r[0] * s0 + r[1] * s1 + r[2] * s2
    r = dcm[2]
    out[2] = r[0] * s0 + r[1] * s1 + r[2] * s2


class Board:
    name = "pycubed"

    def __init__(self, i2c1=None, i2c2=None, sleep=None, monotonic_ns=None, epoch_ns=None):
        self._sleep = sleep or time.sleep
        self._mono = monotonic_ns or time.monotonic_ns
        self.hardware = {}
        self.errors = {}
        if i2c1 is None or i2c2 is None:
            import board
            import busio
            if i2c1 is None:
                i2c1 = self._open("I2C1", lambda: busio.I2C(board.SCL, board.SDA, frequency=400000))
            if i2c2 is None:
                i2c2 = self._open("I2C2", lambda: busio.I2C(board.SCL2, board.SDA2, frequency=400000))
        self.buses = {"i2c1": i2c1, "i2c2": i2c2}
        self.imu = self._open("IMU", lambda: BMX160(i2c1, D.IMU_ADDRESS, gyro_range_dps=D.GYRO_RANGE_DPS,
                                                    mag_xy_lsb_uT=D.MAG_XY_LSB_UT, mag_z_lsb_uT=D.MAG_Z_LSB_UT,
                                                    sleep=self._sleep) if i2c1 else None)
        self.sun = []
        for j in range(6):
            bus, addr = D.SUN_SENSORS[j]
            dev = self.buses[bus]
            self.sun.append(self._open("SUN%d" % j, lambda: TSL2561(
                dev, addr, D.SUN_INTEGRATION, D.SUN_GAIN_16X, D.SUN_COUNTS_AM0[j], D.SUN_DARK_COUNTS)
                if dev else None))
        self.coils = []
        for k in range(6):
            bus, addr, axis, face, wiring = D.COILS[k]
            dev = self.buses[bus]
            self.coils.append(self._open("COIL%d" % k, lambda: DRV8830(dev, addr) if dev else None))
        self.sun_valid = 0             # bit j set: diode j read (lit or dark) this call
        self.sun_saturated = 0         # bit j set: diode j saturated
        self.dipole_cmd_B = [0.0, 0.0, 0.0]
        self.vset = [0] * 6
        self._s = [0.0, 0.0, 0.0]
        self._m_P = [0.0, 0.0, 0.0]
        self._mono0 = self._mono()
        self._epoch_ns = epoch_ns if epoch_ns is not None else self._load_epoch()

    # -- set-up helpers ---------------------------------------------------------
    def _open(self, name, make):
        try:
            dev = make()
            self.hardware[name] = dev is not None
            return dev
        except Exception as e:  # noqa: BLE001 - any device failure degrades, never stops
            self.hardware[name] = False
            self.errors[name] = repr(e)
            return None

    def _load_epoch(self):
        try:
            import json
            with open(D.TIME_FILE, "r") as f:
                return int(json.load(f)["t_ns"])
        except (OSError, ValueError, KeyError, TypeError):
            return D.DEFAULT_EPOCH_NS

    def deinit(self):
        # Coils off and release both I2C buses (before a bus re-initialisation).
        self.coils_off()
        for k in self.buses:
            bus = self.buses[k]
            if bus is not None and hasattr(bus, "deinit"):
                try:
                    bus.deinit()
                except Exception:  # noqa: BLE001
                    pass

    def set_time_ns(self, t_ns):
        # Set the board clock (uplink / GPS).
        self._epoch_ns = int(t_ns)
        self._mono0 = self._mono()

    # -- the interface ------------------------------------------------------------
    def time_ns(self):
        return self._epoch_ns + (self._mono() - self._mono0)

    def read_gyro(self, out):
        imu = self.imu
        if imu is None:
            return False
        s = self._s
        try:
            imu.read_gyro_rad_s(s)
        except OSError:
            return False
        _rotate(D.DCM_BS_GYRO, s[0], s[1], s[2], out)
        return True

    def read_mag(self, out):
        imu = self.imu
        if imu is None:
            return False
        s = self._s
        try:
            if not imu.read_mag_uT(s):
                return False
        except OSError:
            return False
        _rotate(D.DCM_BS_MAG, s[0], s[1], s[2], out)
        return True

    def read_sun(self, out):
        # out[j] = normalised diode signal (README order).  Saturated or
        # unreadable diodes keep their previous value and have their bit clear in
        # ``sun_valid``; returns False when no diode could be read.
        valid = 0
        sat = 0
        for j in range(6):
            dev = self.sun[j]
            if dev is None:
                continue
            try:
                state, sig = dev.read_signal()
            except OSError:
                continue
            if state == LIT or state == DARK:
                out[j] = sig
                valid |= 1 << j
            else:
                sat |= 1 << j
        self.sun_valid = valid
        self.sun_saturated = sat
        return valid != 0

    def read_position(self, out):
        return False

    def set_dipole(self, m):
        # m_B (A m^2) -> panel frame -> per-axis voltage on both opposite-face
        # coils (each carries half of the axis dipole), saturated per axis.
        mp = self._m_P
        self.dipole_cmd_B[0] = float(m[0])
        self.dipole_cmd_B[1] = float(m[1])
        self.dipole_cmd_B[2] = float(m[2])
        _rotate(D.DCM_PB, self.dipole_cmd_B[0], self.dipole_cmd_B[1], self.dipole_cmd_B[2], mp)
        for k in range(6):
            dev = self.coils[k]
            if dev is None:
                continue
            _, _, axis, face, wiring = D.COILS[k]
            frac = mp[axis] / D.COIL_DIPOLE_MAX_AM2[axis]
            if frac > 1.0:
                frac = 1.0
            elif frac < -1.0:
                frac = -1.0
            # a coil on the -face with the same winding sense as the +face one
            # produces a dipole along +axis when driven forward, so both coils
            # take the same sign here; the per-coil sign lives in `wiring`.
            try:
                self.vset[k] = dev.set_volts(wiring * frac * D.COIL_VMAX)
            except OSError:
                self.errors["COIL%d" % k] = "write failed"
        return True

    def coils_off(self):
        for k in range(6):
            dev = self.coils[k]
            if dev is None:
                continue
            try:
                dev.coast()
            except OSError:
                self.errors["COIL%d" % k] = "write failed"
            self.vset[k] = 0
        return True

    def wait_until(self, t_ns):
        dt_ns = t_ns - self.time_ns()
        if dt_ns > 0:
            self._sleep(dt_ns / 1e9)
        return True
