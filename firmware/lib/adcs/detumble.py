# Magnetic detumbling as coil DIPOLE commands (thesis §5 "Detumbling", Eq. 5.1; Avanzini & Giulietti,
# JGCD 35(4) 2012; anchors.md §3.1).
#
# B-cross:  m = (k / |B|) (omega x b)          ->  tau = m x B = -k (I - b b^T) omega   (Eq. 5.1)
# B-dot:    m = -(k / |B|) d(b)/dt  (b = B/|B|, finite difference of the magnetometer; no gyro needed).
#           For a slowly varying inertial field d(b)/dt = -omega x b, so B-dot equals B-cross with the
#           same k; it also sees the field's orbital rotation (about 2n), which B-cross does not.
# Gain (Avanzini & Giulietti 2012, Eq. 30, "quasi-minimum-time"):  k = 2 n (1 + sin xi_m) J_min,
#   n the orbital mean motion, xi_m the inclination to the geomagnetic equator, J_min the smallest
#   principal inertia.
# Projection-based (Willis, Fisch, Seletskiy & Manchester 2024, arXiv 2407.02724, "Building a Better
#   B-dot"; anchors.md 3.2):  h = J omega,
#           m = (k/|B|) (h x b),  k = k1 exp(-k2 |b . h| / (|h| + eps))   ->  tau = -k (I - b b^T) h
#   the gain is highest when h is perpendicular to the field (where a torque can remove it) and
#   falls when h lies along B; the law's own fixed gains k1 = 5e-2 1/s, k2 = 4 (the paper's
#   Monte Carlo), per-axis clip as in the paper.  Its k acts on the momentum, so it scales with
#   the inertia by itself.
# Discrete non-monotonic ("dnm", Willis et al. 2024, the same paper's best law): the dipoles now and
#   T_S from now, m1 and m2, minimise |m1|^2 + |m2|^2 + |b1 x m1 - h|^2 + ALPHA |b1 x m1 + b2 x m2 - h|^2
#   with b1 = B/|B| and b2 = (B + T_S dB_orb/dt)/|B| the field predicted T_S ahead; m = tanh(K m1),
#   clipped per axis (the paper's K = 3e3, ALPHA = 100, T_S = 600 s).  Momentum along the field is
#   pushed off it towards where the field is going (|h| may grow for a while).  dB_orb/dt in body
#   axes comes from FieldPredictor (below); without a prediction the law is the projection law.
#   The 6x6 normal equations have a closed form (dnm_m1), so no matrix is built.
# FieldPredictor: the field's orbital rate in body axes without an estimator: the on-board model
#   field's inertial rate (adcs.environment: IGRF at the position fix) rotated into the body by a
#   coarse attitude, a TRIAD on the raw magnetometer (primary) and the diode Sun vector whenever
#   sunlit, carried by g - beta^ between TRIADs and given up PRED_T_FIX_S after the last one.
# B-dot's field rate is filtered: a first-order low-pass on d(b)/dt whose time constant follows the
#   rate, tau_f = min(bdot_tau_max_s, lag_rad / |d(b)/dt|): a fixed lag ANGLE (lag_rad of body
#   rotation, cos(0.3) = 0.96 of the dissipation kept) at any rate, strong smoothing when slow, where
#   magnetometer noise (0.3 uT on 25 uT at 1 Hz is ~0.8 deg/s of apparent rate) would dominate.
# Saturation per axis to the coil limit m_max (A m^2): "scale" (default) shrinks the whole vector by
#   the worst axis, which keeps its direction, so the torque stays dissipative (omega . tau <= 0);
#   "clip" clips each axis independently.
# Dead band (deadband_Am2 > 0): the saturated dipole goes through adcs.deadband's sigma-delta
#   modulator, so a demand below the DRV8830's VSET 6 (~0.0068 A m^2) is delivered on average as
#   pulses instead of not at all (carried in inertial space with the law's rate; B-dot has none and
#   only leaks).  Without it the projection law coasts for hours once h lies near B (its gain falls
#   by exp(-k2 |b.h|/|h|), e^-3 at |b.h| = 0.8|h|: a 1U at 1.5 deg/s asks ~2e-3 A m^2), and B-cross
#   and B-dot at the Avanzini-Giulietti gain stop near 1-2 deg/s.
#
# BiasTracker: the gyro bias during DETUMBLE, attitude-free, from the field direction rate
#   (adcs.gyrobias: b^ x beta = b^ x g - db^/dt) with fading memory (time constant tau_s), so the
#   gyro-based laws and the DETUMBLE exit see omega = g - beta^, the rate about B included.  A
#   fast tumble sweeps B through the body, which is what makes every bias component observable.
#
# Units: omega rad/s (body), B uT (body, calibrated), m A m^2 (body), k N m s.
# Flight code: CircuitPython + ulab only; command() allocates no array.

import math
from ulab import numpy as np

from adcs.deadband import Deadband
from adcs.gyrobias import GyroBias
from adcs.linalg import norm3

MU_EARTH_KM3_S2 = 398600.4418   # EGM/WGS-84 GM
R_EARTH_KM = 6378.137           # WGS-84 equatorial radius

_UT_TO_T = 1.0e-6


def mean_motion_rad_s(altitude_km=400.0):
    # Mean motion of a circular orbit at altitude_km (rad/s).
    a = R_EARTH_KM + altitude_km
    return math.sqrt(MU_EARTH_KM3_S2 / (a * a * a))


def avanzini_giulietti_gain(j_min_kg_m2, mean_motion, xi_m_rad):
    # k = 2 n (1 + sin xi_m) J_min  (Avanzini & Giulietti 2012, Eq. 30), N m s.
    return 2.0 * mean_motion * (1.0 + math.sin(xi_m_rad)) * j_min_kg_m2


def _j_min(inertia):
    # Smallest principal inertia from a 3-vector diagonal or a 3x3 symmetric matrix.
    try:
        shape = inertia.shape
    except AttributeError:
        inertia = np.array(inertia)
        shape = inertia.shape
    if shape == (3,):
        vals = [float(inertia[i]) for i in range(3)]
    elif shape == (3, 3):
        J = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                J[i, j] = 0.5 * (float(inertia[i, j]) + float(inertia[j, i]))
        ev, _vecs = np.linalg.eig(J)
        vals = [float(ev[i]) for i in range(3)]
    else:
        raise ValueError("Detumbler: inertia must be a 3-vector (diagonal) or a 3x3 matrix, kg m^2")
    for v in vals:
        if not (v > 0.0) or not math.isfinite(v):
            raise ValueError("Detumbler: inertia must be positive definite (kg m^2)")
    return min(vals)


def _inertia3x3(inertia):
    # 3x3 inertia as nested float lists (diagonal from a 3-vector).
    try:
        shape = inertia.shape
    except AttributeError:
        inertia = np.array(inertia)
        shape = inertia.shape
    if shape == (3,):
        return [[float(inertia[0]), 0.0, 0.0], [0.0, float(inertia[1]), 0.0], [0.0, 0.0, float(inertia[2])]]
    return [[float(inertia[i, j]) for j in range(3)] for i in range(3)]


MODES = ("bcross", "bdot", "projection", "dnm")
PROJ_K1 = 5.0e-2        # 1/s, Willis et al. 2024's projection-based gain k1
PROJ_K2 = 4.0           # Willis et al. 2024's k2
DNM_K = 3.0e3           # A m^2 per N m s: Willis et al. 2024's non-monotonic gain
DNM_ALPHA = 100.0       # weight of the two-step term
DNM_T_S = 600.0         # s: the horizon of the field prediction
PRED_T_FIX_S = 300.0    # s: a TRIAD attitude is used this long (the desktop study: 60-300 s alike,
                        # 900 s of gyro-carried attitude through eclipse slower)
PRED_SPAN_S = 60.0      # s: the model field's rate is its change over this span (GPS noise moves
                        # it ~0.3 uT per fix; the orbital rate is ~0.07 uT/s)
PRED_MIN_SIN = 0.2      # field and Sun at least 11.5 deg apart for a TRIAD


class Detumbler:
    # Detumbler(inertia, m_max_Am2, mode="bcross", gain=None, mean_motion=None, altitude_km=400,
    # xi_m_rad=radians(51.6), saturation="scale" ("clip" for projection), min_field_uT=1.0,
    # k1=PROJ_K1, k2=PROJ_K2, lag_rad=0.3, bdot_tau_max_s=30, deadband_Am2=0, leak=0.95, cycle_s=1)
    #
    # inertia: 3 principal values or a 3x3 matrix (kg m^2); m_max_Am2: scalar or 3 per-axis limits.
    # gain None -> Avanzini-Giulietti k from J_min, n (mean_motion or altitude_km) and xi_m.
    # command(omega_rad_s, B_uT, out, dt_s=None) -> bool: out[0:3] = dipole (A m^2); False (and out = 0)
    # when no valid command exists (non-finite input, |B| < min_field_uT, first B-dot sample).

    def __init__(self, inertia, m_max_Am2, mode="bcross", gain=None, mean_motion=None,
                 altitude_km=400.0, xi_m_rad=math.radians(51.6), saturation=None, min_field_uT=1.0,
                 k1=PROJ_K1, k2=PROJ_K2, lag_rad=0.3, bdot_tau_max_s=30.0, deadband_Am2=0.0, leak=0.95,
                 cycle_s=1.0):
        if mode not in MODES:
            raise ValueError("Detumbler: mode must be one of %s, got %r" % (", ".join(MODES), mode))
        if saturation is None:
            saturation = "clip" if mode in ("projection", "dnm") else "scale"
        if saturation not in ("scale", "clip"):
            raise ValueError("Detumbler: saturation must be 'scale' or 'clip'")
        self.mode = mode
        self.saturation = saturation
        self.j_min = _j_min(inertia)
        self.J = _inertia3x3(inertia)
        if not (k1 > 0.0 and k2 >= 0.0 and lag_rad > 0.0 and bdot_tau_max_s >= 0.0):
            raise ValueError("Detumbler: k1 > 0, k2 >= 0, lag_rad > 0, bdot_tau_max_s >= 0 required")
        self.k1 = float(k1)
        self.k2 = float(k2)
        self.lag_rad = float(lag_rad)
        self.tau_max_s = float(bdot_tau_max_s)
        try:
            mm = [float(m_max_Am2[i]) for i in range(3)]
        except TypeError:
            mm = [float(m_max_Am2)] * 3
        for v in mm:
            if not (v > 0.0) or not math.isfinite(v):
                raise ValueError("Detumbler: m_max_Am2 must be positive (A m^2)")
        self.m_max = mm
        self._mod = Deadband(deadband_Am2, mm, leak, cycle_s) if deadband_Am2 > 0.0 else None
        if mean_motion is None:
            mean_motion = mean_motion_rad_s(altitude_km)
        self.mean_motion = mean_motion
        if gain is None:
            gain = avanzini_giulietti_gain(self.j_min, mean_motion, xi_m_rad)
        if not (gain > 0.0) or not math.isfinite(gain):
            raise ValueError("Detumbler: gain must be positive (N m s)")
        self.gain = gain
        self.min_field_uT = min_field_uT
        self._bprev = [0.0, 0.0, 0.0]   # previous unit field (B-dot)
        self._have_prev = False
        self._bdot = [0.0, 0.0, 0.0]    # filtered d(b)/dt (1/s)
        self._have_bdot = False
        self.saturated = False  # last command was saturated
        self.n_invalid = 0      # commands refused for bad input

    def reset(self):
        self._have_prev = False
        self._have_bdot = False
        if self._mod is not None:
            self._mod.reset()

    def bdot_rate(self):
        # |filtered d(b)/dt| (rad/s): the field direction's rate, the rate perpendicular to B.
        d = self._bdot
        return math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) if self._have_bdot else -1.0

    def _update_bdot(self, ux, uy, uz, dt_s):
        # Backward difference of the unit field, low-passed with a rate-following time constant.
        # -> True when a filtered derivative exists.
        p = self._bprev
        had = self._have_prev
        p0, p1, p2 = p[0], p[1], p[2]
        p[0] = ux
        p[1] = uy
        p[2] = uz
        self._have_prev = True
        if not had:
            return False
        if dt_s is None or not (dt_s > 0.0):
            self.n_invalid += 1
            return False
        rx = (ux - p0) / dt_s
        ry = (uy - p1) / dt_s
        rz = (uz - p2) / dt_s
        d = self._bdot
        if not self._have_bdot:
            d[0] = rx
            d[1] = ry
            d[2] = rz
            self._have_bdot = True
            return True
        rate = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        tau = self.tau_max_s
        if rate * tau > self.lag_rad:
            tau = self.lag_rad / rate
        a = dt_s / (dt_s + tau)
        d[0] += a * (rx - d[0])
        d[1] += a * (ry - d[1])
        d[2] += a * (rz - d[2])
        return True

    def _zero(self, out):
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        self.saturated = False
        return False

    def command(self, omega_rad_s, B_uT, out, dt_s=None, bdot_orb=None):
        # bdot_orb: the field's orbital rate dB_orb/dt (uT/s, body) for "dnm" (None: projection)
        bx, by, bz = B_uT[0], B_uT[1], B_uT[2]
        bn = math.sqrt(bx * bx + by * by + bz * bz)
        if not math.isfinite(bn) or bn < self.min_field_uT:
            self.n_invalid += 1
            self._have_prev = False
            return self._zero(out)
        ux, uy, uz = bx / bn, by / bn, bz / bn
        kb = self.gain / (bn * _UT_TO_T)  # k / |B| with |B| in tesla
        if self.mode == "bdot":
            if not self._update_bdot(ux, uy, uz, dt_s):
                return self._zero(out)
            # m = -(k/|B|) db/dt, filtered backward difference of the unit field
            d = self._bdot
            mx = -kb * d[0]
            my = -kb * d[1]
            mz = -kb * d[2]
        else:
            wx, wy, wz = omega_rad_s[0], omega_rad_s[1], omega_rad_s[2]
            if not (math.isfinite(wx) and math.isfinite(wy) and math.isfinite(wz)):
                self.n_invalid += 1
                return self._zero(out)
            if self.mode == "projection" or self.mode == "dnm":
                # h = J omega; k = k1 exp(-k2 |b.h| / (|h| + eps)); m = (k/|B|) (h x b)
                J = self.J
                hx = J[0][0] * wx + J[0][1] * wy + J[0][2] * wz
                hy = J[1][0] * wx + J[1][1] * wy + J[1][2] * wz
                hz = J[2][0] * wx + J[2][1] * wy + J[2][2] * wz
                if bdot_orb is not None and self.mode == "dnm":
                    c = DNM_T_S / bn
                    ox, oy, oz = bdot_orb[0], bdot_orb[1], bdot_orb[2]
                    if math.isfinite(c * (abs(ox) + abs(oy) + abs(oz))):     # else: no prediction
                        dnm_m1(ux, uy, uz, ux + c * ox, uy + c * oy, uz + c * oz, hx, hy, hz, out)
                        for i in range(3):
                            out[i] = math.tanh(DNM_K * out[i])
                        return self._finish(out, omega_rad_s)
                hn = math.sqrt(hx * hx + hy * hy + hz * hz)
                k = self.k1 * math.exp(-self.k2 * abs(hx * ux + hy * uy + hz * uz) / (hn + 1e-12))
                kb = k / (bn * _UT_TO_T)
                wx, wy, wz = hx, hy, hz
            # m = (k/|B|) omega x b   (Eq. 5.1 realised by a dipole; h x b for projection)
            mx = kb * (wy * uz - wz * uy)
            my = kb * (wz * ux - wx * uz)
            mz = kb * (wx * uy - wy * ux)
        out[0] = mx
        out[1] = my
        out[2] = mz
        return self._finish(out, omega_rad_s)

    def _finish(self, out, omega_rad_s):
        # per-axis saturation, then the dead-band modulator
        mm = self.m_max
        self.saturated = False
        if self.saturation == "scale":
            s = 1.0
            for i in range(3):
                a = abs(out[i])
                if a * s > mm[i]:
                    s = mm[i] / a
            if s < 1.0:
                self.saturated = True
                for i in range(3):
                    out[i] = out[i] * s
        else:
            for i in range(3):
                v = out[i]
                if v > mm[i]:
                    out[i] = mm[i]
                    self.saturated = True
                elif v < -mm[i]:
                    out[i] = -mm[i]
                    self.saturated = True
        if self._mod is not None:
            self._mod.apply(out, 1.0, omega_rad_s, out)
        return True


def dnm_m1(b1x, b1y, b1z, b2x, b2y, b2z, hx, hy, hz, out):
    # m1 (N m s) of the non-monotonic two-step least squares (header), b1 unit.  Its normal
    # equations [I + (1+a) P11, a P12; a P21, I + a P22] [m1; m2] = [(1+a) X1^T h; a X2^T h]
    # (Xi = [bi]x, Pij = Xi^T Xj = (bi.bj) I - bj bi^T) reduce by the Schur complement (b2^T P21 = 0,
    # so (I + a P22)^-1 acts on P21 and X2^T h as 1/c, c = 1 + a|b2|^2) to M m1 = r with
    #   r = (1+a) h x b1 - (a^2/c) (b2 x (h x b2)) x b1                 (r is normal to b1)
    #   M = p I - (p - 1) b1 b1^T + s w w^T,   w = b2 x b1 (normal to b1),
    #   p = 2 + a - a^2 |b2|^2 / c,  s = a^2 / c,
    # whose inverse on r is  m1 = r/p - s (w.r) w / (p (p + s|w|^2)).  -> out[0:3]
    a = DNM_ALPHA
    be = b2x * b2x + b2y * b2y + b2z * b2z
    c = 1.0 + a * be
    s = a * a / c
    p = 2.0 + a - s * be
    # t = h x b2, u = b2 x t
    tx, ty, tz = hy * b2z - hz * b2y, hz * b2x - hx * b2z, hx * b2y - hy * b2x
    ux, uy, uz = b2y * tz - b2z * ty, b2z * tx - b2x * tz, b2x * ty - b2y * tx
    # r = (1+a) h x b1 - s u x b1
    vx, vy, vz = (1.0 + a) * hx - s * ux, (1.0 + a) * hy - s * uy, (1.0 + a) * hz - s * uz
    rx, ry, rz = vy * b1z - vz * b1y, vz * b1x - vx * b1z, vx * b1y - vy * b1x
    wx, wy, wz = b2y * b1z - b2z * b1y, b2z * b1x - b2x * b1z, b2x * b1y - b2y * b1x
    ww = wx * wx + wy * wy + wz * wz
    k = s * (wx * rx + wy * ry + wz * rz) / (p * (p + s * ww))
    out[0] = rx / p - k * wx
    out[1] = ry / p - k * wy
    out[2] = rz / p - k * wz
    return out


class FieldPredictor:
    # FieldPredictor(triad_mod, quat_mod, t_fix_s=PRED_T_FIX_S, span_s=PRED_SPAN_S): dB_orb/dt in
    # body axes for the "dnm" law (header).  update(t_ns, omega_rad_s, mag_body, sun_body, B_eci,
    # s_eci) -> the rate (uT/s, body; a reused array) or None.  sun_body None: no Sun vector this
    # cycle; B_eci None: no model field (no position).  Allocates no array after __init__.
    def __init__(self, triad_mod, quat_mod, t_fix_s=PRED_T_FIX_S, span_s=PRED_SPAN_S):
        self.triad = triad_mod
        self.quat = quat_mod
        self.t_fix_ns = int(t_fix_s * 1e9)
        self.span_ns = int(span_s * 1e9)
        self.q = np.zeros(4)             # body -> inertial, the coarse attitude
        self._dq = np.zeros(4)
        self._rv = np.zeros(3)
        self._B0 = np.zeros(3)           # the model field at the start of the span (uT)
        self.rate_eci = np.zeros(3)      # its rate over the last span (uT/s)
        self.out = np.zeros(3)
        self.n_fix = 0
        self.reset()

    def reset(self):
        self.have_q = False
        self._t_fix = self._t_q = self._t0 = None
        self.have_rate = False

    def update(self, t_ns, omega_rad_s, mag_body, sun_body, B_eci, s_eci):
        q = self.q
        Q = self.quat
        if self.have_q:
            dt = (t_ns - self._t_q) / 1e9
            wx, wy, wz = omega_rad_s[0], omega_rad_s[1], omega_rad_s[2]
            if 0.0 < dt <= 10.0 and math.isfinite(wx + wy + wz):
                self._rv[0:3] = (wx * dt, wy * dt, wz * dt)
                Q.normalize(Q.qmul(q, Q.exp_rv(self._rv, self._dq), q))    # q (x) exp(omega dt)
            elif dt != 0.0:
                self.have_q = False
        self._t_q = t_ns
        if B_eci is None:
            self._t0 = None
            self.have_rate = False
            return None
        if sun_body is not None and s_eci is not None:
            bx, by, bz = mag_body
            sx, sy, sz = sun_body
            # field and Sun far enough apart: |b x s| > PRED_MIN_SIN |b| |s|
            if norm3((by * sz - bz * sy, bz * sx - bx * sz, bx * sy - by * sx)) > PRED_MIN_SIN * norm3(mag_body) * norm3(sun_body):
                if self.triad.triad(mag_body, sun_body, B_eci, s_eci, q) is not None:
                    self.have_q = True
                    self._t_fix = t_ns
                    self.n_fix += 1
        t0 = self._t0
        if t0 is None or t_ns < t0:
            self._B0[0:3] = B_eci
            self._t0 = t_ns
        elif t_ns - t0 >= self.span_ns:
            dt = (t_ns - t0) / 1e9
            for i in range(3):
                self.rate_eci[i] = (B_eci[i] - self._B0[i]) / dt
            self._B0[0:3] = B_eci
            self._t0 = t_ns
            self.have_rate = True
        if not (self.have_q and self.have_rate) or t_ns - self._t_fix > self.t_fix_ns:
            return None
        return Q.rotate_inv(q, self.rate_eci, self.out)


class BiasTracker:
    # BiasTracker(tau_s=300, min_n=30, min_det=1e-3): the gyro bias during DETUMBLE (header).
    #   add(b_uT, gyro_rad_s, t_ns): one sample (raw or calibrated field, any scale: only its
    #   direction is used); the accumulated normal equations of adcs.gyrobias fade by
    #   exp(-dt/tau_s) per sample, so the estimate follows what the recent tumble made observable
    #   and the old, fast samples (where magnetometer distortion errs in proportion to the rate)
    #   stop weighing.  -> True while a well-conditioned estimate exists; then ``beta`` (rad/s)
    #   and ``rate_deg_s`` = |g - beta| of the last sample.
    def __init__(self, tau_s=300.0, min_n=30.0, min_det=1e-3):
        if not (tau_s > 0.0):
            raise ValueError("BiasTracker: tau_s must be positive (s)")
        self.tau_s = float(tau_s)
        self.min_n = float(min_n)
        self.min_det = float(min_det)
        self.gb = GyroBias()
        self.beta = [0.0, 0.0, 0.0]
        self.valid = False
        self.rate_deg_s = -1.0
        self._t_ns = None

    def reset(self):
        self.gb.reset()
        self.valid = False
        self.rate_deg_s = -1.0
        self._t_ns = None

    def add(self, B, g, t_ns):
        bx, by, bz = B[0], B[1], B[2]
        bn = math.sqrt(bx * bx + by * by + bz * bz)
        gx, gy, gz = g[0], g[1], g[2]
        if not (bn > 1.0) or not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)):
            return self.valid
        gb = self.gb
        tp = self._t_ns
        if tp is not None and (t_ns - tp) > 10 * 1000000000:
            gb.reset()          # a gap (a new DETUMBLE): no pair across it
            tp = None
        if tp is not None and t_ns > tp:
            lam = math.exp(-((t_ns - tp) / 1e9) / self.tau_s)
            a = gb.a
            for i in range(9):
                a[i] *= lam
            gb.n = gb.n * lam
        self._t_ns = t_ns
        gb.add(bx / bn, by / bn, bz / bn, gx, gy, gz, t_ns)
        r = gb.solve(self.min_n, self.min_det)
        if r is None:
            self.valid = False
            self.rate_deg_s = -1.0
            return False
        be = self.beta
        be[0], be[1], be[2] = r[0], r[1], r[2]
        wx, wy, wz = gx - r[0], gy - r[1], gz - r[2]
        self.rate_deg_s = math.sqrt(wx * wx + wy * wy + wz * wz) * (180.0 / math.pi)
        self.valid = True
        return True


TB_WIN_S = 20           # s (an int: the ns comparisons stay exact on the device's 30-bit floats):
                         # the TRIADs compared are at least this far apart
TB_LAMBDA = 0.97        # fading of the normal equations per window
TB_MIN_EIG_S2 = 2000.0  # s^2: an estimate only while N - TB_MIN_EIG_S2 I is positive definite
TB_GAP_S = 60           # s (int) without a TRIAD: the propagation is given up


class TriadBias:
    # TriadBias(quat_mod): the gyro bias in DETUMBLE from the FieldPredictor's TRIAD attitudes,
    #   which bound the error the field-direction rate (BiasTracker) leaves at slow rates.  From a
    #   TRIAD q0 the attitude qp is propagated by g - beta_ref; a TRIAD q1 TB_WIN_S later gives the
    #   body-frame error  phi = log(q1* (x) qp) = M (beta - beta_ref),
    #   M = sum_j A(t_end) A(t_j)^T dt_j  (A = Q(qp)^T, inertial -> body; the small-angle error
    #   phi' = -[w]x phi + (beta - beta_ref) carried to the window's end).  Least squares with
    #   fading memory:  N = l N + M^T M,  y = l y + M^T phi + M^T M beta_ref,  beta = N^-1 y, solved
    #   (by Cholesky) once N is well conditioned.  step(t_ns, g, q_fix, beta0) -> True while
    #   ``beta`` (rad/s) holds an estimate; q_fix a TRIAD this cycle (body -> inertial) or None,
    #   beta0 the reference while there is none.  Allocates no array after __init__.
    def __init__(self, quat_mod):
        self.quat = quat_mod
        self.qp = np.zeros(4)
        self._dq = np.zeros(4)
        self._rv = np.zeros(3)
        self._R = np.zeros((3, 3))
        self.S = np.zeros((3, 3))       # sum_j A(t_j)^T dt_j
        self.N = [0.0] * 6              # xx, xy, xz, yy, yz, zz
        self.y = [0.0] * 3
        self.beta = [0.0] * 3
        self.bref = [0.0] * 3
        self._M = [0.0] * 9
        self._c = [0.0] * 9
        self.n_sol = 0
        self.reset()

    def reset(self):
        self.valid = False
        self._t = self._t_fix = None
        for i in range(6):
            self.N[i] = 0.0
        for i in range(3):
            self.y[i] = 0.0

    def step(self, t_ns, g, q_fix, beta0):
        Q = self.quat
        qp = self.qp
        if self._t is not None:
            dt = (t_ns - self._t) / 1e9
            b = self.bref
            if 0.0 < dt <= 10.0 and t_ns - self._t_fix <= TB_GAP_S * 1000000000 and math.isfinite(g[0] + g[1] + g[2]):
                self._rv[0:3] = ((g[0] - b[0]) * dt, (g[1] - b[1]) * dt, (g[2] - b[2]) * dt)
                Q.normalize(Q.qmul(qp, Q.exp_rv(self._rv, self._dq), qp))
                R = Q.Q(qp, self._R)
                S = self.S
                for i in range(3):
                    for j in range(3):
                        S[i, j] += R[i, j] * dt
                self._t = t_ns
            else:
                self._t = None
        if q_fix is None or not math.isfinite(q_fix[0] + q_fix[1] + q_fix[2] + q_fix[3]):
            return self.valid
        if self._t is not None and t_ns - self._t_fix < TB_WIN_S * 1000000000:
            return self.valid
        if self._t is not None:
            self._solve(q_fix)
        qp[0:4] = q_fix
        S = self.S
        for i in range(3):
            for j in range(3):
                S[i, j] = 0.0
        self._t = self._t_fix = t_ns
        src = self.beta if self.valid else beta0
        for i in range(3):
            self.bref[i] = src[i]
        return self.valid

    def _solve(self, q1):
        # phi = log(q1* (x) qp), full angle, body frame
        Q = self.quat
        qe = Q.qmul(Q.conj(q1, self._dq), self.qp, self._dq)
        w, vx, vy, vz = qe[0], qe[1], qe[2], qe[3]
        if w < 0.0:
            w, vx, vy, vz = -w, -vx, -vy, -vz
        vn = math.sqrt(vx * vx + vy * vy + vz * vz)
        k = 2.0 * math.atan2(vn, w) / vn if vn > 1e-9 else 2.0
        p = (k * vx, k * vy, k * vz)
        # M = A(t_end) S = Q(qp)^T S, then c = M^T M (both flat, row-major)
        R = Q.Q(self.qp, self._R)
        S = self.S
        M = self._M
        c = self._c
        for i in range(3):
            for j in range(3):
                M[3 * i + j] = R[0, i] * S[0, j] + R[1, i] * S[1, j] + R[2, i] * S[2, j]
        for i in range(3):
            for j in range(3):
                c[3 * i + j] = M[i] * M[j] + M[3 + i] * M[3 + j] + M[6 + i] * M[6 + j]
        N = self.N
        y = self.y
        b = self.bref
        lam = TB_LAMBDA
        k = 0
        for i in range(3):
            for j in range(i, 3):
                N[k] = lam * N[k] + c[3 * i + j]
                k += 1
            y[i] = (lam * y[i] + M[i] * p[0] + M[3 + i] * p[1] + M[6 + i] * p[2]
                    + c[3 * i] * b[0] + c[3 * i + 1] * b[1] + c[3 * i + 2] * b[2])
        if _chol3_solve(N, y, TB_MIN_EIG_S2, None) and _chol3_solve(N, y, 0.0, self.beta):
            self.valid = True
            self.n_sol += 1


def _chol3_solve(a, r, shift, out):
    # Cholesky of the symmetric 3x3 a - shift I (a = xx, xy, xz, yy, yz, zz): False unless positive
    # definite; then, with out given, out = (a - shift I)^-1 r.
    l00 = a[0] - shift
    if not (l00 > 0.0):
        return False
    l00 = math.sqrt(l00)
    l10 = a[1] / l00
    l20 = a[2] / l00
    l11 = a[3] - shift - l10 * l10
    if not (l11 > 0.0):
        return False
    l11 = math.sqrt(l11)
    l21 = (a[4] - l20 * l10) / l11
    l22 = a[5] - shift - l20 * l20 - l21 * l21
    if not (l22 > 0.0):
        return False
    l22 = math.sqrt(l22)
    if out is not None:
        z0 = r[0] / l00
        z1 = (r[1] - l10 * z0) / l11
        z2 = (r[2] - l20 * z0 - l21 * z1) / l22
        out[2] = z2 / l22
        out[1] = (z1 - l21 * out[2]) / l11
        out[0] = (z0 - l10 * out[1] - l20 * out[2]) / l00
    return True
