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
# Saturation per axis to the coil limit m_max (A m^2): "scale" (default) shrinks the whole vector by
#   the worst axis, which keeps its direction, so the torque stays dissipative (omega . tau <= 0);
#   "clip" clips each axis independently.
#
# Units: omega rad/s (body), B uT (body, calibrated), m A m^2 (body), k N m s.
# Flight code: CircuitPython + ulab only; command() allocates nothing.

import math
from ulab import numpy as np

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


class Detumbler:
    # Detumbler(inertia, m_max_Am2, mode="bcross", gain=None, mean_motion=None, altitude_km=400,
    # xi_m_rad=radians(51.6), saturation="scale", min_field_uT=1.0)
    #
    # inertia: 3 principal values or a 3x3 matrix (kg m^2); m_max_Am2: scalar or 3 per-axis limits.
    # gain None -> Avanzini-Giulietti k from J_min, n (mean_motion or altitude_km) and xi_m.
    # command(omega_rad_s, B_uT, out, dt_s=None) -> bool: out[0:3] = dipole (A m^2); False (and out = 0)
    # when no valid command exists (non-finite input, |B| < min_field_uT, first B-dot sample).

    def __init__(self, inertia, m_max_Am2, mode="bcross", gain=None, mean_motion=None,
                 altitude_km=400.0, xi_m_rad=math.radians(51.6), saturation="scale", min_field_uT=1.0):
        if mode not in ("bcross", "bdot"):
            raise ValueError("Detumbler: mode must be 'bcross' or 'bdot'")
        if saturation not in ("scale", "clip"):
            raise ValueError("Detumbler: saturation must be 'scale' or 'clip'")
        self.mode = mode
        self.saturation = saturation
        self.j_min = _j_min(inertia)
        try:
            mm = [float(m_max_Am2[i]) for i in range(3)]
        except TypeError:
            mm = [float(m_max_Am2)] * 3
        for v in mm:
            if not (v > 0.0) or not math.isfinite(v):
                raise ValueError("Detumbler: m_max_Am2 must be positive (A m^2)")
        self.m_max = mm
        if mean_motion is None:
            mean_motion = mean_motion_rad_s(altitude_km)
        self.mean_motion = mean_motion
        if gain is None:
            gain = avanzini_giulietti_gain(self.j_min, mean_motion, xi_m_rad)
        if not (gain > 0.0) or not math.isfinite(gain):
            raise ValueError("Detumbler: gain must be positive (N m s)")
        self.gain = gain
        self.min_field_uT = min_field_uT
        self._bprev = None      # previous unit field (B-dot)
        self.saturated = False  # last command was saturated
        self.n_invalid = 0      # commands refused for bad input

    def reset(self):
        self._bprev = None

    def _zero(self, out):
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        self.saturated = False
        return False

    def command(self, omega_rad_s, B_uT, out, dt_s=None):
        bx, by, bz = B_uT[0], B_uT[1], B_uT[2]
        bn = math.sqrt(bx * bx + by * by + bz * bz)
        if not math.isfinite(bn) or bn < self.min_field_uT:
            self.n_invalid += 1
            self._bprev = None
            return self._zero(out)
        ux, uy, uz = bx / bn, by / bn, bz / bn
        kb = self.gain / (bn * _UT_TO_T)  # k / |B| with |B| in tesla
        if self.mode == "bcross":
            wx, wy, wz = omega_rad_s[0], omega_rad_s[1], omega_rad_s[2]
            if not (math.isfinite(wx) and math.isfinite(wy) and math.isfinite(wz)):
                self.n_invalid += 1
                return self._zero(out)
            # m = (k/|B|) omega x b   (Eq. 5.1 realised by a dipole)
            mx = kb * (wy * uz - wz * uy)
            my = kb * (wz * ux - wx * uz)
            mz = kb * (wx * uy - wy * ux)
        else:
            prev = self._bprev
            self._bprev = (ux, uy, uz)
            if prev is None:
                return self._zero(out)
            if dt_s is None or not (dt_s > 0.0):
                self.n_invalid += 1
                return self._zero(out)
            # m = -(k/|B|) db/dt, backward difference of the unit field
            f = -kb / dt_s
            mx = f * (ux - prev[0])
            my = f * (uy - prev[1])
            mz = f * (uz - prev[2])
        mm = self.m_max
        self.saturated = False
        if self.saturation == "scale":
            s = 1.0
            for v, lim in ((mx, mm[0]), (my, mm[1]), (mz, mm[2])):
                a = abs(v)
                if a * s > lim:
                    s = lim / a
            if s < 1.0:
                self.saturated = True
                mx *= s
                my *= s
                mz *= s
        else:
            lims = (mm[0], mm[1], mm[2])
            vals = [mx, my, mz]
            for i in range(3):
                if vals[i] > lims[i]:
                    vals[i] = lims[i]
                    self.saturated = True
                elif vals[i] < -lims[i]:
                    vals[i] = -lims[i]
                    self.saturated = True
            mx, my, mz = vals[0], vals[1], vals[2]
        out[0] = mx
        out[1] = my
        out[2] = mz
        return True
