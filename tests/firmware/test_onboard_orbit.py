"""adcs.orbit (RK4-J2, float32 with compensated state) against a float64 DOP853 reference."""
import math
import os

import numpy
import pytest
from scipy.integrate import solve_ivp
from ulab import numpy as np

from adcs.orbit import J2, MU_KM3_S2, R_EARTH_KM, Orbit

NS = 10 ** 9


def _j2_rhs(t, y):
    r = y[:3]
    rn = numpy.linalg.norm(r)
    k = 1.5 * J2 * (R_EARTH_KM / rn) ** 2
    q = 5.0 * (r[2] / rn) ** 2
    a = -MU_KM3_S2 / rn ** 3 * r * numpy.array([1 + k * (1 - q), 1 + k * (1 - q), 1 + k * (3 - q)])
    return numpy.concatenate([y[3:], a])


def _leo_state(inc_deg=51.6, alt_km=500.0):
    r = R_EARTH_KM + alt_km
    v = math.sqrt(MU_KM3_S2 / r)
    i = math.radians(inc_deg)
    return numpy.array([r, 0.0, 0.0]), numpy.array([0.0, v * math.cos(i), v * math.sin(i)])


def _f32(v):
    """float64 copy of the float32 rounding of v (exactly what np.array(v.tolist()) holds)."""
    return numpy.asarray(v, numpy.float32).astype(float)


# tolerances: the twin truncates scalars read from arrays to 30 bits like the device (biased
# toward zero), which costs ~1 km/day along-track (bench_env); float64 scalars give 0.05 km/day.
@pytest.mark.parametrize("hours,tol_km", [(1, 0.08), (6, 0.4)] + ([(24, 1.5)] if os.environ.get("ADCS_FULL") else []))
def test_matches_float64_j2_reference(hours, tol_km):
    r0, v0 = _leo_state()
    o = Orbit(dt_s=10)
    o.set_state(np.array(r0.tolist()), np.array(v0.tolist()), 0)
    # the reference starts from exactly the same float32-rounded state
    y0 = numpy.concatenate([_f32(r0), _f32(v0)])
    ref = solve_ivp(_j2_rhs, (0, hours * 3600), y0, method="DOP853", rtol=1e-12, atol=1e-10).y[:3, -1]
    out = np.zeros(3)
    assert o.position(hours * 3600 * NS, out)
    err = numpy.linalg.norm(numpy.array(out.tolist()) - ref)
    assert err < tol_km, err


def test_compensated_sum_beats_plain_float32():
    """Without compensation the float32 state random-walks (along-track km in a day)."""
    r0, v0 = _leo_state(97.4, 550.0)
    y0 = numpy.concatenate([_f32(r0), _f32(v0)])
    hours = 3
    ref = solve_ivp(_j2_rhs, (0, hours * 3600), y0, method="DOP853", rtol=1e-12, atol=1e-10).y[:3, -1]
    o = Orbit(dt_s=5)
    o.set_state(np.array(r0.tolist()), np.array(v0.tolist()), 0)
    out = np.zeros(3)
    o.position(hours * 3600 * NS, out)
    e_comp = numpy.linalg.norm(numpy.array(out.tolist()) - ref)
    # plain float32 RK4 (same steps) for comparison
    r = r0.astype(numpy.float32)
    v = v0.astype(numpy.float32)
    acc = np.zeros(3)

    def a(x):
        o.accel(np.array(x.tolist()), acc)
        return numpy.array(acc.tolist(), numpy.float32)

    h = numpy.float32(5.0)
    for _ in range(hours * 720):
        k1r, k1v = v, a(r)
        k2r, k2v = v + h / 2 * k1v, a(r + h / 2 * k1r)
        k3r, k3v = v + h / 2 * k2v, a(r + h / 2 * k2r)
        k4r, k4v = v + h * k3v, a(r + h * k3r)
        r = (r + h / 6 * (k1r + 2 * k2r + 2 * k3r + k4r)).astype(numpy.float32)
        v = (v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)).astype(numpy.float32)
    e_plain = numpy.linalg.norm(r - ref)
    assert e_comp < 0.1                 # measured 0.057 km (plain: 0.148 km)
    assert e_comp < 0.6 * e_plain


def test_backward_and_partial_steps_return_to_start():
    r0, v0 = _leo_state()
    o = Orbit(dt_s=7)
    o.set_state(np.array(r0.tolist()), np.array(v0.tolist()), 1000 * NS)
    out = np.zeros(3)
    o.position(1000 * NS + 5000 * NS + 123456789, out)       # 714 steps + a partial one
    o.position(1000 * NS, out)
    assert numpy.linalg.norm(numpy.array(out.tolist()) - r0) < 0.005
    assert o.t_ns == 1000 * NS


def test_gps_fix_resets_state():
    r0, v0 = _leo_state()
    o = Orbit()
    out = np.zeros(3)
    assert o.position(0, out) is False                      # no state yet: out untouched
    o.set_state(np.array(r0.tolist()), np.array(v0.tolist()), 0)
    o.position(600 * NS, out)
    fix_r = np.array([0.0, 6878.0, 10.0])
    fix_v = np.array([-7.6, 0.0, 0.1])
    o.set_state(fix_r, fix_v, 700 * NS)
    o.position(700 * NS, out)
    assert out.tolist() == fix_r.tolist()
    assert o.steps == 0


def test_bad_inputs_raise():
    o = Orbit()
    with pytest.raises(ValueError, match="not an orbit radius in km"):
        o.set_state(np.array([6.878e6, 0, 0]), np.array([0, 7.6, 0]), 0)
    with pytest.raises(ValueError, match="orbital speed in km/s"):
        o.set_state(np.array([6878.0, 0, 0]), np.array([0, 7600.0, 0]), 0)
    with pytest.raises(TypeError, match="t_ns must be an int"):
        o.set_state(np.array([6878.0, 0, 0]), np.array([0, 7.6, 0]), 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        Orbit(dt_s=0.5)
    with pytest.raises(ValueError, match="no state yet"):
        o.propagate_to(10)
    o.set_state(np.array([6878.0, 0, 0]), np.array([0, 7.6, 0]), 0)
    with pytest.raises(ValueError, match="max_steps"):
        o.propagate_to(400 * 86400 * NS)
