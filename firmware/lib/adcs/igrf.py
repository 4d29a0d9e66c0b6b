# IGRF-14 main field with secular variation, on board (CircuitPython + ulab).
#
#     from adcs.igrf import IGRF
#     m = IGRF(degree=13)                      # loads igrf14.txt once (next to this file)
#     m.field_eci(r_eci_km, t_ns, out)         # out[0:3] = B in uT, ECI (GCRF) axes
#     m.field_ecef(r_ecef_km, t_ns, out)       # out[0:3] = B in uT, ECEF axes
#     m.field_spherical(r_km, colat_rad, elon_rad, t_ns, out)
#                                              # out = [B_r, B_theta, B_phi] in uT (geocentric)
#
# Model (thesis Eq. 2.x "IGRF"; Alken et al. 2021 / IGRF-14 release): the
# geocentric potential V = a sum_n (a/r)^(n+1) sum_m (g_nm cos m phi + h_nm sin m phi)
# P_n^m(cos theta), a = 6371.2 km, with Schmidt semi-normalised P_n^m, and
# B = -grad V:
#     B_r     =  sum (n+1) (a/r)^(n+2) (g cos + h sin) P
#     B_theta = -sum       (a/r)^(n+2) (g cos + h sin) dP/dtheta
#     B_phi   =  sum m     (a/r)^(n+2) (g sin - h cos) P / sin theta
# P and dP/dtheta by the standard recursion (degree-by-degree, vectorised over m):
#     P_n^m = [(2n-1) cos th P_{n-1}^m - sqrt((n-1)^2 - m^2) P_{n-2}^m] / sqrt(n^2 - m^2)   (m < n)
#     P_n^n = sqrt((2n-1)/(2n)) sin th P_{n-1}^{n-1}                                       (n >= 2)
# Coefficients are linear in time between the stored epochs (IGRF definition;
# igrf14.txt holds 2020.0, 2025.0 and 2030.0 = 2025 + 5 years of SV), the
# interpolation weight is exact calendar time between Jan-1 epochs, as in ppigrf.
# After 2030.0 the last secular variation is extrapolated up to EXTRAP_YEARS
# (``self.extrapolated`` is then True); earlier than the first epoch raises.
#
# Memory: everything is preallocated in __init__ (flat float32 arrays of
# K = (N+1)(N+2)/2 entries, 105 for N = 13): 3 epochs x (g, h) + work arrays,
# 8.7 KB at degree 13 (5.8 / 4.4 / 2.6 KB at 10 / 8 / 5).  A call leaves nothing
# behind; its short-lived temporaries peak at 2.4 KB (degree 13).
#
# Measured (ground/benchmarks/bench_env.py, strict twin, float32):
# * vs the official IGRF-14 check values (rows 1-12): <= 0.018 nT per component;
# * vs ppigrf 2.1.0 at the same degree, 80 random LEO points 2020-2030:
#   max 0.05 nT, rms 0.008 nT at every degree (13, 10, 8, 5) = the float32 cost;
# * truncation vs the full degree-13 field in LEO: max 24 nT (degree 10),
#   111 nT (8), 791 nT (5);
# * ~570 ulab entry points per field_eci at degree 13 (260 at degree 5),
#   element reads/writes included: roughly 10-25 ms on a SAMD51 (estimate, not
#   a hardware timing).
import math

from ulab import numpy as np

from adcs import frames

A_KM = 6371.2                 # IGRF reference radius (km)
EXTRAP_YEARS = 5              # allowed SV extrapolation past the last epoch
RECOMPUTE_NS = 3600 * 1000000000   # coefficients re-interpolated when t moves by more (<= 0.002 nT)


def _default_path(module_file=None):
    # igrf14.txt next to this file; a module frozen into the firmware has a relative
    # __file__ ("adcs/igrf.py", boards/pycubed/firmware/README.md) or none: then the
    # drive's /lib/adcs/igrf14.txt (a /adcs folder would shadow the frozen package)
    try:
        f = module_file or __file__
    except NameError:  # pragma: no cover - no __file__ at all
        f = ""
    if f.startswith("/") or f[1:3] in (":/", ":\\"):      # absolute (POSIX, or a desktop's C:\)
        return f.replace("\\", "/").rsplit("/", 1)[0] + "/igrf14.txt"
    return "/lib/adcs/igrf14.txt"


class IGRF:
    def __init__(self, degree=13, path=None):
        if not isinstance(degree, int) or degree < 1:
            raise ValueError("IGRF degree must be an int >= 1, got %r" % (degree,))
        path = path or _default_path()
        self.degree = degree
        self._load(path, degree)
        k = (degree + 1) * (degree + 2) // 2
        self.n_terms = k
        # recursion factors and per-term constants (flat index k(n, m) = n(n+1)/2 + m)
        self._A = np.zeros(k)
        self._B = np.zeros(k)
        self._n1 = np.zeros(k)       # n + 1
        self._n2 = np.zeros(k)       # n + 2
        self._m = np.zeros(k)        # m
        self._D = [0.0, 1.0]
        for n in range(0, degree + 1):
            r = n * (n + 1) // 2
            for m in range(0, n + 1):
                self._n1[r + m] = n + 1
                self._n2[r + m] = n + 2
                self._m[r + m] = m
                if m < n:
                    s = math.sqrt(n * n - m * m)
                    self._A[r + m] = (2 * n - 1) / s
                    self._B[r + m] = math.sqrt((n - 1) * (n - 1) - m * m) / s if m < n - 1 else 0.0
            if n >= 2:
                self._D.append(math.sqrt((2.0 * n - 1.0) / (2.0 * n)))
        # work arrays
        self.g = np.zeros(k)
        self.h = np.zeros(k)
        self.P = np.zeros(k)
        self.dP = np.zeros(k)
        self._cm = np.zeros(k)
        self._sm = np.zeros(k)
        self._w = np.zeros(k)
        self._ones = np.ones(k)           # sums as dot(x, ones): ulab's float sum is mean*n and loses bits
        self._sph = np.zeros(3)
        self._r = np.zeros(3)
        self._b = np.zeros(3)
        self.frames = frames.Frames()
        self._t = None
        self.extrapolated = False

    # -- coefficient file ---------------------------------------------------
    def _load(self, path, degree):
        epochs = None
        nmax = None
        rows = 0
        k = (degree + 1) * (degree + 2) // 2
        with open(path) as f:
            for line in f:
                line = line.strip()
                if not line or line[0] == "#":
                    continue
                parts = line.split()
                if parts[0] == "IGRF":
                    nmax = int(parts[2])
                    if degree > nmax:
                        raise ValueError("IGRF degree %d > %d available in %s" % (degree, nmax, path))
                    continue
                if parts[0] == "EPOCHS":
                    epochs = [float(p) for p in parts[1:]]
                    ne = len(epochs)
                    self._gE = np.zeros((ne, k))
                    self._hE = np.zeros((ne, k))
                    continue
                if epochs is None:
                    raise ValueError("IGRF file %s: coefficient row before the EPOCHS line" % path)
                n = int(parts[0])
                m = int(parts[1])
                if n > degree:
                    break
                if len(parts) != 2 + 2 * ne:
                    raise ValueError("IGRF file %s: row n=%d m=%d has %d values, expected %d"
                                     % (path, n, m, len(parts) - 2, 2 * ne))
                j = n * (n + 1) // 2 + m
                for e in range(ne):
                    self._gE[e, j] = float(parts[2 + 2 * e])
                    self._hE[e, j] = float(parts[3 + 2 * e])
                rows += 1
        want = degree * (degree + 3) // 2
        if epochs is None or rows != want:
            raise ValueError("IGRF file %s: found %d coefficient rows, degree %d needs %d" % (path, rows, degree, want))
        self.epochs = epochs
        self._ep_ns = []
        for e in epochs:
            y = int(e)
            if abs(e - y) > 1e-6:
                raise ValueError("IGRF file %s: epoch %r is not a whole year" % (path, e))
            self._ep_ns.append(frames.year_start_ns(y))

    def set_time(self, t_ns):
        # Interpolate g, h to t_ns (linear between epochs; IGRF definition).
        if not isinstance(t_ns, int):
            raise TypeError("t_ns must be an int (UTC ns since J2000)")
        if self._t is not None and abs(t_ns - self._t) < RECOMPUTE_NS:
            return
        ep = self._ep_ns
        if t_ns < ep[0]:
            raise ValueError("IGRF: time before the first coefficient epoch %.1f" % self.epochs[0])
        last = len(ep) - 1
        if t_ns > ep[last] + EXTRAP_YEARS * 365 * frames.NS_PER_DAY:
            raise ValueError("IGRF: time more than %d years after the last epoch %.1f" % (EXTRAP_YEARS, self.epochs[last]))
        i = 0
        while i < last - 1 and t_ns >= ep[i + 1]:
            i += 1
        self.extrapolated = t_ns > ep[last]
        w = (t_ns - ep[i]) / (ep[i + 1] - ep[i])
        # g = g_i + w (g_{i+1} - g_i), in place
        self.g[:] = self._gE[i + 1]
        self.g -= self._gE[i]
        self.g *= w
        self.g += self._gE[i]
        self.h[:] = self._hE[i + 1]
        self.h -= self._hE[i]
        self.h *= w
        self.h += self._hE[i]
        self._t = t_ns

    # -- synthesis ----------------------------------------------------------
    def _legendre(self, ct, st):
        # Fill P, dP (Schmidt semi-normalised, d/dtheta) for cos/sin theta.
        P = self.P
        dP = self.dP
        A = self._A
        B = self._B
        P[0] = 1.0
        dP[0] = 0.0
        P[1] = ct
        dP[1] = -st
        P[2] = st
        dP[2] = ct
        for n in range(2, self.degree + 1):
            rn = n * (n + 1) // 2
            r1 = rn - n
            r2 = r1 - n + 1
            # m = 0..n-1 (B = 0 at m = n-1, so row n-2 may be read one past its end)
            t = P[r1:r1 + n] * A[rn:rn + n]
            t *= ct
            u = P[r2:r2 + n] * B[rn:rn + n]
            t -= u
            dt = dP[r1:r1 + n] * ct
            v = P[r1:r1 + n] * st
            dt -= v
            dt *= A[rn:rn + n]
            u = dP[r2:r2 + n] * B[rn:rn + n]
            dt -= u
            P[rn:rn + n] = t
            dP[rn:rn + n] = dt
            # m = n
            d = self._D[n]
            p = P[r1 + n - 1]
            P[rn + n] = d * st * p
            dP[rn + n] = d * (st * dP[r1 + n - 1] + ct * p)

    def _synth(self, r_km, ct, st, phi, out):
        # out = [B_r, B_theta, B_phi] in nT at geocentric (r, theta, phi).
        if st < 1e-7:
            st = 1e-7          # at the pole: P_n^m ~ st^m keeps P/st exact
        self._legendre(ct, st)
        t = self._m * phi
        self._cm[:] = np.cos(t)
        self._sm[:] = np.sin(t)
        t = self._n2 * math.log(A_KM / r_km)
        self._w[:] = np.exp(t)                       # (a/r)^(n+2)
        gc = self.g * self._cm
        u = self.h * self._sm
        gc += u
        gc *= self._w
        u = gc * self.dP
        bt = -np.dot(u, self._ones)
        gc *= self.P
        gc *= self._n1
        br = np.dot(gc, self._ones)
        gs = self.g * self._sm
        u = self.h * self._cm
        gs -= u
        gs *= self._w
        gs *= self._m
        gs *= self.P
        bp = np.dot(gs, self._ones) / st
        out[0] = br
        out[1] = bt
        out[2] = bp
        return out

    @staticmethod
    def _check_r(r_km):
        if not (r_km > 1000.0):
            raise ValueError("IGRF: radius %r km is not a position in km (|r| must be > 1000 km)" % (r_km,))
        if r_km > 1.0e6:
            raise ValueError("IGRF: radius %r km is too large (metres passed as km?)" % (r_km,))

    def field_spherical(self, r_km, colat_rad, elon_rad, t_ns, out):
        # out = [B_r, B_theta, B_phi] in uT at geocentric radius/colatitude/east longitude.
        self._check_r(r_km)
        self.set_time(t_ns)
        self._synth(r_km, math.cos(colat_rad), math.sin(colat_rad), elon_rad, out)
        out *= 0.001
        return out

    def field_ecef(self, r_ecef_km, t_ns, out):
        # out[0:3] = B in uT in ECEF axes at ECEF position r (km). out may not alias r.
        x = r_ecef_km[0]
        y = r_ecef_km[1]
        z = r_ecef_km[2]
        rho = math.sqrt(x * x + y * y)
        r = math.sqrt(rho * rho + z * z)
        self._check_r(r)
        self.set_time(t_ns)
        ct = z / r
        st = rho / r
        phi = math.atan2(y, x)
        b = self._synth(r, ct, st, phi, self._sph)
        br = b[0] * 0.001
        bt = b[1] * 0.001
        bp = b[2] * 0.001
        cp = math.cos(phi)
        sp = math.sin(phi)
        # B = B_r r^ + B_th th^ + B_ph ph^ ; r^ = r/|r|, th^ = (ct cp, ct sp, -st), ph^ = (-sp, cp, 0)
        out[0] = br * x / r + bt * ct * cp - bp * sp
        out[1] = br * y / r + bt * ct * sp + bp * cp
        out[2] = br * z / r - bt * st
        return out

    def field_eci(self, r_eci_km, t_ns, out):
        # out[0:3] = B in uT in ECI (GCRF) axes at ECI position r (km).
        self.frames.eci_to_ecef(r_eci_km, t_ns, self._r)
        self.field_ecef(self._r, t_ns, self._b)
        self.frames.ecef_to_eci(self._b, t_ns, out)
        return out
