"""Magnetic detumbling (firmware/lib/adcs/detumble.py) on a float64 numpy rigid body in an
Earth-fixed tilted-dipole field along a circular 51.6 deg orbit (test-side model, independent of the
flight code)."""
import math

import numpy as np
import pytest

from ulab import numpy as unp

from adcs.detumble import Detumbler, avanzini_giulietti_gain, mean_motion_rad_s

MU = 398600.4418
RE = 6371.2
B0_T = 3.0e-5                      # equatorial dipole field at the surface, ~IGRF g10
W_EARTH = 7.2921159e-5
_TILT = math.radians(9.4)
_M_HAT_E = -np.array([math.sin(_TILT) * math.cos(math.radians(-72.7)),
                      math.sin(_TILT) * math.sin(math.radians(-72.7)), math.cos(_TILT)])


def dipole_field_N_T(t, alt_km=400.0, inc_deg=51.6, raan=0.3, u0=0.0):
    a = 6378.137 + alt_km
    n = math.sqrt(MU / a ** 3)
    u = u0 + n * t
    ci, si = math.cos(math.radians(inc_deg)), math.sin(math.radians(inc_deg))
    cO, sO = math.cos(raan), math.sin(raan)
    x, y = math.cos(u), math.sin(u)
    r = a * np.array([cO * x - sO * ci * y, sO * x + cO * ci * y, si * y])
    th = W_EARTH * t
    c, s = math.cos(th), math.sin(th)
    m = np.array([c * _M_HAT_E[0] - s * _M_HAT_E[1], s * _M_HAT_E[0] + c * _M_HAT_E[1], _M_HAT_E[2]])
    rn = np.linalg.norm(r)
    rh = r / rn
    return B0_T * (RE / rn) ** 3 * (3.0 * np.dot(m, rh) * rh - m)


def dcm(q):
    """Q(q), scalar first, body -> inertial."""
    s, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - s * z), 2 * (x * z + s * y)],
        [2 * (x * y + s * z), 1 - 2 * (x * x + z * z), 2 * (y * z - s * x)],
        [2 * (x * z - s * y), 2 * (y * z + s * x), 1 - 2 * (x * x + y * y)],
    ])


def rk4_rigid(q, w, J, Jinv, tau, h):
    def f(q, w):
        s, x, y, z = q
        qd = 0.5 * np.array([-x * w[0] - y * w[1] - z * w[2],
                             s * w[0] + y * w[2] - z * w[1],
                             s * w[1] + z * w[0] - x * w[2],
                             s * w[2] + x * w[1] - y * w[0]])
        wd = Jinv @ (tau - np.cross(w, J @ w))
        return qd, wd
    k1 = f(q, w)
    k2 = f(q + 0.5 * h * k1[0], w + 0.5 * h * k1[1])
    k3 = f(q + 0.5 * h * k2[0], w + 0.5 * h * k2[1])
    k4 = f(q + h * k3[0], w + h * k3[1])
    q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    w = w + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return q / np.linalg.norm(q), w


def simulate(det, J, w0, dt, steps, q0=None, field_scale=1.0, check=None, plant=None):
    """Zero-order-hold control at dt; returns the |omega| history (rad/s).  ``plant``: what the
    coils make of the commanded dipole (default: exactly it)."""
    J = np.asarray(J, dtype=float)
    if J.ndim == 1:
        J = np.diag(J)
    Jinv = np.linalg.inv(J)
    q = np.array([1.0, 0, 0, 0]) if q0 is None else np.asarray(q0, dtype=float)
    w = np.asarray(w0, dtype=float)
    wb, Bb, m = unp.zeros(3), unp.zeros(3), unp.zeros(3)
    hist = [np.linalg.norm(w)]
    for k in range(steps):
        B_T = dcm(q).T @ dipole_field_N_T(k * dt) * field_scale
        wb[0], wb[1], wb[2] = float(w[0]), float(w[1]), float(w[2])
        Bu = B_T * 1e6
        Bb[0], Bb[1], Bb[2] = float(Bu[0]), float(Bu[1]), float(Bu[2])
        ok = det.command(wb, Bb, m, dt_s=dt)
        mv = np.array(m.tolist(), dtype=float)
        if plant is not None:
            mv = plant(mv)
        tau = np.cross(mv, B_T)
        if check is not None:
            check(w, B_T, mv, tau, ok)
        q, w = rk4_rigid(q, w, J, Jinv, tau, dt)
        hist.append(np.linalg.norm(w))
    return np.array(hist)


def test_gain_formula_matches_anchor_numbers():
    n = mean_motion_rad_s(400.0)
    assert n == pytest.approx(2 * math.pi / 5553.6, rel=2e-3)   # 400 km circular period
    # anchors.md §3.1: 1U J = 1.25e-3 -> k ~ 5.0e-6; PY4 J_min ~ 3.7e-3 -> k ~ 1.5e-5 (N m s)
    assert avanzini_giulietti_gain(1.25e-3, n, math.radians(51.6)) == pytest.approx(5.0e-6, rel=0.02)
    assert avanzini_giulietti_gain(3.7e-3, n, math.radians(51.6)) == pytest.approx(1.5e-5, rel=0.03)
    det = Detumbler(unp.array([[3e-3, 1e-4, 0.0], [1e-4, 2e-3, 0.0], [0.0, 0.0, 2.5e-3]]), 0.1)
    j_min = np.linalg.eigvalsh([[3e-3, 1e-4, 0.0], [1e-4, 2e-3, 0.0], [0.0, 0.0, 2.5e-3]])[0]
    assert det.j_min == pytest.approx(j_min, rel=1e-5)
    assert det.gain == pytest.approx(2 * n * (1 + math.sin(math.radians(51.6))) * j_min, rel=1e-5)


def test_reference_anchor_kappa_0p01():
    """Reference-code anchor (detumbler_tests.jl): kappa = 0.01, dt = 5 s, 1000 steps,
    omega0 = [0.2, -1, 0.5] rad/s -> final |omega| < 0.1 |omega0|; torque perpendicular to B to
    1e-10.  Adapted to dipoles (unsaturated), on a thesis-scale body."""
    J = [0.5, 0.4, 0.6]
    det = Detumbler(unp.array(J), 1e9, gain=0.01)
    worst = {"perp": 0.0, "mperp": 0.0, "law": 0.0}

    def check(w, B, m, tau, ok):
        assert ok
        b = B / np.linalg.norm(B)
        worst["perp"] = max(worst["perp"], abs(np.dot(tau, b)) / np.linalg.norm(tau))
        worst["mperp"] = max(worst["mperp"], abs(np.dot(m, b)) / np.linalg.norm(m))
        tau_eq51 = -0.01 * (w - b * np.dot(b, w))          # thesis Eq. 5.1
        worst["law"] = max(worst["law"], np.linalg.norm(tau - tau_eq51) / (0.01 * np.linalg.norm(w)))
        assert np.dot(w, tau) <= 0.0                        # dissipative

    w0 = np.array([0.2, -1.0, 0.5])
    hist = simulate(det, J, w0, 5.0, 1000, check=check)
    assert hist[-1] < 0.1 * np.linalg.norm(w0)
    assert worst["perp"] < 1e-10
    assert worst["mperp"] < 1e-5          # the dipole itself has no component along B (float32)
    assert worst["law"] < 1e-5            # m x B realises Eq. 5.1 to float32 precision


@pytest.mark.parametrize("mode", ["bcross", "bdot"])
def test_1u_detumbles_from_20_deg_s(mode):
    """1U, J ~ 2e-3 kg m^2, 0.1 A m^2 coils, Avanzini-Giulietti gain, 20 deg/s in a random
    direction.  Expect < 1 deg/s (B-cross) within one orbit; saturation respected throughout."""
    rng = np.random.default_rng(3)
    J = np.array([2.2e-3, 2.0e-3, 1.8e-3])
    m_max = [0.1, 0.08, 0.1]
    det = Detumbler(unp.array(J.tolist()), unp.array(m_max), mode=mode)
    assert det.gain == pytest.approx(2 * mean_motion_rad_s(400) * (1 + math.sin(math.radians(51.6)))
                                     * 1.8e-3, rel=1e-6)
    w0 = rng.standard_normal(3)
    w0 *= math.radians(20.0) / np.linalg.norm(w0)
    q0 = rng.standard_normal(4)
    q0 /= np.linalg.norm(q0)
    sat = {"n": 0, "over": 0.0}

    def check(w, B, m, tau, ok):
        for i in range(3):
            sat["over"] = max(sat["over"], abs(m[i]) / m_max[i])
        sat["n"] += det.saturated
        b = B / np.linalg.norm(B)
        assert abs(np.dot(tau, b)) <= 1e-10 * max(np.linalg.norm(tau), 1e-30)

    steps = 5600 if mode == "bcross" else 5600   # one orbit at dt = 1 s
    hist = simulate(det, J, w0, 1.0, steps, q0=q0, check=check)
    deg = np.degrees(hist)
    assert sat["over"] <= 1.0 + 1e-6
    assert sat["n"] > 0                         # the limit was actually reached
    t_5 = np.argmax(deg < 5.0)
    assert deg[t_5] < 5.0 and t_5 < 3000, t_5   # below 5 deg/s within 50 min
    assert deg[-1] < (1.0 if mode == "bcross" else 1.5), deg[-1]
    assert np.max(deg[1:]) <= deg[0] * 1.05     # no spin-up


def test_clip_saturation_per_axis():
    det = Detumbler([2e-3, 2e-3, 2e-3], [0.05, 0.01, 0.05], saturation="clip", gain=1e-4)
    out = unp.zeros(3)
    assert det.command(unp.array([0.3, 0.2, -0.1]), unp.array([20.0, -10.0, 30.0]), out)
    m = np.array(out.tolist())
    assert np.all(np.abs(m) <= np.array([0.05, 0.01, 0.05]) * (1 + 1e-6)) and det.saturated
    det2 = Detumbler([2e-3, 2e-3, 2e-3], [0.05, 0.01, 0.05], saturation="scale", gain=1e-4)
    out2 = unp.zeros(3)
    det2.command(unp.array([0.3, 0.2, -0.1]), unp.array([20.0, -10.0, 30.0]), out2)
    m2 = np.array(out2.tolist())
    raw = 1e-4 / 37.416573867739416e-6 * np.cross([0.3, 0.2, -0.1], np.array([20.0, -10.0, 30.0]) / 37.416573867739416)
    np.testing.assert_allclose(m2 / np.linalg.norm(m2), raw / np.linalg.norm(raw), atol=1e-6)
    assert np.max(np.abs(m2) / [0.05, 0.01, 0.05]) == pytest.approx(1.0, rel=1e-6)


def test_bad_input_gives_zero_dipole():
    det = Detumbler([2e-3, 2e-3, 2e-3], 0.1)
    out = unp.array([9.0, 9.0, 9.0])
    assert not det.command(unp.array([float("nan"), 0.0, 0.0]), unp.array([20.0, 0.0, 0.0]), out)
    assert out.tolist() == [0.0, 0.0, 0.0]
    out[0] = 5.0
    assert not det.command(unp.array([0.1, 0.0, 0.0]), unp.array([0.0, 0.0, 0.0]), out)
    assert out.tolist() == [0.0, 0.0, 0.0]
    assert not det.command(unp.array([0.1, 0.0, 0.0]), unp.array([float("inf"), 0.0, 0.0]), out)
    assert det.n_invalid == 3
    bd = Detumbler([2e-3, 2e-3, 2e-3], 0.1, mode="bdot")
    assert not bd.command(None, unp.array([20.0, 0.0, 0.0]), out, dt_s=1.0)   # first sample
    assert bd.command(None, unp.array([20.0, 1.0, 0.0]), out, dt_s=1.0)
    assert not bd.command(None, unp.array([20.0, 2.0, 0.0]), out, dt_s=0.0)
    for kw in (dict(mode="magic"), dict(saturation="none"), dict(gain=-1.0)):
        with pytest.raises(ValueError):
            Detumbler([2e-3, 2e-3, 2e-3], 0.1, **kw)
    with pytest.raises(ValueError, match="inertia"):
        Detumbler([2e-3, -2e-3, 2e-3], 0.1)
    with pytest.raises(ValueError, match="m_max"):
        Detumbler([2e-3, 2e-3, 2e-3], 0.0)


# ---------------------------------------------------------------- closed-form cases (issue 14)
from adcs.detumble import PROJ_K1, PROJ_K2, BiasTracker  # noqa: E402


def _cmd(det, w, B, dt=None):
    out = unp.zeros(3)
    ok = det.command(unp.array(w) if w is not None else None, unp.array(B), out, dt_s=dt)
    return ok, np.array(out.tolist(), dtype=float)


@pytest.mark.parametrize("mode", ["bcross", "projection"])
def test_pure_spin_perpendicular_to_field_torque_is_minus_k_omega(mode):
    """Spin w about body z in a field along body x: b.h = 0, so tau = m x B = -k w (B-cross,
    k the gain) or -k1 J_z w (projection, k = k1 exp(0)); unsaturated."""
    J = [2e-3, 3e-3, 4e-3]
    det = Detumbler(J, 1e3, mode=mode, gain=1e-5)
    w = 0.2
    ok, m = _cmd(det, [0.0, 0.0, w], [25.0, 0.0, 0.0])
    assert ok
    tau = np.cross(m, [25e-6, 0.0, 0.0])
    k_eff = 1e-5 * w if mode == "bcross" else PROJ_K1 * 4e-3 * w
    np.testing.assert_allclose(tau, [0.0, 0.0, -k_eff], rtol=1e-5, atol=1e-12)
    # m = (k/|B|) (w x b): along +y for w along z, b along x
    assert m[1] > 0 and abs(m[0]) < 1e-9 and abs(m[2]) < 1e-9


def test_projection_gain_falls_with_the_momentum_along_the_field():
    """h at 45 deg to B: k = k1 exp(-k2 cos 45); h along B: no torque at all."""
    J = [2e-3, 2e-3, 2e-3]
    det = Detumbler(J, 1e3, mode="projection")
    w = 0.1
    ok, m = _cmd(det, [w / math.sqrt(2), 0.0, w / math.sqrt(2)], [30.0, 0.0, 0.0])
    tau = np.cross(m, [30e-6, 0.0, 0.0])
    h_perp = 2e-3 * w / math.sqrt(2)              # the z part of h
    k = PROJ_K1 * math.exp(-PROJ_K2 / math.sqrt(2))
    np.testing.assert_allclose(tau, [0.0, 0.0, -k * h_perp], rtol=1e-4, atol=1e-14)
    ok, m = _cmd(det, [0.0, w, 0.0], [0.0, 30.0, 0.0])
    assert ok and np.max(np.abs(m)) < 1e-9


def test_projection_saturates_per_axis_with_the_sign_of_h_cross_b():
    det = Detumbler([2.48e-3, 2.45e-3, 2.17e-3], [0.07, 0.05, 0.02], mode="projection")
    w = np.array([1.5, 1.0, -2.0])
    B = np.array([20.0, -10.0, 30.0])
    ok, m = _cmd(det, w.tolist(), B.tolist())
    assert ok and det.saturated and det.saturation == "clip"
    raw = np.cross(np.diag([2.48e-3, 2.45e-3, 2.17e-3]) @ w, B / np.linalg.norm(B))
    np.testing.assert_allclose(np.abs(m), [0.07, 0.05, 0.02], rtol=1e-6)
    assert np.all(np.sign(m) == np.sign(raw))
    assert np.dot(np.cross(m, B), w) < 0          # still dissipative


@pytest.mark.parametrize("mode", ["bcross", "bdot", "projection"])
def test_zero_field_gives_no_command(mode):
    det = Detumbler([2e-3, 2e-3, 2e-3], 0.07, mode=mode)
    ok, m = _cmd(det, [0.1, 0.0, 0.0], [0.0, 0.0, 0.0], dt=1.0)
    assert not ok and np.all(m == 0.0)
    ok, m = _cmd(det, [0.1, 0.0, 0.0], [0.3, 0.2, 0.0], dt=1.0)     # below min_field_uT
    assert not ok and np.all(m == 0.0)


def _spin_field(w_body, b0, t):
    """Unit field in the body after t s of a constant body rate w_body in a fixed inertial field
    (b_B(t) = R(t)^T b_N, R(t) = exp([w] t)): Rodrigues about w by -|w| t."""
    w_body = np.asarray(w_body, float)
    wn = np.linalg.norm(w_body)
    if wn == 0:
        return np.asarray(b0, float)
    k = w_body / wn
    th = -wn * t
    v = np.asarray(b0, float)
    return v * math.cos(th) + np.cross(k, v) * math.sin(th) + k * np.dot(k, v) * (1 - math.cos(th))


def test_bdot_filter_keeps_the_dissipative_direction_and_removes_magnetometer_noise():
    """A slow pure spin (1 deg/s about z, field along x): the filtered B-dot dipole lies within a
    few degrees of the B-cross one (fixed lag angle) and its torque opposes the rate; with the
    craft at rest and 0.3 uT noise on 25 uT, the filtered field rate is several times below the
    raw one-sample difference (~1 deg/s)."""
    rng = np.random.default_rng(5)
    det = Detumbler([2e-3, 2e-3, 2e-3], 1e3, mode="bdot", gain=1e-5)
    w = np.array([0.0, 0.0, math.radians(1.0)])
    b0 = np.array([1.0, 0.0, 0.0])
    for k in range(200):
        b = _spin_field(w, b0, float(k))
        ok, m = _cmd(det, None, (25.0 * b).tolist(), dt=1.0)
    b = _spin_field(w, b0, 199.0)
    m_bx = 1e-5 / 25e-6 * np.cross(w, b)
    cosang = np.dot(m, m_bx) / np.linalg.norm(m) / np.linalg.norm(m_bx)
    assert cosang > math.cos(math.radians(0.3 * 180 / math.pi + 3)), math.degrees(math.acos(cosang))
    assert np.dot(np.cross(m, 25e-6 * b), w) < 0
    assert np.linalg.norm(m) == pytest.approx(np.linalg.norm(m_bx), rel=0.05)
    det2 = Detumbler([2e-3, 2e-3, 2e-3], 1e3, mode="bdot", gain=1e-5)
    rates = []
    for k in range(600):
        B = 25.0 * b0 + 0.3 * rng.standard_normal(3)
        _cmd(det2, None, B.tolist(), dt=1.0)
        if k > 100:
            rates.append(det2.bdot_rate())
    raw = math.sqrt(2) * 0.3 / 25.0 * math.sqrt(2)       # ~ |difference of two noisy unit vectors|, rad/s
    assert np.mean(rates) < raw / 4, (np.mean(rates), raw)


def _feed_tracker(tr, w, beta, b0, n, dt=1.0, rng=None, noise=0.0):
    for k in range(n):
        b = _spin_field(w, b0, k * dt)
        B = 30.0 * b + (noise * rng.standard_normal(3) if noise else 0.0)
        g = np.asarray(w) + np.asarray(beta)
        tr.add(unp.array(B.tolist()), unp.array(g.tolist()), int(k * dt * 1e9))


def test_bias_tracker_recovers_the_bias_of_a_fast_oblique_spin():
    """Gyro = w + beta with a 9 deg/s bias, 20 deg/s spin 60 deg off the field: after 200 s at 1 Hz
    the fading-memory estimate gives the bias to 0.1 deg/s and the true rate (about B too)."""
    rng = np.random.default_rng(2)
    w = math.radians(20.0) * np.array([math.sin(math.radians(60)), 0.0, math.cos(math.radians(60))])
    beta = np.radians([5.0, -6.0, 4.5])
    tr = BiasTracker(300.0)
    _feed_tracker(tr, w, beta, [0.0, 0.0, 1.0], 200, rng=rng, noise=0.05)
    assert tr.valid
    np.testing.assert_allclose(np.degrees(tr.beta), np.degrees(beta), atol=0.1)
    assert tr.rate_deg_s == pytest.approx(20.0, abs=0.1)


def test_bias_tracker_gives_nothing_for_a_spin_about_the_field_line():
    """Spin about B: the field does not move in the body, so the rate about B (and the bias
    along B) is unobservable: no estimate, hence no DETUMBLE exit from it."""
    tr = BiasTracker(300.0)
    _feed_tracker(tr, [0.0, 0.0, math.radians(20.0)], np.radians([1.0, 2.0, 3.0]), [0.0, 0.0, 1.0], 200)
    assert not tr.valid and tr.rate_deg_s < 0


DRV_DB = 0.0068          # A m^2: the PyCubed coils below the DRV8830's VSET 6 drive nothing


def _drv_dead_band(m):
    return np.where(np.abs(m) < DRV_DB * (1.0 - 1e-6), 0.0, m)


@pytest.mark.parametrize("mode", ["bcross", "projection"])
def test_dead_band_modulator_keeps_detumbling_where_the_driver_would_drive_nothing(mode):
    """A 1U at 4 deg/s through coils with the DRV8830 dead band: the law's dipole soon falls below
    it (B-cross at the Avanzini-Giulietti gain; the projection law while h lies near B), so without
    the modulator the body coasts; with it (deadband_Am2 = the dead band) the demand arrives as
    pulses, every one of them outside the dead band, and the rate keeps falling."""
    rng = np.random.default_rng(5)
    J = np.array([2.48e-3, 2.45e-3, 2.17e-3])
    m_max = [0.07, 0.07, 0.07]
    w0 = rng.standard_normal(3)
    w0 *= math.radians(4.0) / np.linalg.norm(w0)
    q0 = rng.standard_normal(4)
    q0 /= np.linalg.norm(q0)
    final = {}
    for db in (0.0, DRV_DB):
        det = Detumbler(unp.array(J.tolist()), unp.array(m_max), mode=mode, deadband_Am2=db)
        seen = {"inside": 0, "pulses": 0}

        def check(w, B, m, tau, ok, db=db, seen=seen):
            if db > 0.0:
                seen["inside"] += int(np.sum((np.abs(m) > 0.0) & (np.abs(m) < db)))
                seen["pulses"] += int(np.sum(np.abs(m) >= db))
        hist = simulate(det, J, w0, 1.0, 8000, q0=q0, check=check, plant=_drv_dead_band)
        final[db] = math.degrees(np.mean(hist[-600:]))
        if db > 0.0:
            assert seen["inside"] == 0 and seen["pulses"] > 0
    assert final[DRV_DB] < 0.2, final
    assert final[0.0] > 2.0 * final[DRV_DB], final
