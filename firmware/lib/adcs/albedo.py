# On-board Earth-albedo term for the diode model (CircuitPython + ulab).
#
#     from adcs.albedo import Albedo
#     alb = Albedo(reflectivity=0.356, enabled=True)       # rings x azimuths = 4 x 8 view directions
#     alb.diode_albedo(normals, nadir, sun, r_km, out)     # out[0:n] = albedo irradiance / AM0 per diode
#     alb = Albedo(zonal=True)                             # latitude-band reflectivity (TOMS zonal means)
#     alb.diode_albedo(normals, nadir, sun, r_km, out, pole)   # pole = Earth's spin axis in the same frame
#
# ``normals`` (n x 3 unit diode normals), ``nadir`` (unit satellite->Earth-centre
# vector) and ``sun`` (unit Sun direction) must be in ONE common frame (body
# frame is natural: nadir_B = Q(q)^T (-r_N/|r_N|), sun_B = Q(q)^T s_N); r_km is
# the geocentric radius.  This is the physically consistent form of the thesis's
# albedo term E_a,j (thesis section 2.2, Eq. 2.x; Bhanderi 2005), fixing the
# reference code's frame defects (thesis-reference-code.md section 7.1).
#
# Model: the Earth is a Lambertian sphere (radius 6371 km) of uniform reflectivity
# rho (default 0.356, the area mean of the TOMS 2005 mean grid), or, with
# ``zonal=True`` and the pole direction given, of reflectivity interpolated in
# sin(latitude) from 18 zonal means of that grid (halves the error against the
# full TOMS map; the ECI pole stands in for the ECEF pole, 0.15 deg apart).  A
# Lambertian surface lit at incidence cos(i) has radiance rho E_sun cos(i) / pi in
# every direction, so a diode of normal n receives
#     E_a / E_AM0 = (rho / pi) * Integral over the Earth disk of max(0, s.p) max(0, n.g) dOmega
# (g = view direction, p = outward normal where g meets the sphere, s = Sun).
# The integral is a fixed product quadrature over the Earth disk seen from the
# satellite: rings uniform in cos(nadir angle) (equal solid angle), staggered
# azimuths.  The view directions and their surface normals depend only on r,
# so they are rebuilt only when r changes by more than ``rebuild_km`` (default 5 km: the
# disk's solid angle changes by 0.06 % per km at 420 km; adcs.environment low-passes the fix's
# noisy radius before it gets here).
# A call is ~10 ulab operations plus a (n x 3)(3 x K) product (K = 32 default;
# 4 x 8 is within 0.002 AM0 of a fine integration, far below the model error).
# Error against the truth simulator's TOMS cell model and against a fine
# integration of the same sphere: tests/firmware/test_onboard_albedo.py and
# ground/benchmarks/bench_env.py.
import math

from ulab import numpy as np

R_EARTH_ALBEDO_KM = 6371.0
TOMS_MEAN_REFLECTIVITY = 0.356     # area mean of data/albedo/toms_reflectivity_2005_mean.npy
# Zonal (10-degree band, area-weighted) means of the same TOMS 2005 grid, south to north,
# band centres -85, -75, ..., 85 deg (checked against the grid in test_onboard_albedo.py).
TOMS_ZONAL_REFLECTIVITY = (1.002, 0.937, 0.680, 0.487, 0.408, 0.309, 0.233, 0.215, 0.226,
                           0.256, 0.201, 0.228, 0.310, 0.406, 0.498, 0.585, 0.753, 0.935)


class Albedo:
    def __init__(self, reflectivity=TOMS_MEAN_REFLECTIVITY, n_rings=4, n_az=8, enabled=True,
                 rebuild_km=5.0, n_max=6, zonal=False):
        if not (0.0 <= reflectivity <= 1.5):
            raise ValueError("albedo reflectivity must be in 0..1.5, got %r" % (reflectivity,))
        if not (isinstance(n_rings, int) and isinstance(n_az, int) and n_rings >= 1 and n_az >= 3):
            raise ValueError("albedo quadrature needs int n_rings >= 1 and n_az >= 3")
        self.reflectivity = reflectivity
        self.enabled = enabled
        self.rebuild_km = rebuild_km
        self.n_rings = n_rings
        self.n_az = n_az
        k = n_rings * n_az
        self.k = k
        self._G = np.zeros((3, k))       # view directions, local frame (z = zenith)
        self._PT = np.zeros((k, 3))      # surface normals at the hit points, local frame
        # (n_max, K) diode-to-view cosines, filled row by row: a (6, 32) float32 transient is
        # 768 B in one block, which a fragmented heap can lack with 15 KB free (device replays
        # in 104-111 KiB heaps failed on exactly that); a row is 128 B.
        self._cd = np.zeros((n_max, k))
        self._w = 0.0                    # solid angle per point (equal weights)
        self._r = -1.0e9
        self.n_max = n_max
        self.zonal = zonal
        nb = len(TOMS_ZONAL_REFLECTIVITY)
        self._zx = np.array([math.sin(math.radians(-85.0 + 10.0 * i)) for i in range(nb)])
        self._zf = np.array(TOMS_ZONAL_REFLECTIVITY)

    def _build(self, r_km):
        # View-direction quadrature for radius r (only when r moved by > rebuild_km).
        R = R_EARTH_ALBEDO_KM
        ce_max = math.sqrt(1.0 - (R / r_km) ** 2)     # cos of the Earth's angular radius
        nr = self.n_rings
        na = self.n_az
        j = 0
        for i in range(nr):
            ce = 1.0 - (i + 0.5) / nr * (1.0 - ce_max)   # ring: midpoint in cos(eta)
            se = math.sqrt(max(0.0, 1.0 - ce * ce))
            d = r_km * ce - math.sqrt(max(0.0, R * R - r_km * r_km * se * se))   # range to the sphere
            for a in range(na):
                al = (a + 0.5 * (i % 2)) * 2.0 * math.pi / na
                gx = se * math.cos(al)
                gy = se * math.sin(al)
                gz = -ce
                self._G[0, j] = gx
                self._G[1, j] = gy
                self._G[2, j] = gz
                # hit point (satellite at (0, 0, r)) / R = outward surface normal
                self._PT[j, 0] = d * gx / R
                self._PT[j, 1] = d * gy / R
                self._PT[j, 2] = (r_km + d * gz) / R
                j += 1
        self._w = 2.0 * math.pi * (1.0 - ce_max) / (nr * na)
        self._r = r_km

    def diode_albedo(self, normals, nadir, sun, r_km, out, pole=None):
        # out[0:n] = albedo irradiance on each diode in AM0 units (0 when disabled).
        # pole (unit spin axis, same frame) is required when zonal=True.
        n = normals.shape[0]
        if n > self.n_max:
            raise ValueError("albedo: %d normals > n_max %d" % (n, self.n_max))
        if not self.enabled or self.reflectivity == 0.0:
            for i in range(n):
                out[i] = 0.0
            return out
        if not (r_km > R_EARTH_ALBEDO_KM + 50.0) or r_km > 1.0e6:
            raise ValueError("albedo: r_km = %r is not an orbit radius in km" % (r_km,))
        if abs(r_km - self._r) > self.rebuild_km:
            self._build(r_km)
        # local frame: z = zenith = -nadir; x = unit(any vector perpendicular)
        zx = -nadir[0]
        zy = -nadir[1]
        zz = -nadir[2]
        nz = math.sqrt(zx * zx + zy * zy + zz * zz)
        if not (nz > 0.5):
            raise ValueError("albedo: nadir must be a unit vector")
        zx /= nz
        zy /= nz
        zz /= nz
        if abs(zx) < 0.7:          # x = unit(e_x - (e_x.z) z)
            xx = 1.0 - zx * zx
            xy = -zx * zy
            xz = -zx * zz
        else:                      # x = unit(e_y - (e_y.z) z)
            xx = -zy * zx
            xy = 1.0 - zy * zy
            xz = -zy * zz
        nx = math.sqrt(xx * xx + xy * xy + xz * xz)
        xx /= nx
        xy /= nx
        xz /= nx
        # E: columns = local axes (x, y = z x x, z), so v . E = v's local components.  Built
        # from one tuple (a ulab element write allocates ~200 B; this is one small array).
        E = np.array((xx, zy * xz - zz * xy, zx,
                      xy, zz * xx - zx * xz, zy,
                      xz, zx * xy - zy * xx, zz)).reshape((3, 3))
        cs = np.dot(self._PT, np.dot(sun, E))    # (K,) cos of solar incidence
        cs = np.clip(cs, 0.0, 1.0)
        if self.zonal:
            if pole is None:
                raise ValueError("albedo: zonal=True needs the pole direction")
            sl = np.dot(self._PT, np.dot(pole, E))   # (K,) sin(latitude) of the surface points
            cs *= np.interp(sl, self._zx, self._zf)
            sl = None
        rf = 1.0 if self.zonal else self.reflectivity
        nE = np.dot(normals, E)                  # (n, 3) diode normals, local frame
        cd = self._cd
        G = self._G
        for i in range(n):                       # cos between diode normal i and view direction k
            cd[i, :] = np.clip(np.dot(nE[i], G), 0.0, 1.0)
        e = np.dot(cd[0:n], cs)                  # (n,)
        e *= rf / math.pi * self._w
        out[0:n] = e
        return out
