"""Magnetorquer-only pointing (firmware/lib/adcs/pointing.py) on the float64 numpy rigid body and
tilted-dipole field of test_detumble.py, with gravity-gradient torque; perfect state knowledge (the
estimator is not in the loop).  Results, stated honestly:
* 3-axis PD with B-projection (MagPointing) at bandwidth ~ the orbit rate converges from a random
  attitude to < 1 deg within ~5 orbits when nothing but gravity gradient disturbs it, but it is very
  fragile: an uncompensated residual dipole of 3e-5 A m^2 leaves 15-20 deg, 1e-4 A m^2 prevents
  convergence (exploratory runs, not asserted here);
* spin-stabilised Sun pointing (SpinPointing): closed forms of its two stages, saturation, the
  dead-band modulator, and a closed loop with the DRV8830 chain and a 2e-3 A m^2 residual dipole."""
import math

import numpy as np
import pytest

from ulab import numpy as unp

from adcs.pointing import MagPointing, SpinPointing, nadir_target
from test_detumble import dcm, dipole_field_N_T, rk4_rigid

MU = 398600.4418
J1U = np.array([2.2e-3, 2.0e-3, 1.8e-3])
ORBIT_S = 5553.6


def orbit_rv(t, alt=400.0, inc=51.6, raan=0.3, u0=0.0):
    """Same circular orbit as dipole_field_N_T."""
    a = 6378.137 + alt
    n = math.sqrt(MU / a ** 3)
    u = u0 + n * t
    ci, si = math.cos(math.radians(inc)), math.sin(math.radians(inc))
    cO, sO = math.cos(raan), math.sin(raan)
    P = np.array([cO, sO, 0.0])
    Q = np.array([-sO * ci, cO * ci, si])
    return a * (math.cos(u) * P + math.sin(u) * Q), a * n * (-math.sin(u) * P + math.cos(u) * Q)


def _u(v):
    return unp.array([float(x) for x in v])


def _gg(R, r, Jm):
    rB = R.T @ (r / np.linalg.norm(r))
    return 3.0 * MU / np.linalg.norm(r) ** 3 * np.cross(rB, Jm @ rB)


def test_nadir_target_frame():
    r, v = orbit_rv(1234.0)
    q, w = unp.zeros(4), unp.zeros(3)
    assert nadir_target(_u(r), _u(v), q, w)
    R = dcm(np.array(q.tolist(), dtype=float))
    h = np.cross(r, v)
    np.testing.assert_allclose(R @ [0, 0, 1], -r / np.linalg.norm(r), atol=2e-6)
    np.testing.assert_allclose(R @ [0, -1, 0], h / np.linalg.norm(h), atol=2e-6)
    n = np.linalg.norm(h) / np.linalg.norm(r) ** 2
    np.testing.assert_allclose(w.tolist(), [0.0, -n, 0.0], rtol=1e-6, atol=1e-12)
    # the frame's actual rotation rate (finite difference of two targets) equals omega_t
    dt = 1.0
    r2, v2 = orbit_rv(1234.0 + dt)
    q2 = unp.zeros(4)
    nadir_target(_u(r2), _u(v2), q2, unp.zeros(3))
    R2 = dcm(np.array(q2.tolist(), dtype=float))
    dR = R.T @ R2                       # body(t) -> body(t+dt)
    rate = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * dt)
    np.testing.assert_allclose(rate, [0.0, -n, 0.0], atol=3e-6)
    assert not nadir_target(_u([0, 0, 0]), _u(v), q, w)


def test_dipole_realises_projected_pd_torque():
    ctl = MagPointing(J1U.tolist(), 1e3, omega_n_rad_s=0.004, zeta=1.0)
    rng = np.random.default_rng(0)
    out = unp.zeros(3)
    for _ in range(20):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        qt = rng.standard_normal(4)
        qt /= np.linalg.norm(qt)
        w = 0.01 * rng.standard_normal(3)
        wt = 0.001 * rng.standard_normal(3)
        B = 40.0 * rng.standard_normal(3)
        assert ctl.command(_u(q), _u(w), _u(B), _u(qt), _u(wt), out)
        # independent float64 PD: dq = conj(qt) q, e = 2 sign(dq_s) dq_v, tau = -J (kp e + kd (w - Q(dq)^T wt))
        Rq, Rt = dcm(q), dcm(qt)
        Rd = Rt.T @ Rq
        ang = math.degrees(math.acos(np.clip((np.trace(Rd) - 1) / 2, -1, 1)))
        assert math.degrees(ctl.error_rad) == pytest.approx(ang, abs=1e-3)
        s0, x0, y0, z0 = qt
        cq = np.array([s0, -x0, -y0, -z0])
        dq = np.array([cq[0] * q[0] - cq[1:] @ q[1:], *(cq[0] * q[1:] + q[0] * cq[1:] + np.cross(cq[1:], q[1:]))])
        e = 2 * np.sign(dq[0]) * dq[1:]
        tau_des = -J1U * (ctl.kp * e + ctl.kd * (w - Rd.T @ wt))
        b = B / np.linalg.norm(B)
        tau = np.cross(np.array(out.tolist(), dtype=float), B * 1e-6)
        expect = tau_des - b * (b @ tau_des)
        np.testing.assert_allclose(tau, expect, atol=2e-6 * np.linalg.norm(tau_des))
    # on target, at target rate: no dipole
    qt = np.array([0.5, 0.5, -0.5, 0.5])
    assert ctl.command(_u(qt), _u([0.0, 0.0, 0.001]), _u([20, 5, 30]), _u(qt), _u([0.0, 0.0, 0.001]), out)
    assert np.max(np.abs(out.tolist())) < 1e-9 and ctl.error_rad < 1e-3


def test_residual_dipole_feed_forward():
    args = (_u([0.9, 0.1, -0.3, 0.3]), _u([0.001, 0.0, 0.002]), _u([20.0, -5.0, 30.0]),
            _u([1.0, 0.0, 0.0, 0.0]), _u([0.0, 0.0, 0.0]))
    a, b = unp.zeros(3), unp.zeros(3)
    MagPointing(J1U.tolist(), 1.0).command(*args, a)
    MagPointing(J1U.tolist(), 1.0, residual_dipole_Am2=[2e-3, -1e-3, 5e-4]).command(*args, b)
    np.testing.assert_allclose(np.array(a.tolist()) - np.array(b.tolist()), [2e-3, -1e-3, 5e-4], rtol=1e-5)
    with pytest.raises(ValueError, match="residual"):
        MagPointing(J1U.tolist(), 1.0, residual_dipole_Am2=[float("nan"), 0, 0])


def test_saturation_and_bad_input():
    ctl = MagPointing(J1U.tolist(), [0.05, 0.02, 0.05], omega_n_rad_s=0.05)
    out = unp.zeros(3)
    qt = [1.0, 0.0, 0.0, 0.0]
    q = [0.0, 1.0, 0.0, 0.0]
    assert ctl.command(_u(q), _u([0.3, -0.2, 0.1]), _u([1.0, 2.0, 3.0]), _u(qt), _u([0, 0, 0]), out)
    m = np.abs(np.array(out.tolist()))
    assert ctl.saturated and np.all(m <= np.array([0.05, 0.02, 0.05]) * (1 + 1e-6))
    assert not ctl.command(_u(q), _u([float("nan"), 0, 0]), _u([20, 0, 0]), _u(qt), _u([0, 0, 0]), out)
    assert out.tolist() == [0.0, 0.0, 0.0]
    assert not ctl.command(_u(q), _u([0, 0, 0]), _u([0, 0, 0]), _u(qt), _u([0, 0, 0]), out)
    sp = SpinPointing(J1U.tolist(), 0.1)
    assert sp.axis == [1.0, 0.0, 0.0]          # major axis by default
    assert not sp.command(_u([0, 0, 0]), _u([20, 0, 0]), _u([0, 0, 0]), out)
    with pytest.raises(ValueError, match="inertia"):
        MagPointing([1e-3, 0.0, 1e-3], 0.1)
    with pytest.raises(ValueError, match="m_max"):
        SpinPointing(J1U.tolist(), -0.1)


def _fly(ctl_step, q, w, orbits, dt, rdip_B=None):
    Jm = np.diag(J1U)
    Ji = np.linalg.inv(Jm)
    steps = int(orbits * ORBIT_S / dt)
    err = np.empty(steps)
    for k in range(steps):
        t = k * dt
        r, v = orbit_rv(t)
        R = dcm(q)
        B_T = R.T @ dipole_field_N_T(t)
        m, e = ctl_step(t, q, w, B_T, r, v, R)
        err[k] = e
        if rdip_B is not None:
            m = m + rdip_B
        tau = np.cross(m, B_T) + _gg(R, r, Jm)
        q, w = rk4_rigid(q, w, Jm, Ji, tau, dt)
    per = int(ORBIT_S / dt)
    return err.reshape(-1, per) if steps % per == 0 else err[: steps // per * per].reshape(-1, per), w


def test_nadir_pd_converges_in_ideal_conditions():
    """Random attitude, 0.5 deg/s; only gravity gradient; perfect knowledge; control and RK4 at 4 s."""
    rng = np.random.default_rng(2)
    ctl = MagPointing(J1U.tolist(), 0.1)            # defaults: omega_n = 1e-3 rad/s, zeta = 2
    bufs = [unp.zeros(k) for k in (4, 3, 3, 4, 3, 3, 3, 3)]
    qb, wb, Bb, qt, wt, rb, vb, m = bufs

    def step(t, q, w, B_T, r, v, R):
        for i in range(4):
            qb[i] = q[i]
        for i in range(3):
            wb[i], Bb[i], rb[i], vb[i] = w[i], B_T[i] * 1e6, r[i], v[i]
        nadir_target(rb, vb, qt, wt)
        ctl.command(qb, wb, Bb, qt, wt, m)
        return np.array(m.tolist(), dtype=float), math.degrees(ctl.error_rad)

    q0 = rng.standard_normal(4)
    q0 /= np.linalg.norm(q0)
    err, _w = _fly(step, q0, np.radians(0.5) * rng.standard_normal(3), 5, 4.0)
    med = np.median(err, axis=1)
    p90 = np.percentile(err, 90, axis=1)
    assert med[0] > 20.0                      # it really started far off
    assert med[-1] < 3.0 and p90[-1] < 6.0, (med, p90)


# -- SpinPointing (spin-stabilised Sun pointing, hybrid Lyapunov after Fisch & Manchester) --------

JZ = [2.48e-3, 2.45e-3, 2.17e-3]


def _spin(**kw):
    args = dict(spin_axis=[0.0, 0.0, 1.0], spin_rate_rad_s=0.1, k_sun=0.02, k_nut=0.05, k_spin=0.05)
    args.update(kw)
    return SpinPointing(JZ, 0.07, **args)


def _rz(ang):
    c, s = math.cos(ang), math.sin(ang)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _cmd(ctl, w, B, s):
    out = unp.zeros(3)
    ok = ctl.command(_u(w), _u(B), None if s is None else _u(s), out)
    return ok, np.array(out.tolist(), dtype=float)


def test_pure_spin_at_the_sun_needs_no_dipole():
    """Closed form: spinning at w_s about a = s, no products of inertia: h = h_s, e_s = 0, no
    nutation, omega x h = 0 -> zero dipole, and the law is in its Sun stage."""
    ctl = _spin()
    ok, m = _cmd(ctl, [0.0, 0.0, 0.1], [20.0, -5.0, 30.0], [0.0, 0.0, 1.0])
    assert ok and ctl.stage == 2
    assert np.max(np.abs(m)) < 1e-8          # float32 rounding of the 0.1 rad/s input only
    assert ctl.error_rad == pytest.approx(0.0, abs=1e-6) and ctl.nutation_rad == pytest.approx(0.0, abs=1e-9)


def test_sun_stage_torque_is_the_projected_steering_torque():
    """Known field: for a pure spin about a with the Sun 20 deg off, the realised torque m x B equals
    (I - b b^T) tau_des with tau_des = k_sun |h| e_s + k_nut J W_perp, e_s = u - (u.h^) h^,
    u = J s / |J s|, W = k_sun (h^ x e_s) (the rate the steering turns h^ at, which the body axis
    must follow; computed here independently), so it turns h toward the Sun."""
    ctl = _spin()
    Jm = np.diag(JZ)
    w = np.array([0.0, 0.0, 0.1])
    th = math.radians(20.0)
    s = np.array([math.sin(th) * math.cos(0.4), math.sin(th) * math.sin(0.4), math.cos(th)])
    rng = np.random.default_rng(3)
    for _ in range(10):
        B = rng.standard_normal(3)
        B *= 50.0 / np.linalg.norm(B)                          # 50 uT: unsaturated
        ok, m = _cmd(ctl, w, B, s)
        assert ok and ctl.stage == 2 and not ctl.saturated
        h = Jm @ w
        u = Jm @ s / np.linalg.norm(Jm @ s)
        hh = h / np.linalg.norm(h)
        es = u - (u @ hh) * hh
        W = 0.02 * np.cross(hh, es)
        W[2] = 0.0                                             # across a = +Z
        tau_des = 0.02 * np.linalg.norm(h) * es + 0.05 * Jm @ W
        b = B / np.linalg.norm(B)
        np.testing.assert_allclose(np.cross(m, B * 1e-6), tau_des - b * (b @ tau_des), rtol=2e-4,
                                   atol=1e-6 * np.linalg.norm(tau_des))
        assert math.degrees(ctl.error_rad) == pytest.approx(20.0, abs=1e-3)


def test_gyroscopic_feed_forward_survives_the_projection_on_average():
    """Closed form: a pure spin at w_s about a = +Z that is not principal (products of inertia), the
    Sun on a, B fixed in inertial space at 60 deg from a so that it turns round a in the body.  Only
    the gyroscopic torque w x J w is asked for; realised only across B, its spin average must still
    be w x J w (the law divides its part across a by the spin-averaged loss 1 - sin^2(b, a) / 2)."""
    P = [2.0e-5, -1.5e-5, 3.0e-5]
    ctl = _spin(products=P)
    Jm = np.array([[JZ[0], P[0], P[1]], [P[0], JZ[1], P[2]], [P[1], P[2], JZ[2]]])
    w = np.array([0.0, 0.0, 0.1])
    want = np.cross(w, Jm @ w)
    BN = 40.0 * np.array([math.sin(math.radians(60.0)), 0.0, math.cos(math.radians(60.0))])
    n = 360
    got = np.zeros(3)
    for k in range(n):
        B = _rz(2.0 * math.pi * k / n).T @ BN              # the field as the spinning body sees it
        ok, m = _cmd(ctl, w, B, [0.0, 0.0, 1.0])
        assert ok and ctl.stage == 2
        got += np.cross(m, B * 1e-6) / n
    np.testing.assert_allclose(got, want, atol=2e-3 * np.linalg.norm(want))
    # without the correction only (1 - sin^2(60 deg) / 2) = 5/8 of it would arrive
    assert abs(np.linalg.norm(got) / np.linalg.norm(want) - 1.0) < 0.01


def test_spin_up_stage_and_hysteresis():
    """From rest: stage 1, tau_des = -k_spin (J omega - w_s J a), realised across B; it stays in
    stage 1 until |h - h_s| < 0.15 |h_s|, and is sent back past 0.5."""
    ctl = _spin(k_spin=0.005)                                  # unsaturated here
    B = np.array([30.0, 10.0, -20.0])
    ok, m = _cmd(ctl, [0.0, 0.0, 0.0], B, [0.0, 0.0, 1.0])
    assert ok and ctl.stage == 1 and not ctl.saturated
    tau_des = -0.005 * (0.0 - 0.1 * np.array([0.0, 0.0, JZ[2]]))
    b = B / np.linalg.norm(B)
    np.testing.assert_allclose(np.cross(m, B * 1e-6), tau_des - b * (b @ tau_des), rtol=1e-4)
    _cmd(ctl, [0.0, 0.0, 0.08], B, [0.0, 0.0, 1.0])          # 20 % slow: still stage 1
    assert ctl.stage == 1
    _cmd(ctl, [0.0, 0.0, 0.09], B, [0.0, 0.0, 1.0])          # 10 %: Sun stage
    assert ctl.stage == 2
    _cmd(ctl, [0.0, 0.0, 0.06], B, [0.0, 0.0, 1.0])          # 40 %: hysteresis keeps stage 2
    assert ctl.stage == 2
    _cmd(ctl, [0.0, 0.0, 0.04], B, [0.0, 0.0, 1.0])          # 60 %: back to stage 1
    assert ctl.stage == 1
    ctl.reset()
    assert ctl.stage == 1
    # no attitude (eclipse, sigma too large): the spin law alone, whatever the stage
    ok, m = _cmd(ctl, [0.0, 0.0, 0.1], B, None)
    assert ok and math.isnan(ctl.error_rad) and np.max(np.abs(m)) < 1e-6        # float32 rounding only


def test_saturation_keeps_the_direction_within_per_axis_limits():
    ctl = SpinPointing(JZ, [0.05, 0.02, 0.05], spin_axis=[0, 0, 1], spin_rate_rad_s=0.5, k_spin=1.0)
    free = SpinPointing(JZ, [1e3, 1e3, 1e3], spin_axis=[0, 0, 1], spin_rate_rad_s=0.5, k_spin=1.0)
    B = [3.0, -12.0, 25.0]
    ok, m = _cmd(ctl, [0.0, 0.0, 0.0], B, [0.0, 0.0, 1.0])
    _, m_free = _cmd(free, [0.0, 0.0, 0.0], B, [0.0, 0.0, 1.0])
    assert ok and ctl.saturated and not free.saturated
    assert np.all(np.abs(m) <= np.array([0.05, 0.02, 0.05]) * (1 + 1e-6))
    assert np.max(np.abs(m) / np.array([0.05, 0.02, 0.05])) == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(m / np.linalg.norm(m), m_free / np.linalg.norm(m_free), atol=1e-6)


def test_dead_band_modulator_delivers_the_mean_dipole():
    """DRV8830 dead band 0.0068 A m^2 on a spinning body (0.1 rad/s about +Z, 1 s cycles; B and the
    Sun fixed in inertial space, so they turn in the body): the continuous command, fixed in inertial
    space, is inside the band on every axis, yet the modulated pulses (each at or above the band)
    deliver the same mean dipole in inertial space; without the modulator nothing would arrive."""
    wz = 0.1
    BN = np.array([0.0, 30.0, 20.0])
    sN = np.array([math.sin(0.02), 0.0, math.cos(0.02)])
    for leak, tol in ((1.0, 0.0068 * 2 / 300), (0.95, None)):
        ctl = _spin(deadband_Am2=0.0068, leak=leak)
        ref = _spin()
        cont, mod = [], []
        for k in range(300):
            R = _rz(wz * k)                                    # body -> inertial
            B, s = R.T @ BN, R.T @ sN
            cont.append(R @ _cmd(ref, [0.0, 0.0, wz], B, s)[1])
            m = _cmd(ctl, [0.0, 0.0, wz], B, s)[1]
            mod.append(R @ m)
            assert np.all((np.abs(m) == 0.0) | (np.abs(m) >= 0.0068 - 1e-9))
        cont, mod = np.array(cont), np.array(mod)
        assert np.max(np.abs(cont)) < 0.0068                  # the continuous command is inside the band
        assert np.max(np.abs(cont - cont.mean(axis=0))) < 0.05 * np.linalg.norm(cont.mean(axis=0))
        want = cont.mean(axis=0)
        got = mod.mean(axis=0)
        if tol is not None:                                   # no leak: exact up to one pulse over the run
            np.testing.assert_allclose(got, want, atol=tol)
        else:                                                 # the leak forgets some demand, never turns it
            assert got @ want / np.linalg.norm(got) / np.linalg.norm(want) > 0.99
            assert 0.7 < np.linalg.norm(got) / np.linalg.norm(want) < 1.05


def test_spin_bad_input():
    ctl = _spin()
    assert not _cmd(ctl, [float("nan"), 0, 0], [20, 0, 0], [0, 0, 1])[0]
    assert not _cmd(ctl, [0, 0, 0.1], [0.1, 0, 0], [0, 0, 1])[0]          # field too weak
    assert not _cmd(ctl, [0, 0, 0.1], [20, 0, 0], [0, 0, 0])[0]
    with pytest.raises(ValueError, match="products"):
        SpinPointing(JZ, 0.07, products=[0.0, 2e-3, 0.0])
    with pytest.raises(ValueError, match="dead"):
        SpinPointing(JZ, 0.07, deadband_Am2=0.1)


def test_spin_sun_pointing_closed_loop_with_residual_dipole():
    """Closed loop (float64 rigid body with products of inertia, tilted-dipole field, gravity
    gradient, DRV8830 steps and dead band, 0.1 s coils-off window, 1 Hz control with gyro noise):
    from 40 deg off and at rest, a 2e-3 A m^2 uncompensated residual dipole; the body +Z axis
    holds within ~1 deg of the Sun over the second half of 1.2 orbits (0.66 deg mean, 1.53 deg p95
    with this law; the law before issue 14's second pass gave 1.24 / 2.52 and fails the bound)."""
    from sim.sensors import CoilSet
    rng = np.random.default_rng(4)
    Jm = np.array([[2.48e-3, 2.0e-5, -1.5e-5], [2.0e-5, 2.45e-3, 3.0e-5], [-1.5e-5, 3.0e-5, 2.17e-3]])
    Ji = np.linalg.inv(Jm)
    ctl = SpinPointing(JZ, 0.07, spin_axis=[0, 0, 1], spin_rate_rad_s=0.1, k_sun=0.02, k_nut=0.05,
                       k_spin=0.05, deadband_Am2=0.0068, products=[2.0e-5, -1.5e-5, 3.0e-5])
    coils = CoilSet({"turns": [100.0] * 3, "area_m2": [0.0064] * 3, "resistance_ohm": [45.0] * 3,
                     "driver": "drv8830", "leak_uT_per_Am2": [0.0] * 3})
    sN = np.array([0.3, 0.9, 0.3])
    sN /= np.linalg.norm(sN)
    # start with +Z 40 deg from the Sun
    ax = np.cross([0.0, 0.0, 1.0], sN)
    ax /= np.linalg.norm(ax)
    ang = math.acos(sN[2]) - math.radians(40.0)
    q = np.array([math.cos(ang / 2), *(math.sin(ang / 2) * ax)])
    w = np.zeros(3)
    rdip = 2e-3 * np.array([0.6, -0.48, 0.64])
    wb, Bb, sb, m = (unp.zeros(3) for _ in range(4))
    n = int(1.2 * ORBIT_S)
    err = np.empty(n)
    for k in range(n):
        t = float(k)
        R = dcm(q)
        BN = dipole_field_N_T(t)
        r, _v = orbit_rv(t)
        sB = R.T @ sN
        wm = w + 2.73e-4 * rng.standard_normal(3)
        Bm = (R.T @ BN) * 1e6 + 0.3 * rng.standard_normal(3)
        for i in range(3):
            wb[i], Bb[i], sb[i] = float(wm[i]), float(Bm[i]), float(sB[i])
        ctl.command(wb, Bb, sb, m)
        mt = coils.command(np.array(m.tolist(), dtype=float))
        err[k] = math.degrees(math.acos(np.clip((R @ [0.0, 0.0, 1.0]) @ sN, -1.0, 1.0)))
        for h, on in ((0.1, False), (0.45, True), (0.45, True)):
            Rj = dcm(q)
            tau = np.cross(rdip + (mt if on else 0.0), Rj.T @ BN) + _gg(Rj, r, Jm)
            q, w = rk4_rigid(q, w, Jm, Ji, tau, h)
    assert err[0] == pytest.approx(40.0, abs=0.1)
    last = err[int(0.6 * ORBIT_S):]
    assert np.mean(last) < 1.0 and np.percentile(last, 95) < 2.0, (np.mean(last), np.percentile(last, 95))
    assert 4.0 < math.degrees(np.linalg.norm(w)) < 7.0          # spinning at about w_s (5.7 deg/s)


def test_config_rejects_a_rate_guard_below_the_spin():
    from adcs import config
    c = config.Config({"pointing_max_rate_deg_s": 3.0, "cal_path": ""})
    config.cross_check(c)                      # as config.load() does on the board
    assert any("pointing_max_rate_deg_s" in e for e in c.errors), c.errors
    assert c.pointing_max_rate_deg_s > c.pointing_spin_deg_s
    c = config.Config({"pointing_law": "wobble", "cal_path": ""})
    config.cross_check(c)
    assert any("pointing_law" in e for e in c.errors) and c.pointing_law == "spin"
