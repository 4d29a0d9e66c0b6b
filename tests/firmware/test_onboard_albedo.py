"""adcs.albedo (on board) against an independent fine surface integration of the same sphere,
and against the truth simulator's TOMS cell model (sim.albedo) when it is available."""
import math
from pathlib import Path

import numpy
import pytest
from ulab import numpy as np

from adcs import albedo as A
from boards.twin import heap

RNG = numpy.random.default_rng(77)     # tests that need a fixed draw reseed it (_reseed)


def _reseed(seed=77):
    # the same geometries whatever ran before in this process (pytest-xdist spreads the tests)
    global RNG
    RNG = numpy.random.default_rng(seed)
AZ = numpy.array([0, math.pi, math.pi / 2, -math.pi / 2, 0, math.pi])
EL = numpy.array([-1, 1, 0, 0, 1, -1]) * math.pi / 4
NB = numpy.stack([numpy.cos(EL) * numpy.cos(AZ), numpy.cos(EL) * numpy.sin(AZ), numpy.sin(EL)], 1)
REPO = Path(__file__).resolve().parents[2]


def _rot():
    q = RNG.normal(size=4)
    w, x, y, z = q / numpy.linalg.norm(q)
    return numpy.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _fine(normals, sat_km, sun, rho=A.TOMS_MEAN_REFLECTIVITY, nlat=240, nlon=480, zonal=False):
    """Surface-cell integral: sum rho/pi cos_in cos_out dA / d^2 max(0, n.g) (float64)."""
    R = A.R_EARTH_ALBEDO_KM
    lat = (numpy.arange(nlat) + 0.5) / nlat * math.pi - math.pi / 2
    lon = (numpy.arange(nlon) + 0.5) / nlon * 2 * math.pi
    L, O = numpy.meshgrid(lat, lon, indexing="ij")
    p = numpy.stack([numpy.cos(L) * numpy.cos(O), numpy.cos(L) * numpy.sin(O), numpy.sin(L)], -1).reshape(-1, 3)
    dA = (R * R * numpy.cos(L) * (math.pi / nlat) * (2 * math.pi / nlon)).ravel()
    if zonal:
        xp = numpy.sin(numpy.radians(-85.0 + 10.0 * numpy.arange(18)))
        rho = numpy.interp(p[:, 2], xp, numpy.array(A.TOMS_ZONAL_REFLECTIVITY))
    d = R * p - sat_km
    dist = numpy.linalg.norm(d, axis=1)
    g = d / dist[:, None]
    co = -(p * g).sum(1)
    ci = p @ sun
    ok = (co > 0) & (ci > 0)
    P = (rho[ok] if zonal else rho) / math.pi * ci[ok] * co[ok] * dA[ok] / dist[ok] ** 2
    return numpy.array([numpy.sum(P * numpy.clip(g[ok] @ n, 0, None)) for n in normals])


def _geometry():
    r = A.R_EARTH_ALBEDO_KM + RNG.uniform(350, 650)
    u = RNG.normal(size=3)
    u /= numpy.linalg.norm(u)
    s = RNG.normal(size=3)
    s /= numpy.linalg.norm(s)
    if s @ u < -0.3:
        s = -s                       # mostly day side, where albedo matters
    return r, u, s, (_rot() @ NB.T).T


def _call(alb, nrm, u, s, r, pole=None):
    out = np.zeros(6)
    alb.diode_albedo(np.array(nrm.tolist()), np.array((-u).tolist()), np.array(s.tolist()), float(r), out,
                     None if pole is None else np.array(list(pole)))
    return numpy.array(out.tolist())


@pytest.mark.parametrize("zonal", [False, True])
def test_quadrature_vs_fine_integration(zonal):
    alb = A.Albedo(zonal=zonal)
    worst = 0.0
    for _ in range(20):
        r, u, s, nrm = _geometry()
        got = _call(alb, nrm, u, s, r, (0.0, 0.0, 1.0))
        ref = _fine(nrm, u * r, s, zonal=zonal)
        worst = max(worst, float(numpy.max(numpy.abs(got - ref))))
    assert worst < 0.004, worst          # AM0 units; values reach ~0.3


def test_nadir_plate_sun_at_zenith_and_night():
    r = A.R_EARTH_ALBEDO_KM + 400.0
    alb = A.Albedo(reflectivity=1.0)
    n = numpy.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    u = numpy.array([0.0, 0.0, 1.0])
    day = _call(alb, n, u, u, r)[:3]
    ref = _fine(n, u * r, u, rho=1.0)
    assert abs(day[0] - ref[0]) < 0.004 and day[1] == 0.0 and 0.0 < day[2] < day[0]
    # a nadir plate sees at most the Earth's view factor (R/r)^2
    assert day[0] < (A.R_EARTH_ALBEDO_KM / r) ** 2
    night = _call(alb, n, u, -u, r)[:3]      # Sun behind the Earth
    assert numpy.all(night == 0.0)


def test_switches_and_linearity():
    r, u, s, nrm = _geometry()
    a1 = _call(A.Albedo(reflectivity=0.2), nrm, u, s, r)
    a2 = _call(A.Albedo(reflectivity=0.4), nrm, u, s, r)
    assert numpy.allclose(2 * a1, a2, rtol=1e-5, atol=1e-7)
    assert numpy.all(_call(A.Albedo(enabled=False), nrm, u, s, r) == 0.0)
    with pytest.raises(ValueError, match="reflectivity"):
        A.Albedo(reflectivity=-0.1)
    with pytest.raises(ValueError, match="orbit radius in km"):
        _call(A.Albedo(), nrm, u, s, 6.8e6)
    with pytest.raises(ValueError, match="needs the pole"):
        _call(A.Albedo(zonal=True), nrm, u, s, r)


def test_zonal_table_matches_the_toms_grid():
    from sim import albedo as sa

    g = sa.load_grid(sa.packaged_grid_path())          # (180, 288), rows from the south pole
    lat = numpy.radians(numpy.arange(180) + 0.5 - 90.0)
    w = numpy.cos(lat).reshape(18, 10, 1)
    band = (g.reshape(18, 10, 288) * w).sum(axis=(1, 2)) / (w.sum(axis=(1, 2)) * 288)
    assert numpy.max(numpy.abs(band - numpy.array(A.TOMS_ZONAL_REFLECTIVITY))) < 6e-4
    assert abs(float((g * numpy.cos(lat)[:, None]).sum() / (numpy.cos(lat).sum() * 288)) - A.TOMS_MEAN_REFLECTIVITY) < 1e-3


def test_against_simulator_toms_model():
    sa = pytest.importorskip("sim.albedo")
    try:
        m = sa.AlbedoModel.load(quiet=True)
    except Exception as exc:  # pragma: no cover
        pytest.skip("sim.albedo model unavailable: %s" % exc)
    if m.is_fallback:
        pytest.skip("sim.albedo has no TOMS grid here (fallback only)")
    uni = A.Albedo()
    zon = A.Albedo(zonal=True)
    _reseed()
    eu = []
    ez = []
    for _ in range(200):
        r, u, s, nrm = _geometry()
        ref = m.diode_irradiance(u * r * 1e3, s * 1.496e11, nrm)      # ECEF; pole = +z
        eu.append(_call(uni, nrm, u, s, r) - ref)
        ez.append(_call(zon, nrm, u, s, r, (0.0, 0.0, 1.0)) - ref)
    eu = numpy.abs(numpy.array(eu))
    ez = numpy.abs(numpy.array(ez))
    # a uniform sphere cannot know clouds and ice: mean error 0.019-0.024 AM0 over 200 geometries
    # (seeds 1, 2, 3, 77); the zonal table 0.0063-0.0067.  (40 geometries against 0.02 was a coin
    # toss: 0.020-0.027 by seed.)
    assert eu.mean() < 0.03
    assert ez.mean() < 0.01 and ez.mean() < eu.mean()     # the zonal table helps


def test_call_memory_is_small():
    alb = A.Albedo()
    r, u, s, nrm = _geometry()
    _call(alb, nrm, u, s, r)
    N = np.array(nrm.tolist())
    nad = np.array((-u).tolist())
    sv = np.array(s.tolist())
    out = np.zeros(6)
    with heap.measure() as m:
        alb.diode_albedo(N, nad, sv, float(r), out)
    assert m.live_bytes == 0
    assert m.peak_bytes < 6000
