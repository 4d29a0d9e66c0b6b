"""adcs.estimation on the strict twin: the estimator through a gyro outage.

The truth is test_mekf's independent float64 Truth (scipy rotations, seeded noise), spun about
the Sun line as in spin-stabilised Sun pointing: the diodes then see the same Sun vector whatever
the spin phase, so an estimate that lost the phase looks right to them and only the
magnetometer disagrees (the fault campaign's gyro_dropout / nack_gyro runs in POINTING, which
ended 29-177 deg off before the held-rate propagation).
"""
import math

import numpy as onp
from scipy.spatial.transform import Rotation

from adcs import config, mekf
from adcs.estimation import Estimation
from adcs.events import Clock, EventLog, Health

from test_mekf import Truth, err_deg, f64, u

DEG = math.pi / 180.0


class Env:
    """The environment's part Estimation.step reads: the references of this instant."""

    def __init__(self):
        self.B_eci = None
        self.s_eci = None
        self.sun = True
        self.albedo = None
        self.pos_valid = False
        self.lit_model = True

    def update(self, meas):
        return True


class Meas:
    def __init__(self):
        self.gyro = u([0.0, 0.0, 0.0])
        self.mag_raw = u([0.0, 0.0, 0.0])
        self.sun_raw = u([0.0] * 6)
        self.ok_gyro = self.ok_mag = self.ok_sun = True
        self.in_sun = self.sun_valid = True
        self.t_ns = 0


def spun_about_the_sun(seed, rate_deg_s=5.8):
    tr = Truth(seed=seed)
    tr.C = onp.ones(6)                                   # a calibrated set (the filter's nominal)
    tr.al = onp.array([0, math.pi, math.pi / 2, -math.pi / 2, 0, math.pi])
    tr.ep = onp.array([-math.pi / 4, math.pi / 4, 0, 0, math.pi / 4, -math.pi / 4])
    tr.N = onp.stack([onp.cos(tr.ep) * onp.cos(tr.al), onp.cos(tr.ep) * onp.sin(tr.al), onp.sin(tr.ep)], 1)
    tr.bias = onp.zeros(3)
    # body rate along the body's Sun direction: R(t) = R0 exp(w t) keeps R(t)^-1 s fixed
    tr.w = rate_deg_s * DEG * tr.R0.inv().apply(tr.s)
    return tr


def fly(tr, hold_sigma, out=(150, 450), end=600, **mekf_cfg):
    """Fly the estimator 1 Hz from t = 0 to ``end`` s with the gyro lost over ``out``; -> (errors
    per second, event texts, filter)."""
    lines = []
    log = EventLog(Clock(0), printer=lines.append)
    cfg = config.Config({"status_every": 0, "cal_path": ""})
    est = Estimation(cfg, mekf, log, Health(log), False)
    est.new("mekf", None, None, None, None)
    est.filter.cfg["hold_sigma_rad_s"] = hold_sigma
    est.filter.cfg.update(mekf_cfg)
    est.bias_init = None
    env = Env()
    m = Meas()
    err = []
    for k in range(end):
        t = float(k)
        g, mag, cur, lit = tr.meas(t)
        m.t_ns = int(t * 1e9)
        m.ok_gyro = not (out[0] <= t < out[1])
        if m.ok_gyro:
            m.gyro[:] = u(g)                             # a failed read leaves the sample alone
        m.mag_raw[:] = u(mag)
        m.sun_raw[:] = u(cur)
        env.B_eci = u(tr.BN(t))
        env.s_eci = u(tr.s)
        est.step(1.0 if k else 0.0, m, env, True)
        err.append(err_deg(f64(est.filter.q), tr.q(t)) if est.filter.initialized else 180.0)
    return onp.array(err), lines, est.filter


def _skip_bias_init(monkeypatch):
    monkeypatch.setattr(Estimation, "_bias_init_step", lambda self, meas, magcal_done: False)


def test_gyro_outage_in_spin_pointing_holds_the_rate_and_reacquires(monkeypatch):
    _skip_bias_init(monkeypatch)
    for seed in (1, 2, 3):
        tr = spun_about_the_sun(seed)
        err, lines, f = fly(tr, hold_sigma=mekf.DEFAULTS["hold_sigma_rad_s"])
        assert err[100:150].max() < 3.0, seed                 # converged before the outage
        assert err[460:600].max() < 2.0 and err[560:600].mean() < 1.0, (seed, err[440:600:10])
        assert f.reinits >= 1, seed                            # the phase re-acquired by TRIAD
        assert any("gyro lost" in x for x in lines) and any("gyro back after 300 s" in x for x in lines)
        # within the outage the held rate keeps the spin phase (this truth's rate is constant)
        assert err[150:450].max() < 5.0, (seed, err[150:450:15])


def test_without_the_held_rate_the_spin_phase_is_lost_for_good(monkeypatch):
    # The behaviour the fix replaced (hold_sigma 0: no predict while the gyro is out) with the
    # magnetometer-lockout rule off (lockout_norm_frac < 0): the diodes agree with any spin
    # phase, the magnetometer block is gated, the Sun block is used, so no TRIAD re-init ever
    # fires and the error stays large.  This is what makes the test above meaningful.
    _skip_bias_init(monkeypatch)
    tr = spun_about_the_sun(1)
    err, lines, f = fly(tr, hold_sigma=0.0, lockout_norm_frac=-1.0)
    assert err[560:600].mean() > 20.0 and f.reinits == 0


def test_the_magnetometer_lockout_rule_alone_recovers_the_spin_phase(monkeypatch):
    # The same lockout (no held rate) with the lockout rule on: 30 magnetometer gatings whose |B|
    # agrees with the model flag a TRIAD re-init, and the phase comes back.
    _skip_bias_init(monkeypatch)
    tr = spun_about_the_sun(1)
    err, lines, f = fly(tr, hold_sigma=0.0)
    assert f.reinits >= 1 and err[560:600].mean() < 2.0, err[440:600:10]


def test_a_short_outage_keeps_the_estimate_without_a_reinit(monkeypatch):
    _skip_bias_init(monkeypatch)
    tr = spun_about_the_sun(4)
    err, lines, f = fly(tr, hold_sigma=mekf.DEFAULTS["hold_sigma_rad_s"], out=(150, 170), end=300)
    assert f.reinits == 0 and err[150:300].max() < 3.0, err[145:200:5]
    assert any("gyro back after 20 s" in x for x in lines)
