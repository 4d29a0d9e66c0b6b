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
#
# Outside the table (issue 15) the model never raises: after the last epoch the last
# interval's secular variation is extrapolated linearly (as IGRF itself defines the 5
# years after its last main-field epoch), before the first epoch the first interval's
# is extrapolated backwards; beyond EXTRAP_MAX_YEARS either way the coefficients are held
# (a clock that is decades off gives a dipole-like field, never inf/NaN).  Then
#     self.extrapolated = True
#     self.years_outside = signed years outside the table (< 0 before the first epoch)
# (inside: False and 0.0), for the application to report as an event and a telemetry
# flag.  Accuracy of the extrapolation, measured against ppigrf 2.1.0
# (tests/firmware/test_igrf_robust.py, 40 LEO points, degree 13): IGRF-13's table
# (2015-2025) extrapolated 1.5 / 4.5 years past 2025 is max 260 / 433 nT (rms 87 / 143 nT,
# at most ~1 deg of field direction) off IGRF-14: the accuracy to expect of IGRF-14
# past 2030 (2031-2034 equal ppigrf's field continued with its 2025-2030 SV to 0.04 nT).
# Backwards, IGRF-14's 2020-2025 SV taken to 2019.5 / 2015.5 is max 18 / 161 nT off the
# definitive field (holding the 2020 coefficients: 55 / 496 nT).
# Inside the table the arithmetic is unchanged, bit for bit.
#
# A missing or malformed coefficient file never raises either: the model falls back
# to the built-in IGRF-14 dipole (degree 1, FALLBACK_DIPOLE, tens of percent off in
# LEO: enough for detumbling, not for fine attitude) and says why in
# ``self.load_error`` (None when the file was good); a file with a lower degree than
# asked for is used at its own degree (``self.degree``) with a reason there too.
#
# Memory: everything is preallocated in __init__ (flat float32 arrays of
# K = (N+1)(N+2)/2 entries, 105 for N = 13): 3 epochs x (g, h) + work arrays,
# 8.7 KB at degree 13 (5.8 / 4.4 / 2.6 KB at 10 / 8 / 5).  A call leaves nothing
# behind.  The Legendre recursion runs in Python floats over float32 array.array
# buffers (no allocation: a ulab element write allocates ~200 B, a slice view ~84 B),
# the synthesis in ulab over whole K-vectors: a field_eci call allocates 4.5 KB at
# degree 10 on the 32-bit device build (29.7 KB with the recursion in ulab slices)
# and costs ~0.42 M Cortex-M4F instructions (adcs bench --only cycles).  The device's
# 30-bit Python floats in the recursion move the field by <= 0.03 nT (device against
# the earlier all-ulab recursion, 20 LEO points); twin and device agree to 0.25 nT.
#
# Measured (ground/benchmarks/bench_env.py, strict twin, float32):
# * vs the official IGRF-14 check values (rows 1-12): <= 0.018 nT per component;
# * vs ppigrf 2.1.0 at the same degree, 80 random LEO points 2020-2030:
#   max 0.05 nT, rms 0.008 nT at every degree (13, 10, 8, 5) = the float32 cost;
# * truncation vs the full degree-13 field in LEO: max 24 nT (degree 10),
#   111 nT (8), 791 nT (5).
import array
import math

from ulab import numpy as np

from adcs import frames

A_KM = 6371.2                 # IGRF reference radius (km)
EXTRAP_YEARS = 5              # IGRF's own SV span past its last main-field epoch (2030.0 = 2025.0 + 5)
EXTRAP_MAX_YEARS = 50         # outside the table by more: the coefficients at this distance are held
# IGRF-14 degree 1 (igrf14.txt's first rows, nT): the fallback when the file is unusable
FALLBACK_DIPOLE = ("EPOCHS 2020.0 2025.0 2030.0\n1 0 -29403.41 0 -29350.00 0 -29287.00 0\n"
                   "1 1 -1451.37 4653.35 -1410.30 4545.50 -1360.30 4438.00")
_NS_PER_YEAR = 365.25 * 86400.0e9
RECOMPUTE_NS = 3600 * 1000000000   # coefficients re-interpolated when t moves by more (<= 0.002 nT)


def _f32(k):
    # k float32 zeros in an array.array (element access allocation-free)
    return array.array("f", [0.0] * k)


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
        self.load_error = None
        try:
            with open(path) as f:
                degree = self._load(f, degree)
        except Exception as e:  # noqa: BLE001 - any malformed file: the built-in dipole, and why
            self.load_error = "IGRF file %s unusable (%s: %s); built-in degree-1 dipole used" % (
                path, type(e).__name__, e)
            degree = self._load(FALLBACK_DIPOLE.split("\n"), 1)
        self.degree = degree
        k = (degree + 1) * (degree + 2) // 2
        self.n_terms = k
        # recursion factors and per-term constants (flat index k(n, m) = n(n+1)/2 + m).  The
        # Legendre recursion runs in Python floats over float32 array.array buffers (an element
        # of an array.array is read and written without touching the heap, where a ulab element
        # write allocates ~200 B and a slice view ~84 B); P and dP are ulab views of the same
        # memory (np.frombuffer), for the vectorised synthesis.
        self._A = _f32(k)
        self._B = _f32(k)
        self._n1 = np.zeros(k)       # n + 1
        self._n2 = np.zeros(k)       # n + 2
        self._m = np.zeros(k)        # m
        self._D = [0.0, 1.0]
        A = self._A
        B = self._B
        for n in range(0, degree + 1):
            r = n * (n + 1) // 2
            for m in range(0, n + 1):
                self._n1[r + m] = n + 1
                self._n2[r + m] = n + 2
                self._m[r + m] = m
                if m < n:
                    s = math.sqrt(n * n - m * m)
                    A[r + m] = (2 * n - 1) / s
                    B[r + m] = math.sqrt((n - 1) * (n - 1) - m * m) / s if m < n - 1 else 0.0
            if n >= 2:
                self._D.append(math.sqrt((2.0 * n - 1.0) / (2.0 * n)))
        # work arrays
        self.g = np.zeros(k)
        self.h = np.zeros(k)
        self._Pa = _f32(k)
        self._dPa = _f32(k)
        self.P = np.frombuffer(memoryview(self._Pa), dtype=np.float)
        self.dP = np.frombuffer(memoryview(self._dPa), dtype=np.float)
        self._cm = np.zeros(k)
        self._sm = np.zeros(k)
        self._w = np.zeros(k)
        self._sph = np.zeros(3)
        self._r = np.zeros(3)
        self._b = np.zeros(3)
        self.frames = frames.Frames()
        self._t = None
        self.extrapolated = False
        self.years_outside = 0.0

    # -- coefficient file ---------------------------------------------------
    def _load(self, f, degree):
        # Read the coefficient file (lines of f); returns the degree used (the file's nmax if lower
        # than asked, with a reason in load_error).  Raises on any malformation (the
        # caller falls back): every row checked (n, m in range, once each, finite values,
        # one g and h per epoch), epochs whole, increasing years.
        epochs = None
        nmax = None
        rows = 0
        k = (degree + 1) * (degree + 2) // 2
        seen = None
        for line in f:
            line = line.strip()
            if not line or line[0] == "#":
                continue
            parts = line.split()
            if parts[0] == "IGRF":
                if epochs is not None:
                    raise ValueError("header after EPOCHS")
                nmax = int(parts[2])
                if nmax < 1:
                    raise ValueError("header degree")
                if degree > nmax:
                    self.load_error = "IGRF degree %d > %d in the file; degree %d used" % (degree, nmax, nmax)
                    degree = nmax
                    k = (degree + 1) * (degree + 2) // 2
                continue
            if parts[0] == "EPOCHS":
                if epochs is not None:
                    raise ValueError("2nd EPOCHS")
                epochs = [float(p) for p in parts[1:]]
                ne = len(epochs)
                if ne < 2:
                    raise ValueError("< 2 epochs")
                for e in range(ne):
                    y = epochs[e]
                    if not (1900.0 <= y <= 2200.0) or abs(y - int(y)) > 1e-6:
                        raise ValueError("epoch %r" % y)
                    if e and y <= epochs[e - 1]:
                        raise ValueError("epochs order")
                self._gE = np.zeros((ne, k))
                self._hE = np.zeros((ne, k))
                seen = bytearray(k)
                continue
            if epochs is None:
                raise ValueError("row before EPOCHS")
            n = int(parts[0])
            m = int(parts[1])
            if n > degree:
                break
            if n < 1 or m < 0 or m > n:
                raise ValueError("row %d %d" % (n, m))
            if len(parts) != 2 + 2 * ne:
                raise ValueError("row %d %d: %d values" % (n, m, len(parts) - 2))
            j = n * (n + 1) // 2 + m
            if seen[j]:
                raise ValueError("row %d %d twice" % (n, m))
            seen[j] = 1
            for e in range(ne):
                g = float(parts[2 + 2 * e])
                h = float(parts[3 + 2 * e])
                if not (-1.0e5 < g < 1.0e5) or not (-1.0e5 < h < 1.0e5):   # also NaN
                    raise ValueError("row %d %d: value" % (n, m))
                self._gE[e, j] = g
                self._hE[e, j] = h
            rows += 1
        want = degree * (degree + 3) // 2
        if epochs is None or rows != want:
            raise ValueError("%d rows, degree %d needs %d" % (rows, degree, want))
        self.epochs = epochs
        self._ep_ns = [frames.year_start_ns(int(e)) for e in epochs]
        return degree

    def set_time(self, t_ns):
        # Interpolate g, h to t_ns (linear between epochs; IGRF definition).
        if not isinstance(t_ns, int):
            raise TypeError("t_ns must be an int (UTC ns since J2000)")
        if self._t is not None and abs(t_ns - self._t) < RECOMPUTE_NS:
            return
        ep = self._ep_ns
        last = len(ep) - 1
        i = 0
        while i < last - 1 and t_ns >= ep[i + 1]:
            i += 1
        # outside the table: linear SV extrapolation of the end interval (i = 0 before
        # the first epoch: w < 0; i = last - 1 after the last: w > 1), held beyond
        # EXTRAP_MAX_YEARS; inside, exactly the interpolation as before
        t = t_ns
        if t_ns < ep[0]:
            self.years_outside = (t_ns - ep[0]) / _NS_PER_YEAR
            if self.years_outside < -EXTRAP_MAX_YEARS:
                t = ep[0] - int(EXTRAP_MAX_YEARS * _NS_PER_YEAR)
        elif t_ns > ep[last]:
            self.years_outside = (t_ns - ep[last]) / _NS_PER_YEAR
            if self.years_outside > EXTRAP_MAX_YEARS:
                t = ep[last] + int(EXTRAP_MAX_YEARS * _NS_PER_YEAR)
        else:
            self.years_outside = 0.0
        self.extrapolated = t_ns < ep[0] or t_ns > ep[last]
        w = (t - ep[i]) / (ep[i + 1] - ep[i])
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
        # Fill P, dP (Schmidt semi-normalised, d/dtheta) for cos/sin theta: the recursion of the
        # file's header, term by term in Python floats (allocation-free; ~0.2 M instructions
        # at degree 10 on a Cortex-M4F).
        P = self._Pa
        dP = self._dPa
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
            d2 = r1 - n + 1 - rn            # row n-2 relative to row n
            d1 = r1 - rn
            # m = 0..n-1 (B = 0 at m = n-1, so row n-2 may be read one past its end)
            for k in range(rn, rn + n):
                a = A[k]
                b = B[k]
                p1 = P[k + d1]
                P[k] = p1 * a * ct - P[k + d2] * b
                dP[k] = (dP[k + d1] * ct - p1 * st) * a - dP[k + d2] * b
            # m = n
            d = self._D[n]
            p = P[r1 + n - 1]
            P[rn + n] = d * st * p
            dP[rn + n] = d * (st * dP[r1 + n - 1] + ct * p)

    def _synth(self, r_km, ct, st, phi, out):
        # out = [B_r, B_theta, B_phi] in nT at geocentric (r, theta, phi):
        #   X = (g cos m phi + h sin m phi) w,  Y = (g sin m phi - h cos m phi) w,  w = (a/r)^(n+2)
        #   B_r = X . ((n+1) P),  B_theta = -X . dP,  B_phi = (Y P) . m / sin theta
        if st < 1e-7:
            st = 1e-7          # at the pole: P_n^m ~ st^m keeps P/st exact
        self._legendre(ct, st)
        cm = self._cm
        sm = self._sm
        w = self._w
        t = self._m * phi
        np.cos(t, out=cm)
        np.sin(t, out=sm)
        t = self._n2 * math.log(A_KM / r_km)
        np.exp(t, out=w)                             # (a/r)^(n+2)
        t = None
        X = self.g * cm
        u = self.h * sm
        X += u
        X *= w
        bt = -np.dot(X, self.dP)
        X *= self.P
        br = np.dot(X, self._n1)
        Y = self.g * sm
        u = self.h * cm
        Y -= u
        u = None
        Y *= w
        Y *= self.P
        bp = np.dot(Y, self._m) / st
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
