"""Discrete non-monotonic detumbling (Willis, Fisch, Seletskiy & Manchester 2024, arXiv 2407.02724,
"Building a Better B-Dot"; anchors.md §3.2), for the ``adcs detumble-mc`` study of issue 14.

Not flight code.  The law is written as flight code would be (plain floats, nothing allocated per
call, the flight's dead-band modulator), but it is not on the drive: on the twin it beats the
flight's projection law only when it is given a good prediction of the field (below), which the
uncalibrated magnetometer of DETUMBLE cannot give, and the frozen flight image has no room for it
(``tests/device/test_frozen_flash.py``: 1.3 KB compiled, the image about 1 KB from its margin).

The law.  The field T_S from now is predicted from its orbital rate in the present body axes,
B2 = B1 + T_S dB_orb/dt, with b1 = B1/|B1| and b2 = B2/|B1| (so a field that will be stronger
weighs more, as in the paper's code).  The dipoles now and then, m1 and m2, minimise

    |m1|^2 + |m2|^2 + |b1 x m1 - h|^2 + ALPHA |b1 x m1 + b2 x m2 - h|^2,     h = J omega

(the torque m x B = -|B| (b x m) removes h now, and over the two steps), a 6x6 symmetric positive
definite system; the command is m = tanh(K m1), clipped per axis to the coil limits, then the
flight's dead-band modulator (``adcs.deadband``).  When h lies along B1 the law pushes h off the
field now, towards where B2 will remove it: |h| may grow for a while (non-monotonic).  The paper's
gains: K = 3e3 (A m^2 per N m s), ALPHA = 100, T_S = 600 s.

dB_orb/dt in body axes is either given (``bdot_orb``: the study's true field rate) or estimated
the paper's way, from the magnetometer and the gyro: the measured field change minus the body's
rotation, as a finite rotation, r = (B_k - R(-omega dt) B_{k-1}) / dt, low-passed over TAU_S with
the filter state carried in inertial space (rotated by -omega dt each cycle).  With the raw
magnetometer of DETUMBLE (scale errors of 20 % per axis, 1 uT offsets under the thesis priors)
the body's rotation leaks into r as (D - I)(omega x B), several times the ~0.07 uT/s orbital rate.

Units: omega rad/s, B uT (body), dB_orb/dt uT/s (body), h N m s, m A m^2.
"""
import math

K = 3.0e3           # A m^2 per N m s: the paper's gain
ALPHA = 100.0       # weight of the two-step term
T_S = 600.0         # derivative horizon (10 min)
TAU_S = 300.0       # low-pass of the estimated orbital field rate (a 150 s double smoothing, less
                    # lag, did worse on the twin: 80 % against 95 % of 100 1U runs below 1 deg/s
                    # within 1.5 h)
_ZERO3 = (0.0, 0.0, 0.0)


def rotate_by_rate(v, w, dt, out):
    """out = R(-w dt) v: a vector fixed in inertial space, in body axes dt later (Rodrigues about
    -w by |w| dt); out may be v."""
    w0, w1, w2 = w[0], w[1], w[2]
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    v0, v1, v2 = v[0], v[1], v[2]
    phi = wn * dt
    if not (phi > 1e-12):
        out[0], out[1], out[2] = v0, v1, v2
        return
    kx, ky, kz = -w0 / wn, -w1 / wn, -w2 / wn
    c, s = math.cos(phi), math.sin(phi)
    kv = (kx * v0 + ky * v1 + kz * v2) * (1.0 - c)
    out[0] = v0 * c + (ky * v2 - kz * v1) * s + kx * kv
    out[1] = v1 * c + (kz * v0 - kx * v2) * s + ky * kv
    out[2] = v2 * c + (kx * v1 - ky * v0) * s + kz * kv


def dnm_solve(b1, b2, h, A, out):
    """The two-step least squares (module docstring): (I + Q) [m1; m2] = q with
    Q = [[(1 + ALPHA) P11, ALPHA P12], [ALPHA P21, ALPHA P22]], Pij = [bi]x^T [bj]x
    = (bi . bj) I - bj bi^T, q = [(1 + ALPHA) h x b1; ALPHA h x b2]  ([b]x^T y = y x b).
    A: 42 floats (the 6x7 augmented matrix, reused); out[0:3] = m1 (N m s).  Gauss-Jordan without
    pivoting: the matrix is I plus a Gram matrix, so every pivot is at least 1."""
    al = ALPHA
    for i in range(6):
        bi = b1 if i < 3 else b2
        r = i % 3
        for j in range(6):
            bj = b1 if j < 3 else b2
            c = j % 3
            p = -bj[r] * bi[c]
            if r == c:
                p += bi[0] * bj[0] + bi[1] * bj[1] + bi[2] * bj[2]
            wt = (1.0 + al) if (i < 3 and j < 3) else al
            A[7 * i + j] = wt * p + (1.0 if i == j else 0.0)
        r1, r2 = (r + 1) % 3, (r + 2) % 3
        A[7 * i + 6] = ((1.0 + al) if i < 3 else al) * (h[r1] * bi[r2] - h[r2] * bi[r1])
    for k in range(6):
        d = A[7 * k + k]
        for j in range(k, 7):
            A[7 * k + j] /= d
        for i in range(6):
            f = A[7 * i + k]
            if i != k and f != 0.0:
                for j in range(k, 7):
                    A[7 * i + j] -= f * A[7 * k + j]
    out[0], out[1], out[2] = A[6], A[13], A[20]


class DnmLaw:
    """DnmLaw(inertia, m_max_Am2, deadband_Am2=0, leak=0.95, cycle_s=1): the law with the flight
    Detumbler's command interface.  inertia: 3 principal values or 3x3 nested lists (kg m^2);
    m_max_Am2: 3 per-axis coil limits.

    command(omega_rad_s, B_uT, out, dt_s=None, bdot_orb=None) -> bool: out[0:3] = dipole (A m^2);
    False (out = 0) for a non-finite input or |B| < 1 uT (and the field-rate filter restarts).
    ``bdot_orb``: dB_orb/dt (uT/s, body) to use instead of the estimate; until the estimate has
    10 samples, b2 = b1."""

    def __init__(self, inertia, m_max_Am2, deadband_Am2=0.0, leak=0.95, cycle_s=1.0):
        from boards.twin import shimpath

        shimpath.activate()
        from adcs.deadband import Deadband

        try:
            J = [[float(inertia[i][j]) for j in range(3)] for i in range(3)]
        except TypeError:
            J = [[float(inertia[i]) if i == j else 0.0 for j in range(3)] for i in range(3)]
        if not all(J[i][i] > 0.0 and math.isfinite(J[i][i]) for i in range(3)):
            raise ValueError("DnmLaw: inertia must be positive (kg m^2), got %r" % (inertia,))
        mm = [float(m_max_Am2[i]) for i in range(3)]
        if not all(v > 0.0 and math.isfinite(v) for v in mm):
            raise ValueError("DnmLaw: m_max_Am2 must be 3 positive limits (A m^2), got %r" % (m_max_Am2,))
        self.J = J
        self.m_max = mm
        self._mod = Deadband(deadband_Am2, mm, leak, cycle_s) if deadband_Am2 > 0.0 else None
        self._A = [0.0] * 42            # the 6x7 augmented system (dnm_solve)
        self._Bp = [0.0, 0.0, 0.0]      # previous field (uT)
        self.ob = [0.0, 0.0, 0.0]       # the estimated orbital field rate, body axes (uT/s)
        self._v = [0.0, 0.0, 0.0]
        self._h = [0.0, 0.0, 0.0]
        self._b1 = [0.0, 0.0, 0.0]
        self._b2 = [0.0, 0.0, 0.0]
        self.n_ob = 0                   # samples in the field-rate filter
        self.saturated = False
        self.n_invalid = 0

    def reset(self):
        self.n_ob = 0
        if self._mod is not None:
            self._mod.reset()

    def _update_orbit_rate(self, w, B, dt_s):
        # r = (B_k - R(-w dt) B_{k-1}) / dt, low-passed over TAU_S in inertial space -> True once
        # the estimate has 10 samples
        Bp, v, n = self._Bp, self._v, self.n_ob
        ok = n > 0 and dt_s is not None and 0.0 < dt_s <= 10.0
        if ok:
            rotate_by_rate(Bp, w, dt_s, v)
            ob = self.ob
            rotate_by_rate(ob, w, dt_s, ob)
            a = 1.0 / n if n < TAU_S / dt_s else dt_s / TAU_S
            for i in range(3):
                ob[i] += a * ((B[i] - v[i]) / dt_s - ob[i])
        elif n > 0:
            n = 0                       # a gap: start the filter again
        for i in range(3):
            Bp[i] = B[i]
        self.n_ob = n + 1
        return ok and n >= 10

    def _zero(self, out):
        out[0] = out[1] = out[2] = 0.0
        self.saturated = False
        self.n_invalid += 1
        return False

    def command(self, omega_rad_s, B_uT, out, dt_s=None, bdot_orb=None):
        bx, by, bz = B_uT[0], B_uT[1], B_uT[2]
        bn = math.sqrt(bx * bx + by * by + bz * bz)
        if not math.isfinite(bn) or bn < 1.0:
            self.n_ob = 0
            return self._zero(out)
        if omega_rad_s is None:
            return self._zero(out)
        wx, wy, wz = omega_rad_s[0], omega_rad_s[1], omega_rad_s[2]
        if not (math.isfinite(wx) and math.isfinite(wy) and math.isfinite(wz)):
            return self._zero(out)
        have = self._update_orbit_rate(omega_rad_s, B_uT, dt_s)
        ob = bdot_orb if bdot_orb is not None else (self.ob if have else _ZERO3)
        J, h, b1, b2 = self.J, self._h, self._b1, self._b2
        for i in range(3):
            h[i] = J[i][0] * wx + J[i][1] * wy + J[i][2] * wz
            b1[i] = B_uT[i] / bn
            b2[i] = (B_uT[i] + T_S * ob[i]) / bn
        dnm_solve(b1, b2, h, self._A, out)
        mm = self.m_max
        self.saturated = False
        for i in range(3):
            e = math.exp(-2.0 * min(abs(K * out[i]), 40.0))
            v = math.copysign((1.0 - e) / (1.0 + e), out[i])          # tanh(K m1)
            if abs(v) > mm[i]:
                v = math.copysign(mm[i], v)
                self.saturated = True
            out[i] = v
        if self._mod is not None:
            self._mod.apply(out, 1.0, omega_rad_s, out)
        return True
