"""Closed-form checks of the physics the other files only check for size:
aerodynamic and SRP face torques (centre-of-pressure offset) against hand-derived
values, each disturbance torque's switch, the umbra/penumbra fraction against an
independent ray-traced solar disc, Harris-Priester drag against the analytic
along-track lag (and its C_D / area / mass dependence), SRP's C_R / area
dependence, and that the configured 20x20 gravity field is really used."""
import datetime as dt
import math

import numpy as np
import pytest

from sim import Simulator, load_scenario
from sim import _kernel as K
from sim import environment as env
from sim.orbit import OrbitTruth, initial_state

J = np.diag([2.48e-3, 2.45e-3, 2.17e-3])
DIMS = [0.10, 0.10, 0.1135]
COM = [0.002, -0.001, 0.003]
Q_ID = np.array([1.0, 0.0, 0.0, 0.0])


def _faces(dims=DIMS, com=COM):
    return Simulator._faces({"dims_m": dims, "com_offset_m": com})


def _torque(env_row, flags, faces, q=Q_ID, cd=2.2, spec=0.1):
    tau = np.empty(3)
    K.torque(q, np.zeros(3), env_row, np.zeros(3), J, faces, cd, spec, flags, tau)
    return tau


# ---------------------------------------------------------------- aerodynamic
def test_aero_torque_ram_face_closed_form():
    """Flow along +x body over the pole (no co-rotation term): only the +x face
    (area Ly Lz) is hit; F = -1/2 rho C_D A V^2 x, CoP = (Lx/2 - cx, -cy, -cz),
    tau = CoP x F = (0, cz f, -cy f) with f = 1/2 rho C_D A V^2."""
    e = np.zeros(K.N_KNOT_COLS)
    e[0:3] = [0.0, 0.0, 6.8e6]
    e[3:6] = [7600.0, 0.0, 0.0]
    e[K.K_RHO] = 3e-12
    f = 0.5 * 3e-12 * 2.2 * (DIMS[1] * DIMS[2]) * 7600.0 ** 2
    tau = _torque(e, K.TQ_AERO, _faces())
    assert np.allclose(tau, [0.0, COM[2] * f, -COM[1] * f], rtol=1e-12, atol=1e-25)
    # no offset, flow along a face normal: no torque
    assert np.allclose(_torque(e, K.TQ_AERO, _faces(com=[0, 0, 0])), 0.0, atol=1e-25)
    # oblique flow at 45 deg in x-y: on a centred box the +x and +y face moments
    # cancel exactly (area x arm = volume/2 for every face); with the CoP offset
    # tau = sum_i (c_i - com) x F_i, F_i = -1/2 rho C_D A_i cos(45 deg) V v
    e[3:6] = [7600.0 / math.sqrt(2), 7600.0 / math.sqrt(2), 0.0]
    dims = [0.1, 0.2, 0.3]
    assert np.allclose(_torque(e, K.TQ_AERO, _faces(dims=dims, com=[0, 0, 0])), 0.0, atol=1e-25)
    tau = _torque(e, K.TQ_AERO, _faces(dims=dims))
    g = 0.5 * 3e-12 * 2.2 * 7600.0 * math.cos(math.pi / 4)
    v = e[3:6]
    com = np.array(COM)
    want = (np.cross(np.array([0.05, 0, 0]) - com, -g * (0.2 * 0.3) * v)
            + np.cross(np.array([0, 0.1, 0]) - com, -g * (0.1 * 0.3) * v))
    assert np.allclose(tau, want, rtol=1e-12, atol=1e-25)
    assert np.all(np.abs(want) > 1e-13)


def test_aero_flow_is_relative_to_the_corotating_atmosphere():
    """A satellite co-rotating with the Earth over the equator feels no wind."""
    r = 6.8e6
    e = np.zeros(K.N_KNOT_COLS)
    e[0:3] = [r, 0.0, 0.0]
    e[3:6] = [0.0, K.OMEGA_EARTH * r, 0.0]
    e[K.K_RHO] = 3e-12
    assert np.all(_torque(e, K.TQ_AERO, _faces()) == 0.0)
    # a satellite at rest in GCRF meets wind -omega x r = -(omega r) y: the -y face is hit
    e[3:6] = 0.0
    f = 0.5 * 3e-12 * 2.2 * (DIMS[0] * DIMS[2]) * (K.OMEGA_EARTH * r) ** 2
    # -y face: CoP (-cx, -Ly/2 - cy, -cz), F = +f y  -> tau = CoP x F = (cz f, 0, -cx f)
    assert np.allclose(_torque(e, K.TQ_AERO, _faces()), [COM[2] * f, 0.0, -COM[0] * f], rtol=1e-9, atol=1e-28)


# ------------------------------------------------------------------------ SRP
def _sunlit_env(sun_dir):
    e = np.zeros(K.N_KNOT_COLS)
    d = np.asarray(sun_dir, float) / np.linalg.norm(sun_dir)
    e[0:3] = 6.8e6 * d                 # on the day side, directly sunward
    e[9:12] = K.AU * d                 # Earth -> Sun
    return e


def test_srp_torque_flat_plate_closed_form():
    """Sun along +z body: only the +z face is lit at normal incidence;
    F = -P A (1 + eps) z (Montenbruck & Gill Eq. 3.79, absorbed + specular),
    CoP = (-cx, -cy, Lz/2 - cz) -> tau = (cy P A (1+eps), -cx P A (1+eps), 0)."""
    e = _sunlit_env([0.0, 0.0, 1.0])
    d = K.AU - 6.8e6
    P = K.P_SUN_1AU * (K.AU / d) ** 2
    A = DIMS[0] * DIMS[1]
    F = P * A * (1.0 + 0.1)
    tau = _torque(e, K.TQ_SRP, _faces(), spec=0.1)
    assert np.allclose(tau, [COM[1] * F, -COM[0] * F, 0.0], rtol=1e-12, atol=1e-28)
    # oblique: Sun in the x-z plane at 30 deg from +z, purely absorbing (eps = 0):
    # F_face = -P A_face cos(theta_face) s for the +x and +z faces
    s = np.array([math.sin(math.radians(30)), 0.0, math.cos(math.radians(30))])
    e = _sunlit_env(s)
    fc = _faces()
    tau = _torque(e, K.TQ_SRP, fc, spec=0.0)
    want = np.zeros(3)
    for row in fc:
        c = row[1:4] @ s
        if c > 0:
            want += np.cross(row[4:7], -P * row[0] * c * s)
    assert np.allclose(tau, want, rtol=1e-9, atol=1e-28) and np.linalg.norm(want) > 1e-12


def test_srp_torque_is_zero_in_umbra_and_scaled_in_penumbra():
    e = _sunlit_env([0.0, 0.0, 1.0])
    e[0:3] = -e[0:3]                   # behind the Earth
    assert np.all(_torque(e, K.TQ_SRP, _faces()) == 0.0)
    # a penumbra point: torque = lit fraction x the sunlit torque at the same Sun distance
    s = np.array([0.0, 0.0, K.AU])
    for y in np.linspace(6.30e6, 6.45e6, 40):
        r = np.array([0.0, y, -2.0e6])
        nu = K.lit_fraction(r, s)
        if 0.05 < nu < 0.95:
            break
    else:
        pytest.fail("no penumbra point found")
    e = np.zeros(K.N_KNOT_COLS)
    e[0:3] = r
    e[9:12] = s
    full = _torque(e, K.TQ_SRP, _faces(), q=Q_ID) / nu
    d = s - r
    P = K.P_SUN_1AU * (K.AU / np.linalg.norm(d)) ** 2
    u = d / np.linalg.norm(d)
    want = np.zeros(3)
    for row in _faces():
        c = row[1:4] @ u
        if c > 0:
            want += np.cross(row[4:7], -P * row[0] * c * (0.9 * u + 0.2 * c * row[1:4]))
    assert np.allclose(full, want, rtol=1e-9, atol=1e-28)


# ------------------------------------------------------------- torque switches
@pytest.mark.parametrize("which", ["gravity_gradient", "residual_dipole", "aero", "srp"])
def test_each_disturbance_torque_switches_on_and_off(which):
    """All disturbances off and zero initial rate: the body stays exactly at rest.
    Switching one on (alone) spins it up."""
    off = {"attitude.torques.%s" % k: False for k in ("gravity_gradient", "residual_dipole", "aero", "srp")}
    base = dict(off, **{"attitude.initial": "fixed", "attitude.q0": [0.8, 0.2, -0.4, 0.4],
                        "attitude.omega0_rad_s": [0.0, 0.0, 0.0], "sensors.sun.albedo": False,
                        "spacecraft.residual_dipole_Am2": [1e-3, 2e-3, -1e-3],
                        "orbit.kind": "keplerian", "orbit.M_deg": 0.0})
    # the default epoch and this orbit start in sunlight (the SRP case needs it)
    sim = Simulator(load_scenario("pycubed_1u", base), seed=2)
    assert sim.truth().lit_fraction == 1.0
    sim.step(20.0)
    assert np.all(sim.truth().omega_rad_s == 0.0)
    sim = Simulator(load_scenario("pycubed_1u", dict(base, **{"attitude.torques.%s" % which: True})), seed=2)
    sim.step(20.0)
    w = np.linalg.norm(sim.truth().omega_rad_s)
    assert w > 1e-9, w


# ------------------------------------------------------------------ eclipse
def _ray_traced_lit_fraction(r, rs, n=40000):
    """Fraction of a uniformly bright solar disc (radius R_sun, facing the
    satellite) whose straight line to the satellite misses the Earth sphere;
    disc points on a sunflower lattice (equal-area)."""
    d = rs - r
    L = np.linalg.norm(d)
    w = -d / L                                    # from the Sun towards the satellite
    e1 = np.cross(w, [0.0, 0.0, 1.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(w, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(w, e1)
    k = np.arange(n) + 0.5
    rad = K.R_SUN * np.sqrt(k / n)
    ang = k * math.pi * (3.0 - math.sqrt(5.0))
    pts = rs + rad[:, None] * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    # segment sat -> point: closest approach to the Earth's centre
    u = pts - r
    uu = np.sum(u * u, axis=1)
    tmin = np.clip(-(u @ r) / uu, 0.0, 1.0)
    closest = r + tmin[:, None] * u
    blocked = np.sum(closest * closest, axis=1) < K.R_EARTH_SHADOW ** 2
    return 1.0 - blocked.mean()


@pytest.mark.parametrize("alt_km", [420.0, 35786.0])
def test_lit_fraction_against_ray_traced_disc(alt_km):
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    s = env.sun_eci_m(tb, [0.0])[0]
    u = s / np.linalg.norm(s)
    p = np.cross(u, [0.0, 0.0, 1.0])
    p /= np.linalg.norm(p)
    rr = K.R_EARTH_SHADOW + alt_km * 1e3
    # shadow-entry angle (from the sunward direction) of the umbra/penumbra region
    b = math.asin(K.R_EARTH_SHADOW / rr)
    th0 = math.pi / 2 + (math.pi / 2 - b)
    half = 3.0 * (K.R_SUN / np.linalg.norm(s))
    checked = 0
    for th in np.linspace(th0 - half, th0 + half, 25):
        r = rr * (math.cos(th) * u + math.sin(th) * p)
        ours = K.lit_fraction(r, s)
        ref = _ray_traced_lit_fraction(r, s)
        assert abs(ours - ref) < 1e-3, (th, ours, ref)   # measured max 2.6e-4 (LEO), 7e-5 (GEO)
        checked += 0.02 < ref < 0.98
    assert checked >= 5          # the penumbra was really sampled


# --------------------------------------------------------------------- orbit
BASE = {"gravity_degree": 0, "gravity_order": 0, "gravity_model": "EGM2008_120", "drag": False, "srp": False,
        "third_body": False, "max_step_s": 10.0, "abs_tol": 1e-8, "rel_tol": 1e-10}
P = {"mass_kg": 1.3, "drag_area_m2": 0.011, "cd": 2.2, "srp_area_m2": 0.011, "cr": 1.5}
KEP = {"kind": "keplerian", "a_km": 6728.0, "e": 0.0005, "i_deg": 51.64, "raan_deg": 30.0, "argp_deg": 40.0,
       "M_deg": 10.0}
MU = 3.986004415e14


@pytest.fixture(scope="module")
def orbit_setup():
    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    x0 = initial_state(KEP, tb)
    a = KEP["a_km"] * 1e3
    T = 2 * math.pi * math.sqrt(a ** 3 / MU)
    return tb, x0, a, T


def _pos(setup, forces, params, t):
    tb, x0, _a, _T = setup
    return OrbitTruth(tb, x0, dict(BASE, **forces), params).state([t])[0][:3]


def test_drag_lag_matches_analytic_and_scales_with_cd_area_mass(orbit_setup):
    """Along-track lag of drag against two-body after 3 orbits vs the analytic
    3/4 n |da/dt| t^2 with da/dt = -rho (C_D A/m) sqrt(mu a) and rho the
    Harris-Priester mean along the orbit (15 %: the density's diurnal bulge)."""
    tb, x0, a, T = orbit_setup
    t = 3 * T
    ref = _pos(orbit_setup, {}, P, t)
    lag = np.linalg.norm(_pos(orbit_setup, {"drag": True}, P, t) - ref)
    ts = np.linspace(0.0, T, 200)
    xs = OrbitTruth(tb, x0, BASE, P).state(ts)
    rho = env.density_hp(xs[:, :3], env.sun_eci_m(tb, ts)).mean()
    n = math.sqrt(MU / a ** 3)
    want = 0.75 * n * rho * P["cd"] * P["drag_area_m2"] / P["mass_kg"] * math.sqrt(MU * a) * t ** 2
    assert abs(lag / want - 1.0) < 0.15, (lag, want)
    lag_cd = np.linalg.norm(_pos(orbit_setup, {"drag": True}, dict(P, cd=4.4), t) - ref)
    lag_area = np.linalg.norm(_pos(orbit_setup, {"drag": True}, dict(P, drag_area_m2=0.022), t) - ref)
    lag_mass = np.linalg.norm(_pos(orbit_setup, {"drag": True}, dict(P, mass_kg=2.6), t) - ref)
    assert abs(lag_cd / lag - 2.0) < 0.01 and abs(lag_area / lag - 2.0) < 0.01
    assert abs(lag_mass / lag - 0.5) < 0.01


def test_srp_scales_with_cr_and_area(orbit_setup):
    t = 3 * orbit_setup[3]
    ref = _pos(orbit_setup, {}, P, t)
    d1 = np.linalg.norm(_pos(orbit_setup, {"srp": True}, P, t) - ref)
    d_cr = np.linalg.norm(_pos(orbit_setup, {"srp": True}, dict(P, cr=0.75), t) - ref)
    d_a = np.linalg.norm(_pos(orbit_setup, {"srp": True}, dict(P, srp_area_m2=0.022), t) - ref)
    assert 0.05 < d1 < 50.0         # a_srp ~ 6e-8 m/s^2 for a 1U: metres after a few orbits
    assert abs(d_cr / d1 - 0.5) < 0.02 and abs(d_a / d1 - 2.0) < 0.02


def test_configured_gravity_degree_is_used_and_third_bodies_act(orbit_setup):
    t = 2 * orbit_setup[3]
    g10 = _pos(orbit_setup, {"gravity_degree": 10, "gravity_order": 10}, P, t)
    g20 = _pos(orbit_setup, {"gravity_degree": 20, "gravity_order": 20}, P, t)
    g21 = _pos(orbit_setup, {"gravity_degree": 21, "gravity_order": 21}, P, t)
    # degrees 11..20 move a LEO orbit by tens of metres in two orbits; one more degree by much less
    assert np.linalg.norm(g20 - g10) > 20.0
    assert np.linalg.norm(g21 - g20) < 0.5 * np.linalg.norm(g20 - g10)
    tb = _pos(orbit_setup, {"gravity_degree": 20, "gravity_order": 20, "third_body": True}, P, t)
    assert 0.5 < np.linalg.norm(tb - g20) < 100.0    # luni-solar: ~1e-6 m/s^2 in LEO
    sc = load_scenario("pycubed_1u")
    assert sc["orbit"]["forces"]["gravity_degree"] >= 20 and sc["orbit"]["forces"]["gravity_order"] >= 20


def test_third_body_ephemeris_error_is_negligible_for_the_orbit():
    """brahe's low-precision Sun/Moon drive only the third-body accelerations (the
    Sun the sensors see is ERFA epv00). Against ERFA (epv00, moon98) over a lunar
    month at 2025: Moon <= ~100 arcsec and 0.06 % in distance, Sun <= ~300 arcsec;
    the resulting tidal-acceleration error in LEO is < 1e-8 m/s^2, far below the
    Harris-Priester drag uncertainty (~1e-7 m/s^2 at 420 km)."""
    import brahe as bh
    import erfa

    tb = env.TimeBase(dt.datetime(2025, 6, 1))
    ts = np.linspace(0.0, 27.3 * 86400.0, 60)
    moon = np.array([bh.moon_position(tb.epoch(t)) for t in ts])
    t1, t2 = tb.tt(ts)
    moon_ref = np.asarray(erfa.moon98(t1, t2)["p"]) * env.AU_M
    sun = np.array([bh.sun_position(tb.epoch(t)) for t in ts])
    sun_ref = env.sun_eci_m(tb, ts)
    def tidal(gm, d, r):
        return gm * ((d - r) / np.linalg.norm(d - r) ** 3 - d / np.linalg.norm(d) ** 3)

    worst = 0.0
    for i in range(len(ts)):
        for r in 6.8e6 * np.vstack([np.eye(3), -np.eye(3)]):
            worst = max(worst,
                        np.linalg.norm(tidal(4.9028e12, moon[i], r) - tidal(4.9028e12, moon_ref[i], r)),
                        np.linalg.norm(tidal(1.32712440018e20, sun[i], r) - tidal(1.32712440018e20, sun_ref[i], r)))
    print("third-body acceleration error max %.2e m/s^2" % worst)
    assert env.angle_between_deg(moon, moon_ref).max() < 200.0 / 3600.0
    assert env.angle_between_deg(sun, sun_ref).max() < 600.0 / 3600.0
    assert worst < 1e-8, worst
