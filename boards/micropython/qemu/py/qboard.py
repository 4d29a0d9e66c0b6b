# qboard: a deterministic synthetic board for the ports/qemu cycle-time benchmark
# (boards/micropython/qemu/README.md).  Plain CircuitPython-compatible Python + ulab; implements
# the board interface of boards/README.md with consistent readings from a simple model:
#
# * orbit: circular, radius R = R_E + alt_km, inclination incl_deg, RAAN 0; the initial argument
#   of latitude is a sunlit one (of 36 candidates) where the field is far from the Sun line;
# * attitude: constant body rate w_B from q0, q(t) = q0 (x) exp(w_B t / 2) (scalar first, body ->
#   inertial, as the flight code), optionally also turning about an inertial axis at w_N,
#   q(t) = exp(w_N t / 2) (x) q0 (x) exp(w_B t / 2) (body rate w_B + Q^T w_N), so that the
#   field sweeps the body sphere within minutes; torque-free, dipole commands are recorded only;
# * field: the flight code's own IGRF (adcs.igrf) at the orbit position, rotated into the body;
#   magnetometer = B_B (identity calibration) + noise; gyro = w_B + bias + noise;
# * diodes: max(0, n_i . s_B) for the six nominal normals (boards/README.md), zero in umbra
#   (adcs.sun's cylindrical shadow), + noise; position fix = the orbit position.
#
# Noise is a fixed-seed linear congruential generator (uniform, scaled to the stated sigma), so
# every run reads the same numbers.  The truth is computed in wait_until(t) (the time at which
# the ADCS reads); qdrive.py times wait_until separately and takes it out of the cycle figure.
import math

from ulab import numpy as np

from adcs import igrf as _igrf
from adcs import sun as _sun

R_EARTH_KM = 6378.137
MU_KM3_S2 = 398600.4418
NS = 1000000000
# 2025-06-01T00:00:00 UTC in ns since J2000 (2000-01-01T12:00:00 UTC): 9282.5 days
T0_NS = 9282 * 86400 * NS + 43200 * NS


class Lcg:
    # x <- (a x + c) mod 2^31 (glibc constants); uniform(-1, 1) * sqrt(3) has unit variance
    def __init__(self, seed):
        self.x = seed & 0x7FFFFFFF

    def unit(self):
        self.x = (1103515245 * self.x + 12345) & 0x7FFFFFFF
        return (self.x / 1073741824.0 - 1.0) * 1.7320508


class Board:
    name = "qemu-synthetic"

    def __init__(self, rate_deg_s=(0.2, -0.15, 0.25), bias_deg_s=(0.3, -0.2, 0.25), seed=1, rate_N_deg_s=None,
                 alt_km=420.0, incl_deg=51.6, t0_ns=T0_NS, igrf_degree=10,
                 sigma_gyro=2.73e-4, sigma_mag_uT=0.3, sigma_diode=0.01):
        d2r = math.pi / 180.0
        self.w = [r * d2r for r in rate_deg_s]
        # optional second rotation about an inertial axis, so the body axis sweeps the sphere
        self.wN = [r * d2r for r in rate_N_deg_s] if rate_N_deg_s else None
        self.bias = [b * d2r for b in bias_deg_s]
        self.rng = Lcg(seed)
        self.sg = sigma_gyro
        self.sm = sigma_mag_uT
        self.sd = sigma_diode
        self.R = R_EARTH_KM + alt_km
        self.n = math.sqrt(MU_KM3_S2 / (self.R ** 3))
        self.ci = math.cos(incl_deg * d2r)
        self.si = math.sin(incl_deg * d2r)
        self.t0 = t0_ns
        self.t = t0_ns
        h = 0.5 ** 0.5
        self.q0 = (0.5 * h + 0.5, 0.5 * h, -0.5, 0.5 * h - 0.1)      # any fixed attitude
        qn = math.sqrt(sum(c * c for c in self.q0))
        self.q0 = tuple(c / qn for c in self.q0)
        self.field = _igrf.IGRF(igrf_degree)
        self.normals = []
        al = (0.0, math.pi, math.pi / 2, -math.pi / 2, 0.0, math.pi)
        ep = (-math.pi / 4, math.pi / 4, 0.0, 0.0, math.pi / 4, -math.pi / 4)
        for a, e in zip(al, ep):
            self.normals.append((math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)))
        self.pos = np.zeros(3)
        self.B_N = np.zeros(3)
        self.s_E = np.zeros(3)
        self.s_N = np.zeros(3)
        self.gyro = [0.0, 0.0, 0.0]
        self.mag = [0.0, 0.0, 0.0]
        self.diodes = [0.0] * 6
        self.lit = True
        self.dipole = [0.0, 0.0, 0.0]
        self.n_dipole = 0
        self.n_coils_off = 0
        # start where the Sun is well up and the field is far from the Sun line (TRIAD needs the
        # two directions apart): of 36 arguments of latitude, the sunlit one with the smallest
        # |B^ . s^| among those with r^ . s^ > 0.3
        _sun.sun_eci(t0_ns, self.s_E)
        best = 2.0
        self.u0 = 0.0
        for k in range(36):
            self.u0 = k * math.pi / 18
            self._orbit(t0_ns)
            c = (self.pos[0] * self.s_E[0] + self.pos[1] * self.s_E[1] + self.pos[2] * self.s_E[2]) / self.R
            if c < 0.3:
                continue
            self.field.field_eci(self.pos, t0_ns, self.B_N)
            b = self.B_N
            bn = math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
            cb = abs(b[0] * self.s_E[0] + b[1] * self.s_E[1] + b[2] * self.s_E[2]) / bn
            if cb < best:
                best = cb
                u_best = self.u0
        self.u0 = u_best
        self._truth()

    # ---- model ------------------------------------------------------------------------------
    def _orbit(self, t):
        u = self.u0 + self.n * ((t - self.t0) / 1e9)    # int difference first, then float
        su = math.sin(u)
        p = self.pos
        p[0] = self.R * math.cos(u)
        p[1] = self.R * su * self.ci
        p[2] = self.R * su * self.si

    def _truth(self):
        ts = (self.t - self.t0) / 1e9           # int difference first, then float (boards/README.md)
        self._orbit(self.t)
        p = self.pos
        self.field.field_eci(p, self.t, self.B_N)
        _sun.sun_eci(self.t, self.s_E)
        _sun.sun_from_sat(p, self.t, self.s_N)
        self.lit = bool(_sun.in_sunlight(p, self.s_E))
        # q = q0 (x) exp(w t / 2)
        d = _qexp(self.w, ts)
        qs, qx, qy, qz = _qmul(self.q0, d)
        w = self.w
        if self.wN is not None:
            # q = exp(w_N t / 2) (x) q0 (x) exp(w_B t / 2): body rate w_B + Q(q)^T w_N
            q = _qmul(_qexp(self.wN, ts), (qs, qx, qy, qz))
            qs, qx, qy, qz = q
            wb = _rot_inv(qs, qx, qy, qz, self.wN)
            w = (w[0] + wb[0], w[1] + wb[1], w[2] + wb[2])
        BB = _rot_inv(qs, qx, qy, qz, self.B_N)
        sB = _rot_inv(qs, qx, qy, qz, self.s_N)
        g = self.rng
        for i in range(3):
            self.gyro[i] = w[i] + self.bias[i] + self.sg * g.unit()
            self.mag[i] = BB[i] + self.sm * g.unit()
        for j in range(6):
            nj = self.normals[j]
            c = nj[0] * sB[0] + nj[1] * sB[1] + nj[2] * sB[2] if self.lit else 0.0
            v = (c if c > 0.0 else 0.0) + self.sd * g.unit()
            self.diodes[j] = v if v > 0.0 else 0.0

    # ---- board interface (boards/README.md) ------------------------------------------------
    def time_ns(self):
        return self.t

    def wait_until(self, t_ns):
        if t_ns > self.t:
            self.t = t_ns
            self._truth()

    def read_gyro(self, out):
        g = self.gyro
        out[0] = g[0]
        out[1] = g[1]
        out[2] = g[2]
        return True

    def read_mag(self, out):
        m = self.mag
        out[0] = m[0]
        out[1] = m[1]
        out[2] = m[2]
        return True

    def read_sun(self, out):
        d = self.diodes
        for j in range(6):
            out[j] = d[j]
        return True

    def read_position(self, out):
        p = self.pos
        out[0] = p[0]
        out[1] = p[1]
        out[2] = p[2]
        return True

    def set_dipole(self, m):
        self.dipole[0] = m[0]
        self.dipole[1] = m[1]
        self.dipole[2] = m[2]
        self.n_dipole += 1

    def coils_off(self):
        self.dipole[0] = self.dipole[1] = self.dipole[2] = 0.0
        self.n_coils_off += 1


def _qexp(w, ts):
    # exp(w ts / 2) as a unit quaternion (scalar first)
    wx, wy, wz = w[0], w[1], w[2]
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    k = math.sin(0.5 * wn * ts) / wn if wn > 0.0 else 0.0
    return (math.cos(0.5 * wn * ts), k * wx, k * wy, k * wz)


def _qmul(a, d):
    # Hamilton product a (x) d, scalar first
    return (a[0] * d[0] - a[1] * d[1] - a[2] * d[2] - a[3] * d[3],
            a[0] * d[1] + a[1] * d[0] + a[2] * d[3] - a[3] * d[2],
            a[0] * d[2] - a[1] * d[3] + a[2] * d[0] + a[3] * d[1],
            a[0] * d[3] + a[1] * d[2] - a[2] * d[1] + a[3] * d[0])


def _rot_inv(qs, qx, qy, qz, v):
    # v_B = Q(q)^T v_N (boards/README.md)
    x, y, z = v[0], v[1], v[2]
    return ((1 - 2 * (qy * qy + qz * qz)) * x + 2 * (qx * qy + qs * qz) * y + 2 * (qx * qz - qs * qy) * z,
            2 * (qx * qy - qs * qz) * x + (1 - 2 * (qx * qx + qz * qz)) * y + 2 * (qy * qz + qs * qx) * z,
            2 * (qx * qz + qs * qy) * x + 2 * (qy * qz - qs * qx) * y + (1 - 2 * (qx * qx + qy * qy)) * z)
