# Board definition of the thesis 1U on a PyCubed v05 mainboard.
#
# Everything that ties a sensor or actuator to the body frame B lives here:
# I2C addresses, each sensor's ``dcm_BS`` (sensor frame S -> body frame B, so
# ``v_B = dcm_BS v_S``), LSB scales and the single dipole sign convention.
# Plain Python (no ulab), so the desktop tests import it too.
#
# Frames (boards/README.md):
# * P, the panel frame: its axes are the outward normals of the +X, +Y, +Z
#   panels.  The thesis rotates the reference frame +45 deg about Y so that no
#   diode normal lies on the azimuth singularity; that rotated frame is B.  So
#   ``dcm_BP = R_y(+45 deg)`` and the diode normals in B are
#   ``n = R_y(45 deg) (+x, -x, +y, -y, +z, -z)``, the README's nominal normals.
# * The BMX160 sits on the mainboard; its axes are taken aligned with P
#   (identity ``dcm_PS``) until measured on the flight unit.  VERIFY ON HARDWARE
#   with a rotation test before flight.
import math

_C45 = math.cos(math.pi / 4.0)
_S45 = math.sin(math.pi / 4.0)

# R_y(+45 deg): panel frame P -> body frame B (rows = B axes).
DCM_BP = ((_C45, 0.0, _S45),
          (0.0, 1.0, 0.0),
          (-_S45, 0.0, _C45))

# BMX160 chip axes -> panel frame (mainboard mounting; identity assumed).
DCM_P_IMU = ((1.0, 0.0, 0.0),
             (0.0, 1.0, 0.0),
             (0.0, 0.0, 1.0))


def matmul3(a, b):
    # 3x3 product of nested tuples (import time only).
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))


def transpose3(a):
    return tuple(tuple(a[j][i] for j in range(3)) for i in range(3))


# gyro and magnetometer: chip frame -> body frame
DCM_BS_GYRO = matmul3(DCM_BP, DCM_P_IMU)
DCM_BS_MAG = matmul3(DCM_BP, DCM_P_IMU)   # BMM150 axes = BMX160 axes (datasheet Fig. "axis remapping")
DCM_PB = transpose3(DCM_BP)

# --- BMX160 (Bosch BST-BMX160-DS000) -----------------------------------------
IMU_ADDRESS = 0x68
GYRO_RANGE_DPS = 500                        # GYR_RANGE = 0x02
GYRO_LSB_RAD_S = (GYRO_RANGE_DPS / 32768.0) * math.pi / 180.0   # datasheet Tab. "gyroscope sensitivity" 65.6 LSB/(deg/s)
# BMM150 raw words are left-justified: x, y 13 bit (<<3), z 15 bit (<<1).
# Nominal LSB = full range / half scale (BMM150 datasheet: +-1300 uT x/y,
# +-2500 uT z).  No trim compensation: per-part scale, non-orthogonality and
# offset are left to the in-flight magnetometer calibration (magcal.py).
MAG_XY_LSB_UT = 1300.0 / 4096.0
MAG_Z_LSB_UT = 2500.0 / 16384.0

# --- sun sensors: six TSL2561 on the panels ----------------------------------
# (bus, address) per diode in the README order +X, -X, +Y, -Y, +Z, -Z;
# + faces on I2C2, - faces on I2C1 (pycubed-hardware.md Sec. 3.1).
SUN_SENSORS = (("i2c2", 0x49), ("i2c1", 0x49),
               ("i2c2", 0x39), ("i2c1", 0x39),
               ("i2c2", 0x29), ("i2c1", 0x29))
SUN_INTEGRATION = 0          # TIMING[1:0]: 0 = 13.7 ms (least saturation), 1 = 101 ms, 2 = 402 ms
SUN_GAIN_16X = False
# CH0 counts that correspond to a normalised signal of 1.0 (AM0 at normal
# incidence, C = 1) behind the flight attenuator.  Placeholder until the
# panels are characterised; the in-flight diode calibration estimates C.
SUN_COUNTS_AM0 = (3000.0, 3000.0, 3000.0, 3000.0, 3000.0, 3000.0)
SUN_DARK_COUNTS = 2          # CH0 at or below this reads as 0.0 (dark)

# --- torque coils: six DRV8830 H-bridges, one per panel ----------------------
# (bus, address, panel axis 0..2, face sign +1/-1, wiring sign)
# The dipole along a panel axis is the sum of the two opposite-face coils.
# wiring sign: +1 when "forward" (IN1 = 1, IN2 = 0, datasheet) gives a dipole
# along +axis.  ONE place for the sign convention: VERIFY EVERY AXIS on
# hardware with the magnetometer (coil_test) and fix it here only.
COILS = (("i2c2", 0x66, 0, +1, +1), ("i2c1", 0x66, 0, -1, +1),
         ("i2c2", 0x62, 1, +1, +1), ("i2c1", 0x64, 1, -1, +1),
         ("i2c2", 0x60, 2, +1, +1), ("i2c1", 0x60, 2, -1, +1))
COIL_VMAX = 5.06                       # VSET 0x3F
# dipole of one axis (both coils) at COIL_VMAX, panel frame; PyCubed-class
# figures (PY4: 0.070, 0.053, 0.070 A m^2).  Measure on the flight unit.
COIL_DIPOLE_MAX_AM2 = (0.070, 0.053, 0.070)

# --- time ---------------------------------------------------------------------
# Fallback epoch when no time has been uplinked: 2026-01-01T00:00:00 UTC as ns
# since J2000 2000-01-01T12:00:00 UTC (9496 days + 12 h, counted in UTC days of
# 86400 s as the board convention does).
DEFAULT_EPOCH_NS = (9497 * 86400 - 43200) * 1000000000
TIME_FILE = "/adcs_time.json"          # {"t_ns": ..} written by the ground on uplink

# --- Python-level watchdog ------------------------------------------------------
# The MAX706 is fed by a hardware PWM, so it never sees a hung Python program
# (pycubed-hardware.md Sec. 6).  The SAMD51 watchdog (microcontroller.watchdog, RESET mode) is
# armed and fed by the flight application itself (adcs/checkpoint.py Watchdog, config key
# watchdog_s), the same code on the board and on the twin.
