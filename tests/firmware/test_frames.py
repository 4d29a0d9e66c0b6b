"""adcs.frames against ERFA (IAU 2006/2000A): time scales, ERA, GMST, ECI->ECEF."""
import math
import warnings

import erfa
import numpy
import pytest
from ulab import numpy as np

from adcs import frames as F

ARCSEC = math.pi / 648000.0
RNG = numpy.random.default_rng(20240601)


def _erfa_dates(t_ns):
    """UTC t_ns -> (utc pair, tt pair) as two-part Julian dates (UT1 = UTC, DUT1 = 0)."""
    u = (2451545.0, t_ns / F.NS_PER_DAY)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # 'dubious year' for future dates
        tt = erfa.taitt(*erfa.utctai(*u))
    return u, tt


def _angle_arcsec(a, b):
    """Rotation angle between two (nearly equal) matrices from the skew part of a b^T
    (robust for small angles, unlike acos of the trace with float32 entries)."""
    r = a @ b.T
    w = numpy.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    return math.degrees(math.asin(min(1.0, numpy.linalg.norm(w)))) * 3600.0


def _random_times(n, y0=2000, y1=2035):
    t0 = F.t_ns_from_utc(y0, 1, 1)
    t1 = F.t_ns_from_utc(y1, 12, 31)
    return [t0 + int(x) for x in RNG.uniform(0, t1 - t0, n)]


def test_calendar_and_epoch():
    assert F.t_ns_from_utc(2000, 1, 1, 12) == 0
    assert F.year_start_ns(2000) == -43200 * F.NS_PER_S
    for y, mo, d, h in [(2024, 2, 29, 6), (2031, 7, 4, 23), (1999, 12, 31, 0)]:
        jd1, jd2 = erfa.cal2jd(y, mo, d)
        expect = ((jd1 + jd2 - 2451545.0) * 86400.0 + h * 3600.0) * 1e9
        assert F.t_ns_from_utc(y, mo, d, h) == int(round(expect))


def test_tt_minus_utc_matches_erfa_leap_table():
    for y in (2000, 2006, 2009, 2013, 2016, 2017, 2026):
        t = F.t_ns_from_utc(y, 6, 1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dat = erfa.dat(y, 6, 1, 0.0)
        assert F.tt_minus_utc_ns(t) == int(round((dat + 32.184) * 1e9))


def test_era_and_gmst_vs_erfa():
    for t in _random_times(40):
        u, tt = _erfa_dates(t)
        d_era = (F.era_rad(t) - erfa.era00(*u) + math.pi) % (2 * math.pi) - math.pi
        d_gmst = (F.gmst_rad(t) - erfa.gmst06(u[0], u[1], tt[0], tt[1]) + math.pi) % (2 * math.pi) - math.pi
        assert abs(d_era) < 0.2 * ARCSEC           # 2**-24 turn quantisation = 0.08"
        assert abs(d_gmst) < 0.2 * ARCSEC


def test_cip_xy_vs_erfa_xy06():
    for t in _random_times(30):
        _, tt = _erfa_dates(t)
        x, y = erfa.xy06(*tt)
        xx, yy = F.cip_xy(t)
        assert abs(xx - x) < 0.4 * ARCSEC and abs(yy - y) < 0.4 * ARCSEC


def test_eci_to_ecef_vs_c2t06a_and_what_the_simplifications_cost():
    worst = {F.MODE_FULL: 0.0, F.MODE_ERA: 0.0, F.MODE_GMST: 0.0}
    m = np.zeros((3, 3))
    for t in _random_times(40, 2024, 2026):
        u, tt = _erfa_dates(t)
        ref = erfa.c2t06a(tt[0], tt[1], u[0], u[1], 0.0, 0.0)
        for mode in worst:
            F.eci_to_ecef_matrix(t, m, mode)
            worst[mode] = max(worst[mode], _angle_arcsec(numpy.array(m.tolist()), ref))
    # default (ERA + CIP X/Y): sub-arcsecond; float32 matrix entries cost ~0.02"
    assert worst[F.MODE_FULL] < 0.5
    # precession ignored: ~0.14 deg (ERA) and ~0.36 deg (GMST) around 2025, as the docstring states
    assert 400.0 < worst[F.MODE_ERA] < 700.0
    assert 1100.0 < worst[F.MODE_GMST] < 1500.0


def test_full_mode_over_2000_2035():
    m = np.zeros((3, 3))
    for t in _random_times(30):
        u, tt = _erfa_dates(t)
        F.eci_to_ecef_matrix(t, m)
        assert _angle_arcsec(numpy.array(m.tolist()), erfa.c2t06a(tt[0], tt[1], u[0], u[1], 0.0, 0.0)) < 0.5


def test_dut1_is_applied():
    t = F.t_ns_from_utc(2026, 1, 1)
    old = F.DUT1_NS
    try:
        F.DUT1_NS = 500000000                     # +0.5 s
        d = F.era_rad(t)
    finally:
        F.DUT1_NS = old
    expect = 0.5 * 1.00273781191135448 * 2 * math.pi / 86400.0
    assert abs((d - F.era_rad(t)) - expect) < 0.2 * ARCSEC


def test_roundtrip_and_orthonormal():
    fr = F.Frames()
    t = F.t_ns_from_utc(2027, 3, 14, 15, 9, 26)
    r = np.array([6778.0, -1234.5, 321.0])
    e = np.zeros(3)
    back = np.zeros(3)
    fr.ecef_to_eci(fr.eci_to_ecef(r, t, e), t, back)
    assert numpy.max(numpy.abs(numpy.array(back.tolist()) - numpy.array(r.tolist()))) < 5e-3   # km
    mm = numpy.array(fr.matrix(t).tolist())
    assert numpy.max(numpy.abs(mm @ mm.T - numpy.eye(3))) < 1e-6
    # the z row is close to the pole: |X|, |Y| < 0.002 rad through 2035
    assert abs(mm[2, 2] - 1.0) < 1e-5


def test_bad_time_raises():
    with pytest.raises(TypeError, match="t_ns must be an int"):
        F.era_rad(1.5e18)
    with pytest.raises(TypeError, match="t_ns must be an int"):
        F.split_days(3.0)
