# Sensing: reads the board into one preallocated measurement record per cycle and owns the coil
# duty cycle (coils off, settle, read; then actuate).  The magnetorquers' field leaks into the
# magnetometer while they are energised, so every reading is taken with the coils off
# (boards/README.md).
#
#     sense = Sensing(board, cfg)
#     sense.settle(tick_ns)                    # coils off (if on), wait settle_ms after the tick
#     m = sense.read(t_ns, magcal, bias_est)   # -> the Measurement record, filled in place
#     if sense.sun_flag(C):                    # diode reading usable: hysteresis flag updated
#         sense.sun_vector(sunsensor, C, normals, albedo)
#     sense.actuate(dipole)                    # coils on with m_B (A m^2)
#
# CircuitPython + ulab 6.5.3 only; nothing here allocates in the loop.
import math

from ulab import numpy as np

from adcs.linalg import norm3

R2D = 180.0 / math.pi


class Measurement:
    # One cycle's sensor record (body frame, boards/README.md units):
    #   t_ns                      time of the reading (after the coil settle)
    #   gyro (3, rad/s)           raw gyro, bias included;         ok_gyro
    #   mag_raw (3, uT)           raw magnetometer;                ok_mag
    #   mag_body (3, uT)          calibrated magnetometer (raw until calibrated)
    #   mag_rate_deg_s            |d b^/dt| of the calibrated field direction (bias-free rate bound)
    #   sun_raw (6)               diode signals;                   ok_sun
    #   sun_clip                  bit j: diode j at its clip level (the board's optional
    #                             ``sun_saturated``); a clipped reading gives no Sun vector
    #   pos (3, km)               r_N from the board (GPS / uplink); ok_pos
    #   omega_est (3, rad/s)      gyro - the current bias estimate; rate_deg_s = |omega_est|
    #   in_sun                    the thesis hysteresis flag on |I / C|
    #   sun_body (3), sun_valid   diode least-squares Sun vector (0 when not valid)
    #   sun_albedo (6), sun_albedo_removed   the on-board albedo taken out of sun_body, if it was
    def __init__(self):
        self.t_ns = 0
        self.gyro = np.zeros(3)
        self.mag_raw = np.zeros(3)
        self.mag_body = np.zeros(3)
        self.sun_raw = np.zeros(6)
        self.pos = np.zeros(3)
        self.omega_est = np.zeros(3)
        self.sun_body = np.zeros(3)
        self.sun_albedo = np.zeros(6)
        self.ok_gyro = self.ok_mag = self.ok_sun = self.ok_pos = False
        self.sun_clip = 0
        self.rate_deg_s = 0.0
        self.mag_rate_deg_s = 360.0
        self.in_sun = False
        self.sun_valid = False
        self.sun_albedo_removed = False


class Sensing:
    def __init__(self, board, cfg):
        self.board = board
        self.cfg = cfg
        self.settle_ns = int(cfg.settle_ms) * 1000000
        self.m = Measurement()
        self.read_errors = 0        # reads that returned False (telemetry read_errors)
        self.coils_on = True        # unknown after a reset (the DRV8830s hold): off at the first settle
        self._bhat_prev = None
        self._t_prev_mag = None

    # -- coil duty cycle --------------------------------------------------------------
    def settle(self, tick_ns):
        # Coils off, then wait until settle_ms after the tick.  The wait is kept even with the
        # coils already off, so every measurement sits at the same phase of the cycle and dt
        # stays uniform.
        b = self.board
        if self.coils_on:
            b.coils_off()
            self.coils_on = False
        if self.settle_ns > 0:
            b.wait_until(tick_ns + self.settle_ns)

    def actuate(self, dipole):
        # Command the coils (held until the next cycle's settle).
        self.coils_on = True        # set first: a half-done write must still be switched off
        self.board.set_dipole(dipole)

    # -- sensors ----------------------------------------------------------------------
    def read(self, t_ns, magcal, bias_est):
        # Read every sensor; calibrate the magnetometer with ``magcal`` (an adcs.magcal.MagCal,
        # used once calibrated, or None); omega_est = gyro - bias_est.  -> the record.
        b = self.board
        m = self.m
        m.t_ns = t_ns
        m.ok_gyro = b.read_gyro(m.gyro)
        m.ok_mag = b.read_mag(m.mag_raw)
        m.ok_sun = b.read_sun(m.sun_raw)
        m.sun_clip = getattr(b, "sun_saturated", 0) if m.ok_sun else 0
        m.ok_pos = b.read_position(m.pos)
        if not m.ok_gyro:
            self.read_errors += 1
        if not m.ok_mag:
            self.read_errors += 1
        if not m.ok_sun:
            self.read_errors += 1
        if m.ok_mag:
            if magcal is not None and magcal.calibrated:
                magcal.correct(m.mag_raw, m.mag_body)
            else:
                m.mag_body[:] = m.mag_raw
            self._mag_rate()
        gx, gy, gz = m.gyro             # (an ndarray unpacks without allocating)
        bx, by, bz = bias_est
        m.omega_est[0:3] = (gx - bx, gy - by, gz - bz)
        m.rate_deg_s = norm3(m.omega_est) * R2D
        return m

    def _mag_rate(self):
        # Angular rate of the field direction in the body frame, |b^_k - b^_k-1| / dt (deg/s).
        # It sees the rotation perpendicular to B without the gyro bias, so the rough detumble
        # can end even when |bias| exceeds tau_1 (the thesis's raw-gyro test alone would then
        # never pass).
        m = self.m
        mb = m.mag_body
        n = norm3(mb)
        if not (n > 1.0):
            return
        bx, by, bz = mb
        bx, by, bz = bx / n, by / n, bz / n
        p = self._bhat_prev
        tp = self._t_prev_mag
        self._bhat_prev = (bx, by, bz)
        self._t_prev_mag = m.t_ns
        if p is None or tp is None or m.t_ns <= tp:
            return
        dx, dy, dz = bx - p[0], by - p[1], bz - p[2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        ang = 2.0 * math.asin(d / 2.0) if d < 2.0 else math.pi
        m.mag_rate_deg_s = ang / ((m.t_ns - tp) / 1e9) * R2D

    def sun_flag(self, have_sunsensor, C):
        # The thesis hysteresis flag on |I / C| (sun_on / sun_off).  -> False when there is no
        # diode reading this cycle (then in_sun and sun_valid are False and sun_vector is not
        # called).
        m = self.m
        if not have_sunsensor or not m.ok_sun:
            m.sun_valid = False
            m.in_sun = False
            return False
        acc = 0.0
        j = 0
        for i in m.sun_raw:
            v = i / C[j]
            acc += v * v
            j += 1
        mag = math.sqrt(acc)
        if m.in_sun:
            m.in_sun = mag > float(self.cfg.sun_off)
        else:
            m.in_sun = mag > float(self.cfg.sun_on)
        return True

    def sun_vector(self, ss, C, normals, albedo):
        # Diode Sun vector (adcs.sunsensor.sun_vector) with the diode calibration (C, normals)
        # and, when given, the on-board Earth albedo removed (I~_j / C_j - a_j).
        m = self.m
        if m.sun_clip:
            # a saturated diode reads a lower bound, not the Sun: no vector (nor a diode update)
            m.sun_valid = False
            m.sun_body[0] = m.sun_body[1] = m.sun_body[2] = 0.0
            return
        if albedo is not None:
            m.sun_albedo[:] = albedo        # kept for telemetry/the record: the caller reuses its array
        m.sun_albedo_removed = albedo is not None
        r = ss.sun_vector(m.sun_raw, C, normals, albedo=albedo, out=m.sun_body)
        m.sun_valid = r is not None
        if not m.sun_valid:
            m.sun_body[0] = m.sun_body[1] = m.sun_body[2] = 0.0
