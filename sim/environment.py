"""Environment models of the truth simulator (thesis §3.1.3, §3.2).

* Time: the scenario epoch is a UTC calendar instant; simulated time advances in
  SI seconds from it. TT = UTC + (TAI-UTC at the epoch) + 32.184 s; UT1 = UTC
  (static EOP: UT1-UTC = 0, no polar motion). TDB is taken equal to TT (< 2 ms).
* Frames: ECI = GCRF. ECEF = ITRS by ERFA, IAU 2006/2000A CIO-based:
  R_gcrf->itrf = R3(ERA(UT1)) * C2I(TT) with polar motion zero (static EOP).
  The slowly varying C2I (precession-nutation, < 1e-9 rad change per minute) is
  evaluated once per knot chunk; the Earth rotation angle at every knot.
* Sun: Earth->Sun from ERFA epv00 (VSOP87-based, agrees with JPL DE to ~0.01"
  over 1900-2100), in BCRS/ICRS axes (= GCRF axes), with the aberration of the
  satellite's barycentric velocity applied (the direction a sun sensor sees).
* Geomagnetic field: IGRF-14 (degree 13) from brahe 1.8 (`igrf_ecef`), checked
  against the official BGS test values (tests/sim/test_environment.py).
* Density: Harris-Priester (brahe `density_harris_priester`), evaluated with
  GCRF vectors (brahe wants true-of-date; the 0.35 deg precession offset only
  shifts the diurnal bulge by that angle).
"""
import datetime as _dt
import math

import brahe as bh
import erfa
import numpy as np

_EOP_SET = False

J2000_UTC = _dt.datetime(2000, 1, 1, 12, 0, 0)
C_LIGHT = 299792458.0
AU_M = 1.495978707e11
DAY = 86400.0


def ensure_offline_eop():
    """brahe needs an EOP provider; use a static zero provider so nothing is
    ever downloaded and every run is reproducible."""
    global _EOP_SET
    if not _EOP_SET:
        bh.set_global_eop_provider(bh.StaticEOPProvider.from_zero())
        _EOP_SET = True


def parse_utc(s):
    """'2025-06-01T00:00:00[.fff][Z]' -> naive datetime (UTC)."""
    s = s.strip().rstrip("Z")
    try:
        return _dt.datetime.fromisoformat(s)
    except ValueError as exc:
        raise ValueError("epoch.utc: %r is not an ISO-8601 UTC time such as 2025-06-01T00:00:00" % s) from exc


def utc_to_t_ns(d):
    """UTC datetime -> int ns since J2000 (civil UTC seconds; leap seconds not counted)."""
    delta = d - J2000_UTC
    return (delta.days * 86400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


class TimeBase:
    """Converts simulated seconds since the scenario epoch to ERFA/brahe times."""

    def __init__(self, epoch_utc):
        self.epoch_utc = epoch_utc
        self.epoch_t_ns = utc_to_t_ns(epoch_utc)
        d = epoch_utc
        frac = (d.hour * 3600 + d.minute * 60 + d.second + d.microsecond * 1e-6) / DAY
        self.utc1, self.utc2 = erfa.dtf2d("UTC", d.year, d.month, d.day, d.hour, d.minute,
                                          d.second + d.microsecond * 1e-6)
        tai1, tai2 = erfa.utctai(self.utc1, self.utc2)
        self.tt1, self.tt2 = erfa.taitt(tai1, tai2)
        self.dat = float(erfa.dat(d.year, d.month, d.day, frac))
        ensure_offline_eop()
        self.epoch_bh = bh.Epoch.from_datetime(d.year, d.month, d.day, d.hour, d.minute,
                                               float(d.second), d.microsecond * 1000.0, bh.TimeSystem.UTC)

    def tt(self, t):
        """TT two-part JD for seconds since epoch t (array ok)."""
        return self.tt1, self.tt2 + np.asarray(t, dtype=float) / DAY

    def ut1(self, t):
        return self.utc1, self.utc2 + np.asarray(t, dtype=float) / DAY

    def epoch(self, t):
        return self.epoch_bh + float(t)


def rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    n = np.size(theta)
    m = np.zeros((n, 3, 3))
    m[:, 0, 0] = c
    m[:, 0, 1] = s
    m[:, 1, 0] = -s
    m[:, 1, 1] = c
    m[:, 2, 2] = 1.0
    return m


def gcrf_to_itrf(tb, ts, c2i=None):
    """Rotation matrices (n,3,3) GCRF->ITRF at seconds-since-epoch ts (ERFA, see module doc)."""
    ts = np.atleast_1d(np.asarray(ts, dtype=float))
    if c2i is None:
        tmid = 0.5 * (ts[0] + ts[-1])
        c2i = erfa.c2i06a(*tb.tt(tmid))
    u1, u2 = tb.ut1(ts)
    era = erfa.era00(u1, u2)
    return np.einsum("nij,jk->nik", rz(era), c2i)


def _lagrange_matrix(nodes, ts):
    """W (len(ts), len(nodes)) with W @ f(nodes) = Lagrange interpolant at ts."""
    W = np.ones((len(ts), len(nodes)))
    for j in range(len(nodes)):
        for m in range(len(nodes)):
            if m != j:
                W[:, j] *= (ts - nodes[m]) / (nodes[j] - nodes[m])
    return W


def sun_eci_m(tb, ts, v_sat_eci=None, coarse=False):
    """Earth->Sun vectors (n,3) in m, GCRF axes, at seconds-since-epoch ts.

    With v_sat_eci (n,3 m/s) the stellar aberration of the observer's barycentric
    velocity is applied to the direction (length unchanged)."""
    ts = np.atleast_1d(np.asarray(ts, dtype=float))
    if coarse and len(ts) > 4 and ts[-1] - ts[0] <= 3600.0:
        # the Earth's heliocentric/barycentric motion is smooth on a scale of days:
        # evaluate epv00 at 4 Chebyshev-spaced nodes and interpolate (< 1 mm, tested)
        x = np.cos(np.pi * (np.arange(4) + 0.5) / 4.0)[::-1]
        nodes = ts[0] + (ts[-1] - ts[0]) * 0.5 * (x + 1.0)
        t1, t2 = tb.tt(nodes)
        pvh, pvb = erfa.epv00(t1, t2)
        W = _lagrange_matrix(nodes, ts)
        ph = W @ np.asarray(pvh['p'])
        vb = W @ np.asarray(pvb['v'])
    else:
        t1, t2 = tb.tt(ts)
        pvh, pvb = erfa.epv00(t1, t2)
        ph = np.asarray(pvh['p'])
        vb = np.asarray(pvb['v'])
    s = -ph * AU_M
    if v_sat_eci is not None:
        vobs = vb * (AU_M / DAY) + v_sat_eci
        n = np.linalg.norm(s, axis=1, keepdims=True)
        u = s / n
        beta = vobs / C_LIGHT
        ub = np.sum(u * beta, axis=1, keepdims=True)
        u2 = u + beta - u * ub      # first-order aberration
        s = u2 / np.linalg.norm(u2, axis=1, keepdims=True) * n
    return s


def sun_eci_m_geometric(tb, ts):
    return sun_eci_m(tb, ts, None)


def igrf_ecef_uT(tb, ts, r_ecef_m):
    """IGRF-14 field (n,3) in microtesla, ECEF axes, at ECEF positions (n,3) m."""
    ts = np.atleast_1d(ts)
    out = np.empty((len(ts), 3))
    for i in range(len(ts)):
        geod = bh.position_ecef_to_geodetic(r_ecef_m[i], bh.AngleFormat.RADIANS)
        out[i] = bh.igrf_ecef(tb.epoch(ts[i]), geod, bh.AngleFormat.RADIANS)
    return out * 1e-3


def density_hp(r_eci_m, r_sun_m):
    out = np.empty(len(r_eci_m))
    for i in range(len(r_eci_m)):
        out[i] = bh.density_harris_priester(r_eci_m[i], r_sun_m[i])
    return out


def decimal_year(tb, t):
    d = tb.epoch_utc + _dt.timedelta(seconds=float(t))
    y0 = _dt.datetime(d.year, 1, 1)
    y1 = _dt.datetime(d.year + 1, 1, 1)
    return d.year + (d - y0).total_seconds() / (y1 - y0).total_seconds()


def angle_between_deg(a, b):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    c = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


__all__ = ["TimeBase", "gcrf_to_itrf", "sun_eci_m", "igrf_ecef_uT", "density_hp", "parse_utc",
           "utc_to_t_ns", "ensure_offline_eop", "J2000_UTC", "math"]
