"""The flight's discrete non-monotonic DETUMBLE law and its field prediction
(firmware/lib/adcs/detumble.py: "dnm", dnm_m1, FieldPredictor; Willis et al. 2024): the closed-form
solve against the cost it minimises (numpy least squares), closed-form cases (no prediction is
the projection law, a still field, momentum along the field pushed off it towards the future
field), the prediction from model vectors and a TRIAD attitude through sunlight and shadow, bad
input, and a closed loop on the test-side rigid body of tests/firmware/test_detumble.py."""
import math

import numpy as np
import pytest

from ulab import numpy as unp

from adcs import quat, triad
from adcs.detumble import DNM_ALPHA, DNM_K, DNM_T_S, PRED_SPAN_S, Detumbler, FieldPredictor, dnm_m1
from tests.firmware.test_detumble import DRV_DB, _drv_dead_band, dcm, dipole_field_N_T, rk4_rigid


def _hat(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _cmd(det, w, B, ob=None):
    out = unp.zeros(3)
    ok = det.command(unp.array(w), unp.array(B), out, 1.0, None if ob is None else unp.array(ob))
    return ok, np.array(out.tolist(), dtype=float)


def test_dnm_m1_is_the_two_step_least_squares_of_willis_2024():
    """min |m1|^2 + |m2|^2 + |b1 x m1 - h|^2 + alpha |b1 x m1 + b2 x m2 - h|^2, stacked as one
    linear least-squares problem and solved by numpy, against the closed form (b2 along b1 too)."""
    rng = np.random.default_rng(11)
    sa = math.sqrt(DNM_ALPHA)
    Z = np.zeros((3, 3))
    for k in range(25):
        b1 = rng.standard_normal(3)
        b1 /= np.linalg.norm(b1)
        b2 = b1 * rng.uniform(0.5, 1.5) if k == 0 else b1 + rng.uniform(0.0, 1.5) * rng.standard_normal(3)
        h = rng.standard_normal(3) * 10 ** rng.uniform(-5, -2)
        M = np.block([[np.eye(3), Z], [Z, np.eye(3)], [_hat(b1), Z], [sa * _hat(b1), sa * _hat(b2)]])
        y = np.concatenate([np.zeros(6), h, sa * h])
        want = np.linalg.lstsq(M, y, rcond=None)[0][:3]
        got = dnm_m1(*b1, *b2, *h, [0.0, 0.0, 0.0])
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.linalg.norm(h))


def test_dnm_without_a_prediction_is_the_projection_law():
    rng = np.random.default_rng(5)
    J = [2.48e-3, 2.45e-3, 2.17e-3]
    a = Detumbler(J, [0.07, 0.05, 0.02], mode="dnm")
    b = Detumbler(J, [0.07, 0.05, 0.02], mode="projection")
    assert a.saturation == "clip"
    for _ in range(10):
        w, B = rng.standard_normal(3) * 0.3, rng.standard_normal(3) * 30.0
        np.testing.assert_array_equal(_cmd(a, w.tolist(), B.tolist())[1], _cmd(b, w.tolist(), B.tolist())[1])
        # a non-finite prediction is no prediction
        np.testing.assert_array_equal(_cmd(a, w.tolist(), B.tolist(), [float("nan"), 0.0, 0.0])[1],
                                      _cmd(b, w.tolist(), B.tolist())[1])


def test_dnm_in_a_still_field_removes_the_momentum_across_it_at_the_coil_limit():
    """dB_orb/dt = 0: every axis at its limit with the sign of h x b, the largest d|h|/dt the coils
    allow; a spin about B gets no command."""
    J = [2.48e-3, 2.45e-3, 2.17e-3]
    det = Detumbler(J, [0.07, 0.05, 0.02], mode="dnm")
    ok, m = _cmd(det, [0.1, 0.05, 0.0], [0.0, 0.0, 30.0], [0.0, 0.0, 0.0])
    assert ok and det.saturated
    h = np.diag(J) @ [0.1, 0.05, 0.0]
    tau = np.cross(m, [0.0, 0.0, 30e-6])
    hxB = np.cross(h, [0.0, 0.0, 30e-6])
    assert np.dot(tau, h) == pytest.approx(-(0.07 * abs(hxB[0]) + 0.05 * abs(hxB[1])), rel=1e-6)
    ok, m = _cmd(det, [0.0, 0.0, 0.1], [0.0, 0.0, 30.0], [0.0, 0.0, 0.0])
    assert ok and np.max(np.abs(m)) < 1e-9


def test_dnm_pushes_momentum_along_the_field_away_from_the_future_field():
    """h along B now (the projection law gives no torque), the field 10 min ahead tilted 60 deg
    towards +x: the law torques h towards -x, across the present field and against h's part along
    the future field (the non-monotonic step); unsaturated it is tanh(K m1) of the solve."""
    J = [2e-3, 2e-3, 2e-3]
    b2 = np.array([math.sin(math.radians(60)), 0.0, math.cos(math.radians(60))])
    ob = 30.0 * (b2 / math.cos(math.radians(60)) - [0.0, 0.0, 1.0]) / DNM_T_S
    det = Detumbler(J, [1e3] * 3, mode="dnm")
    ok, m = _cmd(det, [0.0, 0.0, 0.02], [0.0, 0.0, 30.0], ob.tolist())
    tau = np.cross(m, [0.0, 0.0, 30e-6])
    assert ok and tau[0] < 0.0 and abs(tau[2]) < 1e-15 and abs(tau[1]) < 1e-6 * abs(tau[0])
    assert np.dot(tau, b2) < 0.0
    m1 = dnm_m1(0.0, 0.0, 1.0, *(np.array([0.0, 0.0, 1.0]) + DNM_T_S * ob / 30.0), 0.0, 0.0, 4e-5, [0.0] * 3)
    np.testing.assert_allclose(m, np.tanh(DNM_K * np.array(m1)), rtol=1e-6, atol=1e-12)
    assert _cmd(Detumbler(J, [1e3] * 3, mode="projection"), [0.0, 0.0, 0.02], [0.0, 0.0, 30.0])[1].max() < 1e-9


def _rot(w, t):
    # inertial -> body for a body turning at the constant body rate w for t seconds
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(-np.asarray(w, float) * t).as_matrix()


def _model_field(t):
    n2 = 2.0 * 2.0 * math.pi / 5520.0
    return (35.0 * np.array([math.cos(n2 * t), math.sin(n2 * t), 0.4]),
            35.0 * n2 * np.array([-math.sin(n2 * t), math.cos(n2 * t), 0.0]))


def _feed(fp, t, w, R0, s_eci, sunlit):
    R = _rot(w, t) @ R0
    B, _ = _model_field(t)
    sun = unp.array((R @ s_eci).tolist()) if sunlit else None
    return R, fp.update(int(round(t * 1e9)), unp.array(list(w)), unp.array((R @ B).tolist()), sun,
                        unp.array(B.tolist()), unp.array(s_eci.tolist()))


def test_field_predictor_gives_the_model_rate_in_body_axes_through_light_and_shadow():
    """Exact body vectors of a spinning body: once a span has passed, the prediction is R_bn times
    the model field's rate over the last span (its midpoint's rate to < 1 %), by TRIAD when sunlit
    and by the gyro-carried attitude in shadow, for 300 s after the last TRIAD, then None."""
    s_eci = np.array([0.3, -0.5, 0.81])
    s_eci /= np.linalg.norm(s_eci)
    w = np.array([0.02, -0.05, 0.08])
    R0 = _rot([1.0, 2.0, -0.5], 0.7)
    fp = FieldPredictor(triad, quat)
    seen = 0
    for k in range(800):
        t = float(k)
        R, ob = _feed(fp, t, w, R0, s_eci, sunlit=k < 200)
        if k < PRED_SPAN_S:
            assert ob is None
        elif k <= 499:
            span_start = PRED_SPAN_S * math.floor(t / PRED_SPAN_S)
            want = R @ _model_field(span_start - PRED_SPAN_S / 2.0)[1]
            assert ob is not None, k
            np.testing.assert_allclose(np.array(ob.tolist()), want, rtol=0, atol=0.01 * np.linalg.norm(want))
            seen += 1
        else:
            assert ob is None, k
    assert seen == 440 and fp.n_fix == 200


def test_field_predictor_makes_no_triad_along_the_field_and_survives_bad_input():
    fp = FieldPredictor(triad, quat)
    B, _ = _model_field(0.0)
    b = unp.array(B.tolist())
    s = unp.array((B / np.linalg.norm(B)).tolist())
    for k in range(100):
        assert fp.update(k * 1000000000, unp.zeros(3), b, s, b, s) is None
    assert fp.n_fix == 0 and not fp.have_q
    s_eci = unp.array([0.0, 0.0, 1.0])
    for k in range(100, 200):
        fp.update(k * 1000000000, unp.zeros(3), b, s_eci, b, s_eci)
    assert fp.have_q and fp.n_fix == 100
    nan = unp.array([float("nan")] * 3)
    fp.update(200 * 1000000000, nan, b, None, b, s_eci)          # a non-finite rate: not carried
    assert fp.update(201 * 1000000000, unp.zeros(3), b, None, None, None) is None   # no position
    fp.update(5000 * 1000000000, unp.zeros(3), b, None, b, s_eci)  # a gap > 10 s drops the attitude
    assert not fp.have_q
    fp.reset()
    assert not fp.have_q and not fp.have_rate


def test_dnm_with_the_models_rate_detumbles_a_1u_from_30_deg_s_through_the_dead_band():
    """Closed loop on the test-side rigid body (float64, dipole field on a 51.6 deg orbit, the
    DRV8830 dead band in the plant) with the test model's exact field rate as the prediction:
    below 1 deg/s within 8,000 s, no slower than the projection law on the same tumble, and no
    command inside the dead band."""
    J = np.diag([2.48e-3, 2.45e-3, 2.17e-3])
    w0 = np.radians(30.0) * np.array([0.6, -0.64, 0.48])
    res = {mode: _loop(Detumbler(np.diag(J).tolist(), [0.07, 0.05, 0.02], mode=mode, deadband_Am2=DRV_DB), J, w0)
           for mode in ("projection", "dnm")}
    assert res["dnm"][0] < 1.0 and res["dnm"][1] < 8000.0, res
    assert res["dnm"][1] <= res["projection"][1], res


def _loop(det, J, w0, dt=1.0, steps=8000):
    # tests/firmware/test_detumble.simulate's loop, with the body-frame field rate of the
    # test-side model as the prediction for "dnm" -> (final deg/s, time it went below 1 deg/s)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    w = np.array(w0, float)
    Jinv = np.linalg.inv(J)
    t_below = None
    out = unp.zeros(3)
    for k in range(steps):
        t = k * dt
        C = dcm(q)                                   # body -> inertial
        BN = dipole_field_N_T(t)
        ob = None
        if det.mode == "dnm":
            dBN = (dipole_field_N_T(t + 1.0) - dipole_field_N_T(t - 1.0)) / 2.0 * 1e6
            ob = unp.array((C.T @ dBN).tolist())
        det.command(unp.array(w.tolist()), unp.array((C.T @ BN * 1e6).tolist()), out, dt, ob)
        mc = np.array(out.tolist())
        assert np.all((mc == 0.0) | (np.abs(mc) >= DRV_DB * (1.0 - 1e-6))), (k, mc)
        tau = np.cross(_drv_dead_band(mc), C.T @ BN)
        q, w = rk4_rigid(q, w, J, Jinv, tau, dt)
        if math.degrees(np.linalg.norm(w)) >= 1.0:
            t_below = None
        elif t_below is None:
            t_below = t
    return math.degrees(np.linalg.norm(w)), t_below if t_below is not None else float("inf")
