# Coil health from the gyro's response: does each magnetorquer axis give the torque commanded?
#
# Nothing on the PyCubed measures the dipole a coil delivers (a driver that has died with its I2C
# still answering, an open coil), so the check is physical.  Over one cycle the coils hold the
# dipole m (A m^2) for t_on = dt - settle and Euler's equation gives, per cycle k -> k+1,
#     y = (J (w_k+1 - w_k) + (w x J w) dt) / t_on = sum_i (e_i m_i + r_i) (x_i x B)
# with B the field (coils off) at k, x_i the body axes, e_i the fraction of the commanded dipole
# axis i delivers (1 healthy, 0 dead) and r the residual dipole (A m^2).  The gyro bias cancels in
# the difference; the gyroscopic term uses the configured inertia (principal + products).  Least
# squares for the six unknowns p = (e, r) over the recent cycles (normal equations faded by
# exp(-dt / tau_s) per sample), in uN m with B in uT.  An axis is judged once its gain is known to
# se_max (from the fit's own residuals): below E_BAD it is reported ineffective, above E_GOOD
# effective again; both are events (adcs/events.py EV_SENSOR), ``bad`` holds the verdicts.
#
#     cc = CoilCheck(cfg, log)
#     cc.sample(meas, dipole_prev, dt_s)      # each cycle, after sensing, before the new command
#
# Plain floats, a 6x6 solve every CHECK_EVERY samples; no heap beyond the object.
import math

from adcs.events import EV_SENSOR

E_BAD = 0.35
E_GOOD = 0.65
CHECK_EVERY = 10
_AXES = "xyz"


class CoilCheck:
    def __init__(self, cfg, log, tau_s=300.0, rate_max_deg_s=8.0, se_max=0.16):
        j = cfg.inertia_kg_m2
        p = cfg.inertia_products_kg_m2
        # J (kg m^2), row-major, with the products of inertia Jxy, Jxz, Jyz
        self.J = (float(j[0]), float(p[0]), float(p[1]),
                  float(p[0]), float(j[1]), float(p[2]),
                  float(p[1]), float(p[2]), float(j[2]))
        self.settle_s = int(cfg.settle_ms) / 1000.0
        self.log = log
        self.tau_s = float(tau_s)
        self.rate_max = float(rate_max_deg_s) * math.pi / 180.0
        self.se_max = float(se_max)
        self.A = [0.0] * 36          # normal matrix (6x6, row-major; the upper triangle is kept)
        self.b = [0.0] * 6
        self.yy = 0.0
        self.n = 0.0
        self._h = [0.0] * 18         # the cycle's six regressor 3-vectors
        self._M = [0.0] * 60         # the solve's work area, 6 rows of 10 (see _solve)
        self.gain = [1.0, 1.0, 1.0]  # e_i, last solve
        self.gain_se = [-1.0, -1.0, -1.0]
        self.residual_Am2 = [0.0, 0.0, 0.0]
        self.bad = [False, False, False]
        self._w = [0.0, 0.0, 0.0]    # previous cycle's w (rad/s, bias removed), raw gyro and B (uT)
        self._g = [0.0, 0.0, 0.0]
        self._B = [0.0, 0.0, 0.0]
        self._have = False
        self._k = 0

    def sample(self, meas, dip, dt_s):
        # One cycle: the response to ``dip`` (the dipole held since the previous cycle's reading).
        ok = meas.ok_gyro and meas.ok_mag
        mx, my, mz = dip
        if ok and self._have and 0.0 < dt_s < 5.0 and (mx != 0.0 or my != 0.0 or mz != 0.0):
            t_on = dt_s - self.settle_s
            if t_on > 0.1 * dt_s:
                self._add(meas, dip, dt_s, t_on)
        if ok:
            # (unpacking an ndarray allocates nothing; v[i] makes a float object each)
            pw = self._w
            pg = self._g
            pb = self._B
            pw[0], pw[1], pw[2] = meas.omega_est
            pg[0], pg[1], pg[2] = meas.gyro
            pb[0], pb[1], pb[2] = meas.mag_body
        self._have = ok

    def _add(self, meas, dip, dt_s, t_on):
        # Delta w from the raw gyro (its bias cancels; the estimate's bias may step between cycles),
        # the gyroscopic term from the bias-corrected rate at mid-interval.
        pw = self._w
        pg = self._g
        wx, wy, wz = meas.omega_est
        if math.sqrt(wx * wx + wy * wy + wz * wz) > self.rate_max:
            return
        J = self.J
        gx, gy, gz = meas.gyro
        dx, dy, dz = gx - pg[0], gy - pg[1], gz - pg[2]
        ax, ay, az = 0.5 * (wx + pw[0]), 0.5 * (wy + pw[1]), 0.5 * (wz + pw[2])
        hx = J[0] * ax + J[1] * ay + J[2] * az           # J w (mid-interval)
        hy = J[3] * ax + J[4] * ay + J[5] * az
        hz = J[6] * ax + J[7] * ay + J[8] * az
        s = 1e6 / t_on                                     # N m -> uN m, per second of coil-on time
        y0 = (J[0] * dx + J[1] * dy + J[2] * dz + (ay * hz - az * hy) * dt_s) * s
        y1 = (J[3] * dx + J[4] * dy + J[5] * dz + (az * hx - ax * hz) * dt_s) * s
        y2 = (J[6] * dx + J[7] * dy + J[8] * dz + (ax * hy - ay * hx) * dt_s) * s
        bx, by, bz = self._B
        # regressors (3-vectors): 3-5 the axes' x_i x B = (0, -Bz, By), (Bz, 0, -Bx), (-By, Bx, 0),
        # 0-2 the same times m_i
        h = self._h
        h[9], h[10], h[11] = 0.0, -bz, by
        h[12], h[13], h[14] = bz, 0.0, -bx
        h[15], h[16], h[17] = -by, bx, 0.0
        mx, my, mz = dip
        h[0], h[1], h[2] = 0.0, -mx * bz, mx * by
        h[3], h[4], h[5] = my * bz, 0.0, -my * bx
        h[6], h[7], h[8] = -mz * by, mz * bx, 0.0
        lam = math.exp(-dt_s / self.tau_s)
        A = self.A
        b = self.b
        for i in range(6):                                  # the upper triangle (_solve mirrors it)
            hi0, hi1, hi2 = h[3 * i], h[3 * i + 1], h[3 * i + 2]
            b[i] = b[i] * lam + hi0 * y0 + hi1 * y1 + hi2 * y2
            for k in range(i, 6):
                A[6 * i + k] = A[6 * i + k] * lam + hi0 * h[3 * k] + hi1 * h[3 * k + 1] + hi2 * h[3 * k + 2]
        self.yy = self.yy * lam + y0 * y0 + y1 * y1 + y2 * y2
        self.n = self.n * lam + 1.0
        self._k += 1
        if self._k % CHECK_EVERY == 0:
            self._judge()

    def _solve(self):
        # Gauss-Jordan with partial pivoting on [A | b | e_0 e_1 e_2] (6 rows of 10 in _M): after it
        # column 6 holds p = A^-1 b and columns 7-9 the first three columns of A^-1.  -> False when
        # A is singular to working precision (an axis or a field direction never excited).
        A = self.A
        M = self._M
        scale = 0.0
        for i in range(6):
            for k in range(6):
                M[10 * i + k] = A[6 * i + k] if k >= i else A[6 * k + i]
            M[10 * i + 6] = self.b[i]
            for k in range(3):
                M[10 * i + 7 + k] = 1.0 if i == k else 0.0
            scale = max(scale, abs(A[7 * i]))
        if not (scale > 0.0):
            return False
        for col in range(6):
            piv = col
            for r in range(col + 1, 6):
                if abs(M[10 * r + col]) > abs(M[10 * piv + col]):
                    piv = r
            if abs(M[10 * piv + col]) < 1e-9 * scale:
                return False
            if piv != col:
                for k in range(10):
                    M[10 * col + k], M[10 * piv + k] = M[10 * piv + k], M[10 * col + k]
            d = 1.0 / M[10 * col + col]
            for k in range(10):
                M[10 * col + k] *= d
            for r in range(6):
                f = M[10 * r + col]
                if r != col and f != 0.0:
                    for k in range(col, 10):
                        M[10 * r + k] -= f * M[10 * col + k]
        return True

    def _judge(self):
        # Solve, then judge each axis whose gain is known to se_max (s^2 from the residuals).
        if not self._solve():
            return
        M = self._M
        ssr = self.yy
        for i in range(6):
            ssr -= M[10 * i + 6] * self.b[i]
        dof = self.n - 6.0
        if dof < 20.0:
            return
        s2 = max(ssr, 0.0) / dof
        for i in range(3):
            self.residual_Am2[i] = M[10 * (3 + i) + 6]
            e = M[10 * i + 6]
            var = s2 * M[10 * i + 7 + i]
            se = math.sqrt(var) if var > 0.0 else -1.0
            self.gain[i] = e
            self.gain_se[i] = se
            if not (0.0 < se < self.se_max):
                continue
            if not self.bad[i] and e < E_BAD:
                self.bad[i] = True
                self.log.event(EV_SENSOR, "coil axis %s ineffective: torque %.2f +- %.2f of commanded"
                               % (_AXES[i], e, se))
            elif self.bad[i] and e > E_GOOD:
                self.bad[i] = False
                self.log.event(EV_SENSOR, "coil axis %s effective again: torque %.2f +- %.2f of commanded"
                               % (_AXES[i], e, se))
