"""Environment truth against outside references: the official IGRF-14 test values
(BGS, ../shared/data/igrf), ERFA's independent plan94+moon98 ephemeris for the Sun,
brahe's own GCRF->ITRF rotation and conical shadow."""
import csv
import datetime as dt
import math
import os
from pathlib import Path

import brahe as bh
import erfa
import numpy as np
import pytest

from sim import _kernel as K
from sim import environment as env

REPO = Path(__file__).resolve().parents[2]


def _igrf_csv():
    cands = []
    if os.environ.get("ADCS_SHARED_DIR"):
        cands.append(Path(os.environ["ADCS_SHARED_DIR"]) / "data" / "igrf" / "igrf14_test_values.csv")
    cands.append(REPO.parent / "shared" / "data" / "igrf" / "igrf14_test_values.csv")
    for c in cands:
        if c.exists():
            return c
    pytest.skip("IGRF-14 test values not found (../shared/data/igrf); set ADCS_SHARED_DIR")


@pytest.mark.shared
@pytest.mark.filterwarnings("ignore::erfa.ErfaWarning")
def test_igrf14_official_values():
    """Rows 1-12 (final IGRF-14) to <= 0.015 nT per component, through our wrapper
    (geocentric -> ECEF -> brahe geodetic -> IGRF in ECEF -> local geocentric NED)."""
    rows = [r for r in csv.DictReader(open(_igrf_csv())) if r["status"] == "current"]
    assert len(rows) == 12
    worst = 0.0
    for r in rows:
        yr = float(r["date_decimal_year"])
        assert yr == int(yr)
        tb = env.TimeBase(dt.datetime(int(yr), 1, 1))
        th = math.radians(float(r["colatitude_deg"]))
        ph = math.radians(float(r["east_longitude_deg"]))
        rad = float(r["radius_km"]) * 1e3
        x = rad * np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
        b = env.igrf_ecef_uT(tb, [0.0], x[None, :])[0] * 1e3    # nT
        up = x / rad
        east = np.array([-math.sin(ph), math.cos(ph), 0.0])
        north = np.cross(up, east)
        got = np.array([b @ north, b @ east, -(b @ up)])
        want = np.array([float(r["X_north_nT"]), float(r["Y_east_nT"]), float(r["Z_down_nT"])])
        worst = max(worst, float(np.max(np.abs(got - want))))
    assert worst <= 0.015, worst


def test_sun_direction_against_independent_ephemeris():
    """epv00 (VSOP87-based) against ERFA's plan94 (Simon et al. 1994) Earth-Moon
    barycentre minus the moon98 lunar offset: an independent theory. Measured
    agreement 1-6.5 arcsec 2000-2035 (plan94's own error); the bar is 10 arcsec. brahe's low-precision
    series is ~0.08 deg off at 2025 (anchors.md §5.2) and must NOT agree this well."""
    for year in (2000, 2012, 2025, 2035):
        tb = env.TimeBase(dt.datetime(year, 3, 7, 5, 0, 0))
        ts = np.linspace(0.0, 365.25 * 86400.0, 25)
        s = env.sun_eci_m(tb, ts)
        t1, t2 = tb.tt(ts)
        emb = np.asarray(erfa.plan94(t1, t2, 3)["p"])
        moon = np.asarray(erfa.moon98(t1, t2)["p"])
        mu = 0.0123000371
        s_ref = -(emb - moon * mu / (1.0 + mu)) * env.AU_M
        sep = env.angle_between_deg(s, s_ref) * 3600.0
        assert sep.max() < 10.0, (year, sep.max())
        rel = np.abs(np.linalg.norm(s, axis=1) / np.linalg.norm(s_ref, axis=1) - 1.0)
        assert rel.max() < 1e-5      # plan94 distance error ~3e-6
    lp = np.array([bh.sun_position(tb.epoch(t)) for t in ts[:3]])
    assert env.angle_between_deg(s[:3], lp).min() * 3600.0 > 100.0


def test_sun_aberration_size():
    """Apparent minus geometric direction ~ v/c: 20.5 arcsec annual aberration +- 5 arcsec from a LEO velocity."""
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    ts = np.linspace(0, 86400, 7)
    v = np.tile([0.0, 7600.0, 0.0], (len(ts), 1))
    d = env.angle_between_deg(env.sun_eci_m(tb, ts), env.sun_eci_m(tb, ts, v)) * 3600.0
    assert np.all(d > 13.0) and np.all(d < 28.0)


def test_gcrf_to_itrf_matches_brahe():
    """Our ERFA IAU 2006/2000A rotation (chunk-held C2I) against brahe's, both with
    zero EOP: measured 2.6e-7..4.8e-7 rad (0.1 arcsec); bar 1e-6 rad."""
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    ts = np.array([0.0, 17.3, 3599.9, 86400.0 * 3 + 0.5])
    for t in ts:
        R = env.gcrf_to_itrf(tb, [t])[0]
        Rb = np.asarray(bh.rotation_eci_to_ecef(tb.epoch(t)))
        d = R @ Rb.T
        ang = math.acos(min(1.0, (np.trace(d) - 1.0) / 2.0))
        assert ang < 1e-6
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-14)
    # holding C2I over a 60 s chunk costs < 1e-9 rad
    R1 = env.gcrf_to_itrf(tb, [60.0])[0]
    R2 = env.gcrf_to_itrf(tb, [60.0], erfa.c2i06a(*tb.tt(30.0)))[0]
    assert np.max(np.abs(R1 - R2)) < 1e-9


def test_conical_shadow_against_brahe():
    """Our umbra/penumbra fraction against brahe's eclipse_conical, along a path
    that crosses the terminator (every penumbra state is visited)."""
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    s = env.sun_eci_m(tb, [0.0])[0]
    u = s / np.linalg.norm(s)
    p = np.cross(u, [0.0, 0.0, 1.0])
    p /= np.linalg.norm(p)
    rr = 6378.137e3 + 420e3
    fr = []
    for th in np.linspace(math.pi / 2 + 0.25, math.pi / 2 + 0.45, 2001):   # around the shadow entry
        r = rr * (math.cos(th) * u + math.sin(th) * p)
        a = K.lit_fraction(r, s)
        b = bh.eclipse_conical(r, s)
        assert abs(a - b) < 2e-3
        fr.append(a)
    fr = np.array(fr)
    assert fr[0] == 1.0 and fr[-1] == 0.0
    assert np.sum((fr > 0.01) & (fr < 0.99)) > 10       # a real penumbra was crossed
    assert np.all(np.diff(fr) <= 1e-12)                 # monotone entry


def test_knot_interpolation_error_is_negligible():
    """The field, Sun and orbit between the 1 s knots against direct evaluation at
    the same instants: < 1e-4 uT (noise 0.3 uT), < 1 mm, < 1e-9 rad."""
    from sim import Simulator, load_scenario

    sim = Simulator(load_scenario("pycubed_1u", {"sensors.sun.albedo": False}), seed=2)
    rng = np.random.default_rng(0)
    ts = np.sort(rng.uniform(0.0, 60.0, 40))
    e = sim._env_at(ts)
    x = sim.orbit.state(ts)
    assert np.max(np.abs(e[:, 0:3] - x[:, :3])) < 1e-3
    R = env.gcrf_to_itrf(sim.tb, ts, sim._c2i)
    r_ecef = np.einsum("nij,nj->ni", R, x[:, :3])
    B = np.einsum("nji,nj->ni", R, env.igrf_ecef_uT(sim.tb, ts, r_ecef))
    assert np.max(np.abs(e[:, 6:9] - B)) < 1e-4
    s = env.sun_eci_m(sim.tb, ts, x[:, 3:])
    u1 = e[:, 9:12] / np.linalg.norm(e[:, 9:12], axis=1, keepdims=True)
    u2 = s / np.linalg.norm(s, axis=1, keepdims=True)
    assert np.max(np.linalg.norm(u1 - u2, axis=1)) < 1e-9
    # the chunk's coarse epv00 nodes against a direct evaluation at every knot
    tk = np.linspace(-1.0, 62.0, 64)
    d = env.sun_eci_m(sim.tb, tk, None, coarse=True) - env.sun_eci_m(sim.tb, tk)
    assert np.max(np.linalg.norm(d, axis=1)) < 0.15      # 1e-12 relative (measured 7 mm)


def test_igrf_in_leo_agrees_with_ppigrf():
    """brahe's IGRF-14 (through our ECEF wrapper) against ppigrf, an independent
    implementation, at random LEO points mid-2026 (measured <= 0.045 nT; bar 0.5 nT,
    << the 0.3 uT sensor noise; the residue is the decimal-year convention)."""
    ppigrf = pytest.importorskip("ppigrf")
    when = dt.datetime(2026, 7, 1)
    tb = env.TimeBase(when)
    rng = np.random.default_rng(0)
    for _ in range(8):
        th = math.acos(rng.uniform(-1, 1))
        ph = rng.uniform(0, 2 * math.pi)
        r = 6378e3 + rng.uniform(300e3, 800e3)
        x = r * np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
        b = env.igrf_ecef_uT(tb, [0.0], x[None, :])[0] * 1e3
        br, bt, bp = ppigrf.igrf_gc(r / 1e3, math.degrees(th), math.degrees(ph), when)
        up = x / r
        east = np.array([-math.sin(ph), math.cos(ph), 0.0])
        south = np.cross(east, up)
        want = np.array([np.ravel(br)[0], np.ravel(bt)[0], np.ravel(bp)[0]], dtype=float)
        assert np.all(np.abs(np.array([b @ up, b @ south, b @ east]) - want) < 0.5)
        assert np.linalg.norm(want) > 15000.0
