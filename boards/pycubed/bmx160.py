# Bosch BMX160 (BMI160-class gyro/accelerometer + BMM150 magnetometer) for the
# PyCubed ADCS.
#
# After the Adafruit driver style: register map as ``const`` with datasheet
# names (Bosch BST-BMX160-DS000 Sec. 2.11 "register map"), one class, buffers
# allocated once, readings in SI units into caller arrays.  Differences from
# pycubed/software's bmx160.py (pycubed-hardware.md Sec. 4.1):
#
# * magnetometer words are decoded as left-justified 13-bit (x, y) and 15-bit (z)
#   values with their own nominal LSBs (not one 1/16 uT/LSB constant), and the
#   BMM150 overflow sentinels are reported as a failed read;
# * gyro in rad/s, one burst per vector, no tuple allocated per read;
# * a read whose status says no new data since the last read is still returned
#   (the ADCS runs slower than the 25 Hz ODR) but ``stale`` counts it.
#
# Depends only on ``busio.I2C`` (via i2cdev.RegisterDevice).
import time

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

from i2cdev import RegisterDevice, s16

# --- register map (BMX160 datasheet Tab. 23) ---------------------------------
_BMX160_CHIP_ID = const(0x00)
_BMX160_ERR_REG = const(0x02)
_BMX160_PMU_STATUS = const(0x03)
_BMX160_DATA_MAG_X_LSB = const(0x04)     # 0x04..0x09 mag x,y,z; 0x0A..0x0B RHALL
_BMX160_DATA_GYR_X_LSB = const(0x0C)     # 0x0C..0x11
_BMX160_DATA_ACC_X_LSB = const(0x12)     # 0x12..0x17
_BMX160_SENSORTIME_0 = const(0x18)       # 0x18..0x1A, 39 us/LSB
_BMX160_STATUS = const(0x1B)
_BMX160_TEMPERATURE_0 = const(0x20)
_BMX160_ACC_CONF = const(0x40)
_BMX160_ACC_RANGE = const(0x41)
_BMX160_GYR_CONF = const(0x42)
_BMX160_GYR_RANGE = const(0x43)
_BMX160_MAG_CONF = const(0x44)
_BMX160_MAG_IF_0 = const(0x4C)           # manual enable (bit 7), burst length [1:0]
_BMX160_MAG_IF_1 = const(0x4D)           # read address (indirect)
_BMX160_MAG_IF_2 = const(0x4E)           # write address (indirect)
_BMX160_MAG_IF_3 = const(0x4F)           # write data (indirect)
_BMX160_CMD = const(0x7E)

_BMX160_CHIP_ID_VALUE = const(0xD8)
_CMD_SOFTRESET = const(0xB6)
_CMD_ACC_NORMAL = const(0x11)
_CMD_GYR_NORMAL = const(0x15)
_CMD_MAG_IF_NORMAL = const(0x19)
_CMD_MAG_IF_LOWPOWER = const(0x1A)

_STATUS_DRDY_MAG = const(0x20)
_STATUS_DRDY_GYR = const(0x40)

# BMM150 registers reached through MAG_IF (BMM150 datasheet Sec. 5)
_BMM150_DATA_X_LSB = const(0x42)
_BMM150_POWER_CTRL = const(0x4B)
_BMM150_OP_MODE = const(0x4C)
_BMM150_REP_XY = const(0x51)
_BMM150_REP_Z = const(0x52)

_GYR_RANGE_CODES = {2000: 0x00, 1000: 0x01, 500: 0x02, 250: 0x03, 125: 0x04}

_MAG_XY_OVERFLOW = const(-4096)          # after >> 3
_MAG_Z_OVERFLOW = const(-16384)          # after >> 1


class BMX160:
    # Gyro and magnetometer of a BMX160 at ``address`` on ``i2c``.
    #
    # ``gyro_lsb_rad_s``: rad/s per LSB for the configured range;
    # ``mag_xy_lsb_uT``, ``mag_z_lsb_uT``: uT per LSB of the de-justified words.
    # Raises RuntimeError when the chip id is wrong (the board catches it).

    def __init__(self, i2c, address=0x68, gyro_range_dps=500, gyro_lsb_rad_s=None,
                 mag_xy_lsb_uT=0.3173828125, mag_z_lsb_uT=0.152587890625, sleep=time.sleep):
        self._dev = RegisterDevice(i2c, address)
        self._buf = bytearray(8)
        self._sleep = sleep
        if gyro_range_dps not in _GYR_RANGE_CODES:
            raise ValueError("BMX160: gyro_range_dps must be one of 125, 250, 500, 1000, 2000")
        if gyro_lsb_rad_s is None:
            gyro_lsb_rad_s = gyro_range_dps / 32768.0 * 3.141592653589793 / 180.0
        self.gyro_lsb_rad_s = gyro_lsb_rad_s
        self.mag_xy_lsb_uT = mag_xy_lsb_uT
        self.mag_z_lsb_uT = mag_z_lsb_uT
        self.stale_gyro = 0
        self.stale_mag = 0
        cid = self._dev.read_reg(_BMX160_CHIP_ID)
        if cid != _BMX160_CHIP_ID_VALUE:
            raise RuntimeError("BMX160: chip id 0x%02x, expected 0xd8 (check wiring)" % cid)
        self._init(gyro_range_dps)

    def _mag_write(self, reg, value):
        d = self._dev
        d.write_reg(_BMX160_MAG_IF_3, value)
        d.write_reg(_BMX160_MAG_IF_2, reg)
        self._sleep(0.002)

    def _init(self, gyro_range_dps):
        d = self._dev
        d.write_reg(_BMX160_CMD, _CMD_SOFTRESET)
        self._sleep(0.002)
        d.write_reg(_BMX160_CMD, _CMD_ACC_NORMAL)
        self._sleep(0.005)
        d.write_reg(_BMX160_CMD, _CMD_GYR_NORMAL)
        self._sleep(0.081)                          # gyro start-up 80 ms (datasheet Tab. 3)
        d.write_reg(_BMX160_GYR_RANGE, _GYR_RANGE_CODES[gyro_range_dps])
        d.write_reg(_BMX160_GYR_CONF, 0x26)         # normal filter, ODR 25 Hz
        # magnetometer: indirect BMM150 set-up through MAG_IF (datasheet Sec. 2.4.3.1.3)
        d.write_reg(_BMX160_CMD, _CMD_MAG_IF_NORMAL)
        self._sleep(0.001)
        d.write_reg(_BMX160_MAG_IF_0, 0x80)         # manual mode
        self._mag_write(_BMM150_POWER_CTRL, 0x01)   # sleep mode
        self._mag_write(_BMM150_REP_XY, 0x04)       # regular preset: 9 repetitions
        self._mag_write(_BMM150_REP_Z, 0x0E)        # 15 repetitions
        self._mag_write(_BMM150_OP_MODE, 0x02)      # forced mode, driven by MAG_IF
        d.write_reg(_BMX160_MAG_IF_1, _BMM150_DATA_X_LSB)
        d.write_reg(_BMX160_MAG_CONF, 0x06)         # 25 Hz
        d.write_reg(_BMX160_MAG_IF_0, 0x03)         # data mode, 8-byte burst
        d.write_reg(_BMX160_CMD, _CMD_MAG_IF_LOWPOWER)
        self._sleep(0.002)

    def status(self):
        return self._dev.read_reg(_BMX160_STATUS)

    def read_gyro_rad_s(self, out_S):
        # out_S[0:3] = angular rate in the chip frame, rad/s.
        b = self._buf
        self._dev.read_into(_BMX160_DATA_GYR_X_LSB, b, 6)
        k = self.gyro_lsb_rad_s
        out_S[0] = s16(b[0], b[1]) * k
        out_S[1] = s16(b[2], b[3]) * k
        out_S[2] = s16(b[4], b[5]) * k
        return True

    def read_mag_uT(self, out_S):
        # out_S[0:3] = magnetic field in the chip frame, uT (nominal scale, no
        # trim).  Returns False on a BMM150 overflow word (out untouched).
        b = self._buf
        self._dev.read_into(_BMX160_DATA_MAG_X_LSB, b, 6)
        x = s16(b[0], b[1]) >> 3
        y = s16(b[2], b[3]) >> 3
        z = s16(b[4], b[5]) >> 1
        if x == _MAG_XY_OVERFLOW or y == _MAG_XY_OVERFLOW or z == _MAG_Z_OVERFLOW:
            return False
        out_S[0] = x * self.mag_xy_lsb_uT
        out_S[1] = y * self.mag_xy_lsb_uT
        out_S[2] = z * self.mag_z_lsb_uT
        return True

    def temperature_C(self):
        b = self._buf
        self._dev.read_into(_BMX160_TEMPERATURE_0, b, 2)
        return s16(b[0], b[1]) / 512.0 + 23.0
