"""The discrete non-monotonic detumbling law of the detumble-mc study (ground/dnm_law.py; Willis
et al. 2024): its solve against the cost it minimises, closed-form cases (a still field, momentum
along the field with the field about to turn), its orbital-field-rate estimate through a fast spin,
and a closed loop on the test-side rigid body of tests/firmware/test_detumble.py."""
import math

import numpy as np
import pytest

from boards.twin import shimpath

shimpath.activate()

from ground.dnm_law import ALPHA, K, T_S, DnmLaw, dnm_solve  # noqa: E402
from tests.firmware.test_detumble import (DRV_DB, _drv_dead_band, _spin_field, mean_motion_rad_s,  # noqa: E402
                                          simulate)


def _hat(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _cmd(law, w, B, dt=1.0, ob=None):
    out = [0.0] * 3
    ok = law.command(w, B, out, dt, bdot_orb=ob)
    return ok, np.array(out)


def test_solve_is_the_two_step_least_squares_of_willis_2024():
    """dnm_solve against the cost itself, stacked as one linear least-squares problem:
    min |m1|^2 + |m2|^2 + |b1 x m1 - h|^2 + alpha |b1 x m1 + b2 x m2 - h|^2 (numpy lstsq)."""
    rng = np.random.default_rng(7)
    sa = math.sqrt(ALPHA)
    for _ in range(20):
        b1 = rng.standard_normal(3)
        b1 /= np.linalg.norm(b1)
        b2 = b1 + rng.uniform(0.0, 1.5) * rng.standard_normal(3)
        h = rng.standard_normal(3) * 10 ** rng.uniform(-5, -2)
        Z = np.zeros((3, 3))
        M = np.block([[np.eye(3), Z], [Z, np.eye(3)], [_hat(b1), Z], [sa * _hat(b1), sa * _hat(b2)]])
        y = np.concatenate([np.zeros(6), h, sa * h])
        ref = np.linalg.lstsq(M, y, rcond=None)[0][:3]
        out = dnm_solve(b1, b2, h)
        np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-12 * np.linalg.norm(h))


def test_in_a_still_field_the_momentum_across_it_is_removed_at_the_coil_limit():
    """dB_orb/dt = 0: every axis at its limit with the sign of h x b (tanh(K m1) >> m_max), the
    largest d|h|/dt the coils allow; a spin about B gets no command (nothing a torque can do now
    or in 10 min)."""
    J = [2.48e-3, 2.45e-3, 2.17e-3]
    law = DnmLaw(J, [0.07, 0.05, 0.02])
    ok, m = _cmd(law, [0.1, 0.05, 0.0], [0.0, 0.0, 30.0], ob=[0.0] * 3)
    assert ok and law.saturated
    h = np.diag(J) @ [0.1, 0.05, 0.0]
    tau = np.cross(m, [0.0, 0.0, 30e-6])
    hxB = np.cross(h, [0.0, 0.0, 30e-6])
    assert np.dot(tau, h) == pytest.approx(-(0.07 * abs(hxB[0]) + 0.05 * abs(hxB[1])), rel=1e-9)
    ok, m = _cmd(law, [0.0, 0.0, 0.1], [0.0, 0.0, 30.0], ob=[0.0] * 3)
    assert ok and np.max(np.abs(m)) < 1e-9


def test_momentum_along_the_field_is_pushed_away_from_the_future_field():
    """h along B now (B-cross and the projection law give no torque), the field 10 min from now
    tilted 60 deg towards +x: the law torques h towards -x, across the present field (|h| does not
    change to first order) and against h's part along the future field, which the future torque
    (across b2) cannot remove: the non-monotonic step."""
    J = [2e-3, 2e-3, 2e-3]
    b2 = np.array([math.sin(math.radians(60)), 0.0, math.cos(math.radians(60))])
    ob = 30.0 * (b2 / math.cos(math.radians(60)) - [0.0, 0.0, 1.0]) / T_S     # B1 + T dB/dt along b2
    ok, m = _cmd(DnmLaw(J, [1e3] * 3), [0.0, 0.0, 0.02], [0.0, 0.0, 30.0], ob=ob.tolist())
    tau = np.cross(m, [0.0, 0.0, 30e-6])
    assert ok and tau[0] < 0.0 and abs(tau[2]) < 1e-15 and abs(tau[1]) < 1e-9 * abs(tau[0])
    assert np.dot(tau, b2) < 0.0


def test_the_orbital_field_rate_estimate_follows_the_field_through_a_fast_spin():
    """Body spinning at 10 deg/s, the inertial field turning at 2n (0.13 deg/s) about another axis,
    an exact magnetometer with 0.3 uT noise: the estimate (measured change minus the body's
    rotation, filtered over 300 s in inertial space) has the truth's size within 25 % and its
    direction within 40 deg (the first-order filter lags the turning rate by atan(2n tau) = 34 deg)."""
    rng = np.random.default_rng(11)
    law = DnmLaw([2.48e-3, 2.45e-3, 2.17e-3], [0.07, 0.05, 0.02])
    w = math.radians(10.0) * np.array([0.6, 0.0, 0.8])
    wo = 2.0 * mean_motion_rad_s(400.0) * np.array([0.0, 1.0, 0.0])
    B0 = np.array([25.0, 0.0, 10.0])
    out = [0.0] * 3
    ang = []
    for k in range(2500):
        B_I = _spin_field(-wo, B0, float(k))                 # turns by +wo t in inertial space
        B = _spin_field(w, B_I, float(k))                    # in body axes, turned by -w t
        law.command(w.tolist(), (B + 0.3 * rng.standard_normal(3)).tolist(), out, 1.0)
        if k >= 1000:
            truth = _spin_field(w, np.cross(wo, B_I), float(k))
            est = np.array(law.ob)
            assert np.linalg.norm(est) == pytest.approx(np.linalg.norm(truth), rel=0.25)
            ang.append(math.degrees(math.acos(np.dot(est, truth) / np.linalg.norm(est) / np.linalg.norm(truth))))
    assert max(ang) < 40.0 and np.mean(ang) == pytest.approx(34.0, abs=4.0)


def test_a_1u_detumbles_from_30_deg_s_with_the_laws_own_estimate():
    """Closed loop on the test-side dipole field, 1 Hz, the DRV8830 dead band in the plant and the
    modulator in the law: below 1 deg/s within 1.5 h, the torque always across B, the coil limits
    respected, no pulse inside the dead band."""
    rng = np.random.default_rng(4)
    J = np.array([2.48e-3, 2.45e-3, 2.17e-3])
    m_max = [0.07, 0.05, 0.02]
    law = DnmLaw(J.tolist(), m_max, deadband_Am2=DRV_DB)
    w0 = rng.standard_normal(3)
    w0 *= math.radians(30.0) / np.linalg.norm(w0)
    q0 = rng.standard_normal(4)
    q0 /= np.linalg.norm(q0)
    worst = {"over": 0.0, "along": 0.0, "inside": 0}

    def check(w, B, m, tau, ok):
        worst["over"] = max(worst["over"], float(np.max(np.abs(m) / m_max)))
        worst["along"] = max(worst["along"], abs(np.dot(tau, B)) / (np.linalg.norm(B) * max(np.linalg.norm(tau), 1e-30)))
        worst["inside"] += int(np.sum((np.abs(m) > 0.0) & (np.abs(m) < DRV_DB * (1 - 1e-6))))
    hist = simulate(law, J, w0, 1.0, 5400, q0=q0, check=check, plant=_drv_dead_band)
    deg = np.degrees(hist)
    assert deg[-600:].max() < 1.0, deg[-600:].max()
    assert worst["over"] <= 1.0 + 1e-6 and worst["along"] < 1e-6 and worst["inside"] == 0


def test_bad_input_gives_no_command_and_restarts_the_field_rate_filter():
    law = DnmLaw([2e-3, 2e-3, 2e-3], [0.07] * 3)
    out = [9.0] * 3
    for k in range(20):
        law.command([0.0, 0.0, 0.1], [25.0, 0.0, 5.0], out, 1.0)
    assert law.n_ob == 20
    assert not law.command([0.0, 0.0, 0.1], [0.0, 0.0, 0.0], out, 1.0)
    assert law.n_ob == 0 and out == [0.0, 0.0, 0.0]
    out[0] = 5.0
    assert not law.command([float("nan"), 0.0, 0.1], [25.0, 0.0, 5.0], out, 1.0) and out == [0.0] * 3
    assert not law.command(None, [25.0, 0.0, 5.0], out, 1.0)
    assert law.command([0.0, 0.0, 0.1], [25.0, 0.0, 5.0], out, None)           # no dt: no pair
    assert law.n_ob == 1 and law.n_invalid == 3
    for bad in (([2e-3, -1.0, 2e-3], [0.07] * 3), ([2e-3] * 3, [0.07, 0.0, 0.07])):
        with pytest.raises(ValueError, match="DnmLaw"):
            DnmLaw(*bad)
    assert (K, ALPHA, T_S) == (3.0e3, 100.0, 600.0)          # the paper's gains
