"""Discrete non-monotonic detumbling (Willis, Fisch, Seletskiy & Manchester 2024, arXiv 2407.02724,
"Building a Better B-Dot"; anchors.md §3.2), for the ``adcs detumble-mc`` study of issue 14.

Not flight code: desktop numpy.  On the twin it beats the flight's projection law only when it is
given a good prediction of the field (below): its own estimate from the uncalibrated magnetometer
of DETUMBLE is not one.  The flight's version of the law (adcs.detumble, ``detumble_law = "dnm"``)
takes the prediction from the on-board models and a coarse TRIAD attitude instead
(adcs.detumble.FieldPredictor).
It drives the coils through the flight's own dead-band modulator (``adcs.deadband``).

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

import numpy as np
from scipy.spatial.transform import Rotation

K = 3.0e3           # A m^2 per N m s: the paper's gain
ALPHA = 100.0       # weight of the two-step term
T_S = 600.0         # derivative horizon (10 min)
TAU_S = 300.0       # low-pass of the estimated orbital field rate (a 150 s double smoothing, less
                    # lag, did worse on the twin: 80 % against 95 % of 100 1U runs below 1 deg/s
                    # within 1.5 h)


def _hat(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def dnm_solve(b1, b2, h):
    """m1 (N m s) of the two-step least squares (module docstring), from its normal equations
    (I + Q) [m1; m2] = q, Q = [[(1 + ALPHA) P11, ALPHA P12], [ALPHA P21, ALPHA P22]],
    Pij = [bi]x^T [bj]x, q = [(1 + ALPHA) [b1]x^T h; ALPHA [b2]x^T h]."""
    X1, X2 = _hat(b1), _hat(b2)
    a = ALPHA
    Q = np.block([[(1.0 + a) * X1.T @ X1, a * X1.T @ X2], [a * X2.T @ X1, a * X2.T @ X2]])
    q = np.concatenate([(1.0 + a) * X1.T @ h, a * X2.T @ h])
    return np.linalg.solve(np.eye(6) + Q, q)[:3]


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

        J = np.asarray(inertia, float)
        J = np.diag(J) if J.shape == (3,) else J
        if J.shape != (3, 3) or not np.all(np.isfinite(J)) or not np.all(np.diag(J) > 0.0):
            raise ValueError("DnmLaw: inertia must be 3 positive values or a 3x3 matrix (kg m^2), got %r" % (inertia,))
        mm = np.asarray(m_max_Am2, float)
        if mm.shape != (3,) or not np.all(np.isfinite(mm)) or not np.all(mm > 0.0):
            raise ValueError("DnmLaw: m_max_Am2 must be 3 positive limits (A m^2), got %r" % (m_max_Am2,))
        self.J = J
        self.m_max = mm
        self._mod = Deadband(deadband_Am2, mm.tolist(), leak, cycle_s) if deadband_Am2 > 0.0 else None
        self._Bp = np.zeros(3)          # previous field (uT)
        self.ob = np.zeros(3)           # the estimated orbital field rate, body axes (uT/s)
        self.n_ob = 0                   # samples in the field-rate filter
        self.saturated = False
        self.n_invalid = 0

    def reset(self):
        self.n_ob = 0
        if self._mod is not None:
            self._mod.reset()

    def _update_orbit_rate(self, w, B, dt_s):
        # r = (B_k - R(-w dt) B_{k-1}) / dt, low-passed over TAU_S in inertial space (the state
        # turned by R(-w dt) each cycle) -> True once the estimate has 10 samples
        n = self.n_ob
        ok = n > 0 and dt_s is not None and 0.0 < dt_s <= 10.0
        if ok:
            R = Rotation.from_rotvec(-w * dt_s)
            a = 1.0 / n if n < TAU_S / dt_s else dt_s / TAU_S
            self.ob = R.apply(self.ob)
            self.ob += a * ((B - R.apply(self._Bp)) / dt_s - self.ob)
        elif n > 0:
            n = 0                       # a gap: start the filter again
        self._Bp = B
        self.n_ob = n + 1
        return ok and n >= 10

    def _zero(self, out):
        out[0] = out[1] = out[2] = 0.0
        self.saturated = False
        self.n_invalid += 1
        return False

    def command(self, omega_rad_s, B_uT, out, dt_s=None, bdot_orb=None):
        B = np.array([float(B_uT[i]) for i in range(3)])
        bn = float(np.linalg.norm(B))
        if not math.isfinite(bn) or bn < 1.0:
            self.n_ob = 0
            return self._zero(out)
        if omega_rad_s is None:
            return self._zero(out)
        w = np.array([float(omega_rad_s[i]) for i in range(3)])
        if not np.all(np.isfinite(w)):
            return self._zero(out)
        have = self._update_orbit_rate(w, B, dt_s)
        ob = np.asarray(bdot_orb, float) if bdot_orb is not None else (self.ob if have else np.zeros(3))
        m = np.tanh(K * dnm_solve(B / bn, (B + T_S * ob) / bn, self.J @ w))
        self.saturated = bool(np.any(np.abs(m) > self.m_max))
        m = np.clip(m, -self.m_max, self.m_max)
        for i in range(3):
            out[i] = float(m[i])
        if self._mod is not None:
            self._mod.apply(out, 1.0, omega_rad_s, out)
        return True
