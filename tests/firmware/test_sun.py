"""adcs.sun against ERFA epv00 (geometric Earth->Sun, agrees with DE421 to 0.01") and geometry."""
import math
import warnings

import erfa
import numpy
import pytest
from ulab import numpy as np

from adcs import frames as F
from adcs import sun

AU_KM = 149597870.7
RNG = numpy.random.default_rng(35)


def _erfa_sun(t_ns):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tt = erfa.taitt(*erfa.utctai(2451545.0, t_ns / F.NS_PER_DAY))
    pvh, _ = erfa.epv00(*tt)
    return -pvh[0] * AU_KM


def _angle_arcsec(a, b):
    return math.degrees(math.atan2(numpy.linalg.norm(numpy.cross(a, b)), numpy.dot(a, b))) * 3600.0


def test_direction_and_distance_vs_epv00_2000_2035():
    out = np.zeros(3)
    t0 = F.t_ns_from_utc(2000, 1, 1)
    t1 = F.t_ns_from_utc(2035, 12, 31)
    errs = []
    late = []
    for x in RNG.uniform(0, t1 - t0, 400):
        t = t0 + int(x)
        d = sun.sun_eci(t, out)
        ref = _erfa_sun(t)
        e = _angle_arcsec(numpy.array(out.tolist()), ref)
        errs.append(e)
        if t > F.t_ns_from_utc(2025, 1, 1):
            late.append(e)
        assert abs(d - numpy.linalg.norm(ref)) / numpy.linalg.norm(ref) < 1.2e-4
    # anchors.md 5.2: 11" mean / 35" max with the perihelion-drift fix (uncorrected: ~300" in 2025)
    assert numpy.mean(errs) < 15.0
    assert numpy.max(errs) < 40.0
    assert numpy.mean(late) < 20.0          # no secular drift left


def test_sun_from_sat_is_parallax_corrected():
    t = F.t_ns_from_utc(2026, 3, 20, 12)
    s = np.zeros(3)
    d = sun.sun_eci(t, s)
    r = np.array([0.0, 7000.0, 0.0])
    out = np.zeros(3)
    dist = sun.sun_from_sat(r, t, out)
    v = d * numpy.array(s.tolist()) - numpy.array([0.0, 7000.0, 0.0])
    assert abs(dist - numpy.linalg.norm(v)) < 100.0
    assert _angle_arcsec(numpy.array(out.tolist()), v) < 0.5
    assert _angle_arcsec(numpy.array(out.tolist()), numpy.array(s.tolist())) > 5.0   # 7000 km / 1 AU = 9.7"


def test_cylindrical_eclipse_geometry():
    s = np.array([1.0, 0.0, 0.0])
    assert sun.in_sunlight(np.array([7000.0, 0.0, 0.0]), s)            # sunward
    assert not sun.in_sunlight(np.array([-7000.0, 0.0, 0.0]), s)       # behind the Earth
    assert not sun.in_sunlight(np.array([-7000.0, 6000.0, 0.0]), s)    # inside the cylinder
    assert sun.in_sunlight(np.array([-7000.0, 0.0, 6400.0]), s)        # just outside it
    assert sun.in_sunlight(np.array([0.0, 6400.0, 0.0]), s)            # terminator plane


def test_eclipse_fraction_of_a_beta_zero_orbit():
    """Cylindrical umbra: fraction of a circular orbit in shadow = asin(R/r)/pi (beta = 0)."""
    r = 6778.0
    s = np.array([1.0, 0.0, 0.0])
    n = 3600
    dark = 0
    for k in range(n):
        a = 2 * math.pi * (k + 0.5) / n
        dark += not sun.in_sunlight(np.array([r * math.cos(a), r * math.sin(a), 0.0]), s)
    assert abs(dark / n - math.asin(sun.R_EARTH_KM / r) / math.pi) < 2.0 / n


def test_bad_time_raises():
    with pytest.raises(TypeError, match="t_ns must be an int"):
        sun.sun_eci(1.0e17, np.zeros(3))
