"""adcs.coilcheck: each coil axis's delivered torque judged from the gyro's response, on a float64
numpy rigid body (test-side Euler equations, RK4) with the configured inertia, a field fixed in
inertial space, the flight loop's coil duty cycle (on for dt - settle, off while the magnetometer
settles) and thesis-stated gyro noise (2.73e-4 rad/s per reading) with a constant bias."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from adcs import config
from adcs.coilcheck import CoilCheck

CFG = config.Config({})
J = np.diag(np.asarray(CFG.inertia_kg_m2, float))
_p = CFG.inertia_products_kg_m2
J[0, 1] = J[1, 0] = _p[0]
J[0, 2] = J[2, 0] = _p[1]
J[1, 2] = J[2, 1] = _p[2]
JINV = np.linalg.inv(J)


class Log:
    def __init__(self):
        self.events = []

    def event(self, eid, text):
        self.events.append(text)


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def fly(n_cycles, dead=lambda k: None, seed=1, w0_deg_s=(1.0, -2.0, 3.0), m_max=0.05, rate_max=8.0):
    """The loop: read (coils off), command a random dipole, hold it dt - settle.  ``dead(k)``: the
    axis whose driver gives nothing at cycle k, or None.  -> (CoilCheck, Log)."""
    rng = np.random.default_rng(seed)
    log = Log()
    cc = CoilCheck(CFG, log, rate_max_deg_s=rate_max)
    dt, settle = 1.0, int(CFG.settle_ms) / 1000.0
    w = np.radians(np.asarray(w0_deg_s, float))
    R = np.eye(3)                                    # body -> inertial
    B_N = np.array([18.0, -9.0, 22.0])               # uT
    bias = np.array([0.03, -0.02, 0.01])
    dip = np.zeros(3)
    for k in range(n_cycles):
        B_B = R.T @ B_N
        g = w + bias + 2.73e-4 * rng.standard_normal(3)
        meas = SimpleNamespace(ok_gyro=True, ok_mag=True, gyro=list(g), omega_est=list(g - bias),
                               mag_body=list(B_B + 0.05 * rng.standard_normal(3)))
        cc.sample(meas, dip, dt)
        dip = m_max * rng.choice([-1.0, -0.5, 0.5, 1.0], 3)   # e.g. B-cross at saturation, any sign
        m_true = dip.copy()
        ax = dead(k)
        if ax is not None:
            m_true[ax] = 0.0
        # coils on for dt - settle, then off for settle (the next cycle's magnetometer window)
        for t_span, m in ((dt - settle, m_true), (settle, np.zeros(3))):
            h = t_span / 20
            for _ in range(20):
                def f(wv, Rm):
                    tau = np.cross(m, (Rm.T @ B_N) * 1e-6)
                    return JINV @ (tau - np.cross(wv, J @ wv)), Rm @ _skew(wv)
                k1 = f(w, R)
                k2 = f(w + h / 2 * k1[0], R + h / 2 * k1[1])
                k3 = f(w + h / 2 * k2[0], R + h / 2 * k2[1])
                k4 = f(w + h * k3[0], R + h * k3[1])
                w = w + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                R = R + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                u, _, vt = np.linalg.svd(R)
                R = u @ vt
        if np.linalg.norm(w) > math.radians(6.0):      # keep the rate in the check's range
            w *= math.radians(3.0) / np.linalg.norm(w)
    return cc, log


def test_healthy_coils_give_their_commanded_torque():
    cc, log = fly(400)
    assert log.events == []
    assert cc.bad == [False, False, False]
    for i in range(3):
        assert 0 < cc.gain_se[i] < 0.2, cc.gain_se
        assert cc.gain[i] == pytest.approx(1.0, abs=0.25), cc.gain


def test_a_dead_axis_is_reported_then_its_recovery():
    cc, log = fly(1000, dead=lambda k: 1 if 100 <= k < 500 else None)
    bad = [e for e in log.events if "ineffective" in e]
    good = [e for e in log.events if "effective again" in e]
    assert len(bad) == 1 and bad[0].startswith("coil axis y ineffective"), log.events
    assert len(good) == 1 and good[0].startswith("coil axis y effective again"), log.events
    assert log.events.index(bad[0]) < log.events.index(good[0])
    assert cc.bad == [False, False, False]
    assert not any("axis x" in e or "axis z" in e for e in log.events), log.events


def test_no_judgement_without_excitation_or_above_the_rate_limit():
    cc, log = fly(300, dead=lambda k: 0, m_max=0.0)          # coils never commanded
    assert log.events == [] and cc.gain_se == [-1.0, -1.0, -1.0]
    cc, log = fly(300, dead=lambda k: 0, rate_max=0.5)       # always faster than the check's range
    assert log.events == [] and cc.gain_se == [-1.0, -1.0, -1.0]
