"""Orbit truth: two-body against Kepler's equation, J2 RAAN drift against the
analytic secular rate, brahe's J2 propagation against an independent scipy
solve_ivp integration of the same force over one day, the Hermite sampling of
the integrator steps against direct propagation, and the full force model
against SGP4 for a TLE."""
import datetime as dt
import math

import brahe as bh
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim import environment as env
from sim.orbit import OrbitTruth, initial_state

GM = 3.986004415e14

BASE = {"gravity_degree": 0, "gravity_order": 0, "gravity_model": "EGM2008_120", "drag": False, "srp": False,
        "third_body": False, "max_step_s": 10.0, "abs_tol": 1e-8, "rel_tol": 1e-10}
PARAMS = {"mass_kg": 1.3, "drag_area_m2": 0.011, "cd": 2.2, "srp_area_m2": 0.011, "cr": 1.5}
KEP = {"kind": "keplerian", "a_km": 6799.0, "e": 0.001, "i_deg": 51.64, "raan_deg": 30.0, "argp_deg": 40.0,
       "M_deg": 10.0}


def _kepler(x0, t):
    """Analytic two-body state at t via universal Kepler solve (elements)."""
    oe = np.asarray(bh.state_eci_to_koe(x0, bh.AngleFormat.RADIANS))
    a, e = oe[0], oe[1]
    n = math.sqrt(GM / a ** 3)
    oe2 = oe.copy()
    oe2[5] = (oe[5] + n * t) % (2 * math.pi)
    return np.asarray(bh.state_koe_to_eci(oe2, bh.AngleFormat.RADIANS))


def test_two_body_matches_kepler():
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    x0 = initial_state(KEP, tb)
    orb = OrbitTruth(tb, x0, BASE, PARAMS)
    ts = np.array([0.0, 1234.5, 43200.0, 86400.0])
    x = orb.state(ts)
    for i, t in enumerate(ts):
        ref = _kepler(x0, t)
        assert np.linalg.norm(x[i, :3] - ref[:3]) < 1.0          # m after a day
        assert np.linalg.norm(x[i, 3:] - ref[3:]) < 1e-3         # m/s


def test_hermite_sampling_matches_direct_propagation():
    """Between integrator steps the state comes from cubic Hermite interpolation:
    compare with brahe propagating straight to the same instants (< 1 cm)."""
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    x0 = initial_state(KEP, tb)
    f = dict(BASE, gravity_degree=20, gravity_order=20, drag=True, srp=True, third_body=True)
    orb = OrbitTruth(tb, x0, f, PARAMS)
    rng = np.random.default_rng(3)
    ts = np.sort(rng.uniform(0, 3000.0, 12))
    x = orb.state(ts)
    from sim.orbit import force_model

    p = np.array([PARAMS[k] for k in ("mass_kg", "drag_area_m2", "cd", "srp_area_m2", "cr")])
    cfg = bh.NumericalPropagationConfig.default().with_max_step(20.0)
    for i, t in enumerate(ts):
        pr = bh.NumericalOrbitPropagator(tb.epoch_bh, x0, cfg, force_model(f), p)
        pr.propagate_to(tb.epoch_bh + float(t))
        ref = np.asarray(pr.current_state())
        assert np.linalg.norm(x[i, :3] - ref[:3]) < 0.01, (t, np.linalg.norm(x[i, :3] - ref[:3]))
        assert np.linalg.norm(x[i, 3:] - ref[3:]) < 1e-4


def _j2_only(epoch):
    tb = env.TimeBase(epoch)
    x0 = initial_state(KEP, tb)
    orb = OrbitTruth(tb, x0, dict(BASE, gravity_degree=2, gravity_order=0), PARAMS)
    return tb, x0, orb


def test_j2_raan_drift_matches_analytic_rate():
    """Secular RAAN rate -3/2 n J2 (R/p)^2 cos i, with J2 = -sqrt(5) C20(EGM2008); fit over one day (1 %)."""
    tb, x0, orb = _j2_only(dt.datetime(2000, 1, 1, 12))
    ts = np.linspace(0.0, 86400.0, 1441)
    x = orb.state(ts)
    raan = np.unwrap([bh.state_eci_to_koe(xi, bh.AngleFormat.RADIANS)[3] for xi in x])
    rate = np.polyfit(ts, raan, 1)[0]
    gm = bh.GravityModel.from_model_type(bh.GravityModelType.EGM2008_120)
    J2 = -math.sqrt(5.0) * gm.get_c(2, 0) if gm.normalization != "unnormalized" else -gm.get_c(2, 0)
    oe = np.asarray(bh.state_eci_to_koe(x0, bh.AngleFormat.RADIANS))
    a, e, i = oe[0], oe[1], oe[2]
    p = a * (1 - e * e)
    n = math.sqrt(GM / a ** 3)
    ana = -1.5 * n * J2 * (6378136.3 / p) ** 2 * math.cos(i)
    assert abs(rate / ana - 1.0) < 0.01, (rate, ana)
    assert abs(math.degrees(ana) * 86400 + 5.0) < 0.5      # ISS-like: about -5 deg/day


def test_j2_against_independent_integrator_one_day():
    """brahe EGM2008 degree-2/order-0 against scipy DOP853 on the analytic J2
    acceleration about the Earth's pole (CIP) in GCRF. Measured agreement 0.008 m
    after 1 h, 0.19 m after one day; bar 1 m."""
    tb, x0, orb = _j2_only(dt.datetime(2000, 1, 1, 12))
    gm = bh.GravityModel.from_model_type(bh.GravityModelType.EGM2008_120)
    J2 = -math.sqrt(5.0) * gm.get_c(2, 0)
    R = gm.radius
    mu = gm.gm

    import erfa

    pole = erfa.c2i06a(*tb.tt(43200.0))[2]     # Earth's pole (CIP) in GCRF; nutation tilts it ~10 arcsec

    def f(t, y):
        r = y[:3]
        rn = np.linalg.norm(r)
        z = r @ pole
        z2 = (z / rn) ** 2
        k = 1.5 * J2 * mu * R * R / rn ** 5
        a = -mu * r / rn ** 3 + k * ((5 * z2 - 1) * r - 2 * z * pole)
        return np.concatenate([y[3:], a])

    sol = solve_ivp(f, (0.0, 86400.0), x0, method="DOP853", rtol=1e-12, atol=1e-6, dense_output=True)
    for t in (3600.0, 43200.0, 86400.0):
        d = np.linalg.norm(orb.state([t])[0, :3] - sol.sol(t)[:3])
        assert d < 1.0, (t, d)


def test_full_force_model_against_sgp4():
    """A TLE propagated numerically (20x20, drag, SRP, Sun/Moon) against SGP4
    itself over 6 hours: measured 0.3 km at 1 h, 2.3 km at 6 h (SGP4 is a mean-element
    theory good to ~1-3 km), so the bar is 10 km."""
    from sgp4.api import Satrec, jday

    l1 = "1 25544U 98067A   25152.00000000  .00016717  00000-0  10270-3 0  9991"
    l2 = "2 25544  51.6400 200.0000 0003000 100.0000 260.0000 15.50000000    05"
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    orbit_cfg = {"kind": "tle", "tle_line1": l1, "tle_line2": l2}
    x0 = initial_state(orbit_cfg, tb)
    f = dict(BASE, gravity_degree=20, gravity_order=20, drag=True, srp=True, third_body=True)
    orb = OrbitTruth(tb, x0, f, dict(PARAMS, drag_area_m2=0.011))
    sat = Satrec.twoline2rv(l1, l2)
    for t in (600.0, 3 * 3600.0, 6 * 3600.0):
        d = tb.epoch_utc + dt.timedelta(seconds=t)
        jd, fr = jday(d.year, d.month, d.day, d.hour, d.minute, d.second)
        _e, r, v = sat.sgp4(jd, fr)
        ref = np.asarray(bh.state_teme_to_gcrf(tb.epoch(t), np.array(list(r) + list(v)) * 1e3))
        err = np.linalg.norm(orb.state([t])[0, :3] - ref[:3])
        assert err < 10e3, (t, err)
