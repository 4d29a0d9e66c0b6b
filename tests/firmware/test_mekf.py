"""adcs.mekf on the strict twin.

References are independent of the flight code: a float64 numpy mirror of the
measurement functions (thesis Eqs. 5.13-5.22, 5.34-5.36) differentiated by
central differences, scipy's Rotation for the attitude algebra, a float64
textbook EKF (covariance form, Joseph update) for one predict/update, and a
synthetic float64 truth (constant-rate rotation, a slowly rotating inertial
field, a fixed Sun, six miscalibrated diodes, seeded noise) for the closed loop.
"""
import math
import os

import numpy as onp
import pytest
from scipy.spatial.transform import Rotation

from ulab import numpy as np

from adcs import mekf
from adcs import mekf_models

FULL = os.environ.get("ADCS_FULL") == "1"
DEG = math.pi / 180.0
NOM_A = onp.array([0, math.pi, math.pi / 2, -math.pi / 2, 0, math.pi])
NOM_E = onp.array([-math.pi / 4, math.pi / 4, 0, 0, math.pi / 4, -math.pi / 4])


# ------------------------------------------------------------------ helpers
def u(x):
    return np.array([float(v) for v in onp.ravel(x)])


def f64(a):
    return onp.array(a.tolist(), dtype=float)


def q2R(q):
    q = onp.asarray(q, float)
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def R2q(R):
    x, y, z, w = R.as_quat()
    return onp.array([w, x, y, z])


def err_deg(q_est, q_true):
    return math.degrees((q2R(q_est).inv() * q2R(q_true)).magnitude())


def normals64(a, e):
    return onp.stack([onp.cos(e) * onp.cos(a), onp.cos(e) * onp.sin(a), onp.sin(e)], 1)


def Tmat(s, z):
    a, b, c = s
    r, l, p = z
    return onp.array([[a, 0, 0], [b * math.sin(r), b * math.cos(r), 0],
                      [c * math.sin(l), c * math.sin(p) * math.cos(l), c * math.cos(p) * math.cos(l)]])


class Truth:
    """Synthetic float64 truth: body->inertial rotation R0 (x) exp(w t), gyro bias, a field
    rotating about a fixed axis (two turns per 90 min), a fixed Sun, miscalibrated sensors."""

    def __init__(self, seed, mag_cal=False, sig_g=2.73e-4, sig_m=0.3, sig_d=0.01, eclipse=None):
        rng = onp.random.default_rng(seed)
        self.rng = rng
        self.R0 = Rotation.random(random_state=rng)
        self.w = onp.radians([2.0, -1.5, 1.8])
        self.bias = onp.radians([0.3, -0.2, 0.25])
        self.B0 = onp.array([25.0, 15.0, 30.0])       # 73 deg from the Sun at t = 0 (TRIAD geometry)
        ax = onp.array([0.3, 0.2, 0.93])
        self.axis = ax / onp.linalg.norm(ax)
        self.Om = 2 * math.pi / 2700.0
        s = onp.array([0.5, -0.7, 0.3])
        self.s = s / onp.linalg.norm(s)
        self.C = 1.0 + 0.15 * rng.normal(size=6)                 # thesis Table 5.1
        self.al = NOM_A + 4.0 * DEG * rng.normal(size=6)
        self.ep = NOM_E + 4.0 * DEG * rng.normal(size=6)
        self.N = normals64(self.al, self.ep)
        if mag_cal:                                               # thesis Table 5.2 (scale 0.1)
            self.ms = 1.0 + 0.1 * rng.normal(size=3)
            self.mz = 4.0 * DEG * rng.normal(size=3)
            self.mb = 1.0 * rng.normal(size=3)
        else:
            self.ms = onp.ones(3)
            self.mz = onp.zeros(3)
            self.mb = onp.zeros(3)
        self.T = Tmat(self.ms, self.mz)
        self.sig = (sig_g, sig_m, sig_d)
        self.eclipse = eclipse or (lambda t: 1.0)

    def R(self, t):
        return self.R0 * Rotation.from_rotvec(self.w * t)

    def q(self, t):
        return R2q(self.R(t))

    def BN(self, t):
        return Rotation.from_rotvec(self.axis * self.Om * t).apply(self.B0)

    def meas(self, t):
        sg, sm, sd = self.sig
        R = self.R(t)
        gyro = self.w + self.bias + sg * self.rng.normal(size=3)
        mag = self.T @ R.inv().apply(self.BN(t)) + self.mb + sm * self.rng.normal(size=3)
        sB = R.inv().apply(self.s)
        lit = self.eclipse(t)
        cur = self.C * lit * onp.maximum(0.0, self.N @ sB) + sd * self.rng.normal(size=6)
        return gyro, mag, onp.maximum(cur, 0.0), lit


def run(f, tr, k0, k1, dt=1.0, record=None):
    for k in range(k0, k1):
        t = k * dt
        g, m, cur, lit = tr.meas(t)
        if k > 0:
            f.predict(u(g), dt)
        f.update(u(m), u(cur), u(tr.BN(t)), u(tr.s), lit)
        if record is not None:
            record.append((k, err_deg(f64(f.q), tr.q(t)), f.last_rows))


def calibrated_filter(mode, seed=0):
    """A filter at a random state with non-trivial calibration (for Jacobian checks)."""
    rng = onp.random.default_rng(seed)
    f = mekf.MEKF({"mode": mode})
    q = rng.normal(size=4)
    f.set_attitude(u(q / onp.linalg.norm(q)))
    f.set_mag_params(u([1.1, 0.9, 1.05]), u(onp.radians([3.0, -2.0, 4.0])), u([1.0, -2.0, 0.5]))
    f.set_diode_params(u(1 + 0.1 * rng.normal(size=6)), u(NOM_A + 0.05 * rng.normal(size=6)),
                       u(NOM_E + 0.05 * rng.normal(size=6)))
    f.bias_rad_s[:] = u([0.01, -0.02, 0.005])
    return f


def mirror(x, q0, mode, BN, s, lit, alb, params):
    """float64 mirror of the measurement functions at the physical error state x."""
    qq = R2q(q2R(q0) * Rotation.from_rotvec(x[0:3]))          # right-applied dphi
    C, al, ep, ms, mz, mb = [p.copy() for p in params]
    if mode != "mekf":
        C, al, ep = x[6:12], x[12:18], x[18:24]
    if mode == "simultaneous":
        ms, mz, mb = x[24:27], x[27:30], x[30:33]
    BB = q2R(qq).inv().apply(BN)                                # Q(q)^T B_N
    h_m = Tmat(ms, mz) @ BB + mb if mode == "simultaneous" else BB
    sB = q2R(qq).inv().apply(s)
    h_s = C * (lit * onp.maximum(0.0, normals64(al, ep) @ sB) + alb)
    return h_m, h_s


# ---------------------------------------------------------------- Jacobians
@pytest.mark.parametrize("mode", mekf.MODES)
def test_measurement_jacobians_vs_central_differences(mode):
    f = calibrated_filter(mode, seed=1)
    n = f.n
    rng = onp.random.default_rng(2)
    BN = onp.array([20.0, -30.0, 25.0])
    worst_rows = 0
    for trial in range(4):
        s = rng.normal(size=3)
        s /= onp.linalg.norm(s)
        alb = 0.1 * rng.random(6)
        lit = 0.8
        hm, Hm, hs, Hs, rows = f.measurement_model(u(BN), u(s), lit, u(alb))
        params = [f64(f.C), f64(f.alpha), f64(f.eps), f64(f.mag_s), f64(f.mag_zeta), f64(f.mag_bias_uT)]
        x0 = onp.concatenate([onp.zeros(6)] + params)[:n] if mode != "mekf" else onp.zeros(6)
        if mode == "diode-cal":
            x0 = onp.concatenate([onp.zeros(6)] + params[:3])
        q0 = f64(f.q)
        m0, s0 = mirror(x0, q0, mode, BN, s, lit, alb, params)
        # predicted values
        assert onp.allclose(f64(hm), m0, atol=3e-5)
        lit_rows = [j for j in range(6) if normals64(params[1], params[2])[j] @ q2R(q0).inv().apply(s) > 0.02]
        assert rows == lit_rows and len(rows) == Hs.shape[0]
        worst_rows = max(worst_rows, len(rows))
        assert onp.allclose(f64(hs), s0[rows], atol=2e-6)
        # central differences (float64)
        J = onp.zeros((9, n))
        h = 1e-6
        for k in range(n):
            e = onp.zeros(n)
            e[k] = h
            a = mirror(x0 + e, q0, mode, BN, s, lit, alb, params)
            b = mirror(x0 - e, q0, mode, BN, s, lit, alb, params)
            J[0:3, k] = (a[0] - b[0]) / (2 * h)
            J[3:9, k] = (a[1] - b[1]) / (2 * h)
        assert onp.allclose(f64(Hm), J[0:3], atol=1e-4, rtol=1e-5)    # uT per unit
        assert onp.allclose(f64(Hs), J[3:9][rows], atol=2e-6, rtol=1e-5)
        if mode == "mekf":
            assert onp.all(f64(Hm)[:, 3:] == 0.0) and onp.all(f64(Hs)[:, 3:] == 0.0)
    assert worst_rows >= 2


def test_dynamics_jacobian_bias_block_is_minus_dt_and_matches_error_dynamics():
    f = calibrated_filter("diode-cal", seed=3)
    gyro = onp.array([0.05, -0.03, 0.04])
    dt = 0.5
    A = f64(f.dynamics_jacobian(u(gyro), dt))
    n = f.n
    # defect #1 of the reference code: this block is -dt I, not -dt/2 I (Eq. 5.12)
    assert onp.allclose(A[0:3, 3:6], -dt * onp.eye(3), atol=1e-7)
    gam = gyro - f64(f.bias_rad_s)
    assert onp.allclose(A[0:3, 0:3], Rotation.from_rotvec(gam * dt).as_matrix().T, atol=2e-7)
    assert onp.allclose(A[3:, 3:], onp.eye(n - 3)) and onp.all(A[3:, 0:3] == 0)
    # central differences of the true (nonlinear) error dynamics, float64
    q0 = f64(f.q)
    b0 = f64(f.bias_rad_s)

    def err_next(dphi, dbeta):
        qt = q2R(q0) * Rotation.from_rotvec(dphi)
        qt1 = qt * Rotation.from_rotvec((gyro - b0 - dbeta) * dt)
        qe1 = q2R(q0) * Rotation.from_rotvec((gyro - b0) * dt)
        return (qe1.inv() * qt1).as_rotvec()

    J = onp.zeros((3, 6))
    h = 1e-6
    for k in range(6):
        e = onp.zeros(6)
        e[k] = h
        J[:, k] = (err_next(e[:3], e[3:]) - err_next(-e[:3], -e[3:])) / (2 * h)
    assert onp.allclose(J[:, 0:3], A[0:3, 0:3], atol=1e-6)
    # the exact bias block is -dt J_r(gamma dt) = -dt I + O(|gamma| dt^2)
    assert onp.allclose(J[:, 3:6], A[0:3, 3:6], atol=onp.linalg.norm(gam) * dt * dt)


# ------------------------------------------------ one step vs a float64 EKF
def test_predict_and_update_match_float64_ekf():
    f = calibrated_filter("diode-cal", seed=4)
    f.set_mag_params(u([1.0, 1.0, 1.0]), u([0.0, 0.0, 0.0]), u([0.0, 0.0, 0.0]))
    n = f.n
    rng = onp.random.default_rng(5)
    # a random, correlated covariance (in normalised units) to start from
    Fr = onp.tril(0.05 * rng.normal(size=(n, n))) + onp.diag(0.3 + 0.5 * rng.random(n))
    Fr = Fr * onp.sign(onp.diag(Fr))[:, None]
    f.F[:, :] = u(Fr.ravel()).reshape((n, n))
    D = f64(f.D)[:n]
    P = onp.diag(D) @ Fr.T @ Fr @ onp.diag(D)
    gyro = onp.array([0.02, 0.01, -0.03])
    dt = 2.0
    A = f64(f.dynamics_jacobian(u(gyro), dt))
    wd = onp.concatenate([[f.cfg["q_att_rad_rts"]] * 3, [f.cfg["q_bias_rad_s_rts"]] * 3,
                          [f.cfg["q_C_rts"]] * 6, [f.cfg["q_alpha_rad_rts"]] * 6, [f.cfg["q_eps_rad_rts"]] * 6])
    P_pred = A @ P @ A.T + onp.diag(wd ** 2 * dt)                 # W = density^2 dt (defect #5)
    q_pred = R2q(q2R(f64(f.q)) * Rotation.from_rotvec((gyro - f64(f.bias_rad_s)) * dt))
    assert f.predict(u(gyro), dt)
    assert err_deg(f64(f.q), q_pred) < 1e-4
    Fp = f64(f.F)
    assert onp.allclose(onp.tril(Fp), Fp)                        # F lower: P = F^T F
    Pf = onp.diag(D) @ Fp.T @ Fp @ onp.diag(D)
    # the calibration states' walk (W2) waits for mekf_models.W2_EVERY predicts: not in yet
    W1 = onp.diag(onp.where(onp.arange(n) < 6, wd ** 2 * dt, 0.0))
    atol = 1e-5 * onp.outer(D, D).max() * 1e-3
    assert onp.allclose(Pf, A @ P @ A.T + W1, rtol=2e-5, atol=atol)
    assert not onp.allclose(Pf, P_pred, rtol=1e-7, atol=0)
    for c in range((n - 1) // 6):                                 # ... then all of it, block by block,
        mekf_models.add_cal_noise(f, block=c)                     # for the dt elapsed
    Fp = f64(f.F)
    assert onp.allclose(onp.tril(Fp), Fp)
    Pf = onp.diag(D) @ Fp.T @ Fp @ onp.diag(D)
    assert onp.allclose(Pf, P_pred, rtol=2e-5, atol=atol)

    # one update against the textbook EKF with the same linearisation
    BN = onp.array([20.0, -30.0, 25.0])
    s = onp.array([0.3, 0.8, -0.5])
    s /= onp.linalg.norm(s)
    hm, Hm, hs, Hs, rows = f.measurement_model(u(BN), u(s), 1.0, None)
    m = len(rows)
    # measurements: predicted + a small offset (so the update does something)
    mag = f64(hm) + onp.array([0.4, -0.3, 0.2])
    cur = onp.zeros(6)
    cur[rows] = f64(hs) + 0.01 * onp.arange(1, m + 1) / m
    x_state = (f64(f.q), f64(f.bias_rad_s), f64(f.C), f64(f.alpha), f64(f.eps))
    P0 = onp.diag(D) @ f64(f.F).T @ f64(f.F) @ onp.diag(D)
    # magnetometer block (mag params are identity: the corrected reading is the raw one)
    Hm64 = f64(Hm)
    Vm = onp.eye(3) * 0.3 ** 2
    S = Hm64 @ P0 @ Hm64.T + Vm
    K = P0 @ Hm64.T @ onp.linalg.inv(S)
    dx1 = K @ (mag - f64(hm))
    I_KH = onp.eye(n) - K @ Hm64
    P1 = I_KH @ P0 @ I_KH.T + K @ Vm @ K.T
    assert f.update(u(mag), None, u(BN), u(s), 1.0) == mekf.UPD_OK
    assert abs(f.last_chi2_mag - (mag - f64(hm)) @ onp.linalg.solve(S, mag - f64(hm))) < 1e-3
    dphi = (q2R(x_state[0]).inv() * q2R(f64(f.q))).as_rotvec()
    assert onp.allclose(dphi, dx1[0:3], atol=2e-6)
    assert onp.allclose(f64(f.bias_rad_s) - x_state[1], dx1[3:6], atol=1e-7)
    assert onp.allclose(f64(f.C) - x_state[2], dx1[6:12], atol=1e-6)
    P1f = onp.diag(D) @ f64(f.F).T @ f64(f.F) @ onp.diag(D)
    # the Cholesky-form update (mekf_update._apply) is accurate to ~cond(S~) eps in P's own
    # metric: here 1.5e-5 of sqrt(P_ii P_jj) (the Joseph QR it replaced: 7e-7)
    assert (onp.abs(P1f - P1) / onp.sqrt(onp.outer(onp.diag(P1), onp.diag(P1)))).max() < 5e-5
    # diode block at the updated state
    hm, Hm, hs, Hs, rows2 = f.measurement_model(u(BN), u(s), 1.0, None)
    assert rows2 == rows
    Hs64 = f64(Hs)
    Vs = onp.eye(m) * 0.01 ** 2
    S = Hs64 @ P1f @ Hs64.T + Vs
    K = P1f @ Hs64.T @ onp.linalg.inv(S)
    dx2 = K @ (cur[rows] - f64(hs))
    C1, al1 = f64(f.C), f64(f.alpha)
    assert f.update(None, u(cur), u(BN), u(s), 1.0) == mekf.UPD_OK
    assert f.last_rows == m
    assert onp.allclose(f64(f.C) - C1, dx2[6:12], atol=2e-6)
    assert onp.allclose(f64(f.alpha) - al1, dx2[12:18], atol=2e-6)


# ------------------------------------------------------------- closed loop
def test_closed_loop_diode_calibration_converges():
    tr = Truth(seed=1)
    f = mekf.MEKF({"mode": "diode-cal"})
    C0 = onp.mean(abs(f64(f.C) - tr.C))
    a0 = onp.mean(abs(f64(f.alpha) - tr.al))
    e0 = onp.mean(abs(f64(f.eps) - tr.ep))
    rec = []
    steps = 450 if FULL else 180
    run(f, tr, 0, steps, dt=2.0, record=rec)          # 6 min at 0.5 Hz
    assert rec[0][1] < 12.0                                  # TRIAD with nominal diodes
    assert f.initialized and f.rejected_total() == 0
    final = [r[1] for r in rec[-30:]]
    assert max(final) < 2.0 and onp.mean(final) < 1.0        # degrees
    # attitude error consistent with the filter's own sigma (3 sigma + margin)
    assert rec[-1][1] < 3.0 * f.sigma_groups()["att_deg"] + 0.3
    assert onp.max(abs(f64(f.bias_rad_s) - tr.bias)) < 0.05 * DEG
    C1 = onp.mean(abs(f64(f.C) - tr.C))
    a1 = onp.mean(abs(f64(f.alpha) - tr.al))
    e1 = onp.mean(abs(f64(f.eps) - tr.ep))
    assert C1 < 0.35 * C0 and C1 < 0.02
    assert a1 < 0.7 * a0 and a1 < 1.0 * DEG
    assert e1 < 0.7 * e0 and e1 < 1.0 * DEG
    assert f.cal_sigma_ratio() < 0.25
    assert all(onp.isfinite(f64(f.sigma())))


def test_eclipse_skips_diode_rows_without_divergence():
    ecl = lambda t: 1.0 if (t < 90 or t >= 170) else 0.0
    tr = Truth(seed=2, eclipse=ecl)
    tr2 = Truth(seed=2, eclipse=ecl)          # identical draws
    junk = onp.random.default_rng(99)
    f = mekf.MEKF({"mode": "diode-cal"})
    f2 = mekf.MEKF({"mode": "diode-cal"})
    rec = []
    run(f, tr, 0, 45, dt=2.0, record=rec)
    run(f2, tr2, 0, 45, dt=2.0)
    C_before = f64(f.C)
    ecl0 = f.n_eclipse
    run(f, tr, 45, 85, dt=2.0, record=rec)
    # the twin filter sees garbage diode currents in eclipse: it must end up identical
    for k in range(45, 85):
        g, m, cur, lit = tr2.meas(2.0 * k)
        f2.predict(u(g), 2.0)
        f2.update(u(m), u(junk.random(6) * 2.0), u(tr2.BN(2.0 * k)), u(tr2.s), lit)
    assert _same(_snapshot(f), _snapshot(f2))
    # in eclipse: only the 3 magnetometer rows
    assert all(r[2] == 3 for r in rec[45:85])
    assert f.n_eclipse - ecl0 == 40
    # diode states move only through their correlation with attitude/bias (a fraction of sigma)
    assert onp.allclose(f64(f.C), C_before, atol=0.01)
    assert max(r[1] for r in rec[45:85]) < 6.0
    assert onp.isfinite(f.sigma_groups()["att_deg"])
    run(f, tr, 85, 110, dt=2.0, record=rec)
    assert any(r[2] > 3 for r in rec[85:110])
    assert onp.mean([r[1] for r in rec[-10:]]) < 2.0
    assert f.rejected_total() == 0


def _field_magnitude_error(f, tr):
    # attitude-independent: | |T^-1 (B~ - beta_B)| - |B_B| | over noiseless readings of an orbit
    e = []
    for t in range(0, 2700, 100):
        BB = tr.R(t).inv().apply(tr.BN(t))
        c = f64(f.correct_mag(u(tr.T @ BB + tr.mb)))
        e.append(abs(onp.linalg.norm(c) - onp.linalg.norm(BB)))
    return onp.mean(e)


def test_simultaneous_calibration_runs_and_improves_magnetometer():
    tr = Truth(seed=5, mag_cal=True)
    f = mekf.MEKF({"mode": "simultaneous"})
    assert f.n == 33
    s0 = onp.max(abs(f64(f.mag_s) - tr.ms))
    z0 = onp.max(abs(f64(f.mag_zeta) - tr.mz))
    m0 = _field_magnitude_error(f, tr)
    rec = []
    steps = 600 if FULL else 170
    run(f, tr, 0, steps, dt=2.0, record=rec)          # 340 s (FULL: 1200 s) at 0.5 Hz
    assert f.rejected_total() == 0
    # (measured, this seed: 1.56 uT -> 0.96 uT after 340 s, 0.045 uT after 1200 s, attitude
    # 0.5 deg; seeds 8 and 11 reach 0.11 and 0.24 of their initial error after 360 s)
    assert _field_magnitude_error(f, tr) < (0.1 if FULL else 0.75) * m0
    assert onp.max(abs(f64(f.mag_s) - tr.ms)) < 0.6 * s0
    assert onp.max(abs(f64(f.mag_zeta) - tr.mz)) < z0
    assert onp.mean([r[1] for r in rec[-15:]]) < (1.5 if FULL else 4.0)
    assert all(onp.isfinite(f64(f.sigma())))


# -------------------------------------------------------------- robustness
def _snapshot(f):
    return (f64(f.q).copy(), f64(f.bias_rad_s).copy(), f64(f.F).copy(), f64(f.C).copy())


def _same(a, b):
    return all(onp.array_equal(x, y) for x, y in zip(a, b))


def _lit_filter():
    tr = Truth(seed=3)
    f = mekf.MEKF({"mode": "diode-cal"})
    run(f, tr, 0, 20)
    return f, tr


def test_garbage_inputs_rejected_counted_state_unchanged():
    f, tr = _lit_filter()
    nan = float("nan")
    inf = float("inf")
    g, m, cur, lit = tr.meas(20.0)
    B = tr.BN(20.0)
    snap = _snapshot(f)
    # predict: non-finite gyro, absurd rate, bad dt
    assert not f.predict(u([nan, 0, 0]), 1.0)
    assert not f.predict(u([0, inf, 0]), 1.0)
    assert not f.predict(u([100.0, 0, 0]), 1.0)
    assert f.rejected["nonfinite_input"] == 3
    for dt in (0.0, -1.0, nan, inf, 1e6):
        assert not f.predict(u(g), dt)
    assert f.rejected["bad_dt"] == 5
    assert _same(snap, _snapshot(f))
    # update: non-finite measurement / reference inputs
    assert f.update(u([nan, 1, 1]), None, u(B), u(tr.s), 1.0) == mekf.UPD_NONE
    assert f.update(None, u([0.5, nan, 0, 0, 0, 0]), u(B), u(tr.s), 1.0) == mekf.UPD_NONE
    assert f.update(u(m), None, u([inf, 0, 0]), u(tr.s), 1.0) == mekf.UPD_NONE
    assert f.update(None, u(cur), u(B), u([nan, 0, 1]), 1.0) == mekf.UPD_NONE
    assert f.update(None, u(cur), u(B), u(tr.s), nan) == mekf.UPD_NONE
    assert f.update(None, u(cur[:5]), u(B), u(tr.s), 1.0) == mekf.UPD_NONE
    assert f.rejected["nonfinite_input"] == 9
    assert _same(snap, _snapshot(f))
    # absurd innovations: a reversed field, saturated diodes
    assert f.update(u(-m), None, u(B), u(tr.s), 1.0) == mekf.UPD_NONE
    assert f.rejected["gate_mag"] == 1
    assert f.update(None, u(onp.full(6, 5.0)), u(B), u(tr.s), 1.0) == mekf.UPD_NONE
    assert f.rejected["gate_sun"] == 1
    assert _same(snap, _snapshot(f))
    # a good measurement still works afterwards
    assert f.update(u(m), u(cur), u(B), u(tr.s), lit) == mekf.UPD_OK
    assert not _same(snap, _snapshot(f))
    assert all(onp.isfinite(f64(f.F)).ravel()) and all(onp.isfinite(f64(f.q)))


def test_linalg_and_memory_failures_rejected(monkeypatch):
    f, tr = _lit_filter()
    g, m, cur, lit = tr.meas(20.0)
    B = tr.BN(20.0)
    snap = _snapshot(f)
    mekf_update = mekf._update    # the module this filter uses (a mission elsewhere may have reloaded adcs.*)

    def boom(exc):
        def f_(*a, **k):
            raise exc("input matrix is singular")
        return f_

    # the factor's linear algebra: predict's RQ (mekf_models.rq_upper), the update's Cholesky
    monkeypatch.setattr(mekf_models, "rq_upper", boom(ValueError))
    monkeypatch.setattr(mekf_update, "_apply", boom(ValueError))
    assert f.update(u(m), u(cur), u(B), u(tr.s), lit) == mekf.UPD_NONE
    assert f.rejected["linalg"] == 1                     # the one batch update
    q_before = f64(f.q)
    assert not f.predict(u(g), 1.0)                      # factor kept, attitude still propagated
    assert f.rejected["linalg"] == 2
    assert onp.array_equal(f64(f.F), snap[2])
    assert err_deg(f64(f.q), q_before) > 0.5
    monkeypatch.setattr(mekf_update, "_apply", boom(MemoryError))
    assert f.update(u(m), None, u(B), u(tr.s), lit) == mekf.UPD_NONE
    assert f.rejected["memory"] == 1
    assert onp.array_equal(f64(f.F), snap[2])
    monkeypatch.undo()
    assert f.predict(u(g), 1.0)


def test_repeated_gating_triggers_triad_reinit():
    f, tr = _lit_filter()
    f.cfg["reinit_after"] = 5
    # corrupt the attitude by 90 deg: every innovation is then absurd
    f.q[:] = u(R2q(q2R(f64(f.q)) * Rotation.from_rotvec([math.pi / 2, 0, 0])))
    for k in range(5):
        g, m, cur, lit = tr.meas(20.0 + k)
        assert f.update(u(m), u(cur), u(tr.BN(20.0 + k)), u(tr.s), lit) == mekf.UPD_NONE
    assert f.needs_init
    g, m, cur, lit = tr.meas(25.0)
    assert f.update(u(m), u(cur), u(tr.BN(25.0)), u(tr.s), lit) == mekf.UPD_INIT
    assert f.reinits == 1 and not f.needs_init
    assert err_deg(f64(f.q), tr.q(25.0)) < 12.0
    assert abs(f.sigma_groups()["att_deg"] - 8.0) < 1e-3   # attitude block reset to sigma0


def test_triad_initialisation_needs_sunlight():
    tr = Truth(seed=4)
    f = mekf.MEKF({"mode": "diode-cal"})
    g, m, cur, lit = tr.meas(0.0)
    assert f.update(u(m), u(cur), u(tr.BN(0.0)), u(tr.s), 0.0) == mekf.UPD_NONE   # eclipse
    assert not f.initialized
    assert f.update(u(m), u(onp.zeros(6)), u(tr.BN(0.0)), u(tr.s), 1.0) == mekf.UPD_NONE
    assert f.update(u(m), u(cur), u(tr.BN(0.0)), u(tr.s), 1.0) == mekf.UPD_INIT
    assert f.initialized and err_deg(f64(f.q), tr.q(0.0)) < 12.0


# ------------------------------------------------------------ modes / API
def test_mode_switching_keeps_marginals_and_params():
    tr = Truth(seed=6)
    f = mekf.MEKF({"mode": "diode-cal"})
    run(f, tr, 0, 40)
    sig = f64(f.sigma())
    C = f64(f.C)
    P = onp.diag(f64(f.D)[:24]) @ f64(f.F).T @ f64(f.F) @ onp.diag(f64(f.D)[:24])
    assert onp.allclose(sig, onp.sqrt(onp.diag(P)), rtol=1e-5)
    f.set_mode("mekf", reset="none")
    assert f.n == 6 and f.F.shape == (6, 6)
    assert onp.allclose(f64(f.sigma()), sig[:6], rtol=1e-6)
    assert onp.array_equal(f64(f.C), C)
    f.set_mode("simultaneous", reset="none")
    assert f.n == 33
    s2 = f64(f.sigma())
    assert onp.allclose(s2[:6], sig[:6], rtol=1e-6)
    assert onp.allclose(s2[6:], f64(f.D)[6:33], rtol=1e-6)      # re-added states at sigma0
    # phase-change rule: attitude block reset, the rest keeps its marginal
    f.set_mode("diode-cal", reset="none")
    run(f, tr, 40, 60)
    sig = f64(f.sigma())
    f.reset_covariance("attitude")
    s3 = f64(f.sigma())
    assert onp.allclose(s3[0:3], 8.0 * DEG, rtol=1e-6)
    assert onp.allclose(s3[3:], sig[3:], rtol=1e-4)
    f.reset_covariance("attitude+bias", sigma_bias_rad_s=0.01)
    assert onp.allclose(f64(f.sigma())[3:6], 0.01, rtol=1e-6)
    f.reset_covariance("all")
    assert abs(f.cal_sigma_ratio() - 1.0) < 1e-6
    f.set_mode("mekf")                                           # default: reset attitude
    assert onp.allclose(f64(f.sigma())[0:3], 8.0 * DEG, rtol=1e-6)


def test_bad_configuration_raises_clear_errors():
    with pytest.raises(ValueError, match="unknown MEKF mode"):
        mekf.MEKF({"mode": "ukf"})
    with pytest.raises(ValueError, match="unknown key 'sigma_gyro'"):
        mekf.MEKF({"sigma_gyro": 1.0})
    with pytest.raises(ValueError, match="sigma0_C"):
        mekf.MEKF({"sigma0_C": 0.0})
    f = mekf.MEKF()
    with pytest.raises(ValueError, match="part must be"):
        f.reset_covariance("diodes")
    with pytest.raises(ValueError, match="reset must be"):
        f.set_mode("diode-cal", reset="diodes")
    assert f.mode == "mekf" and f.n == 6
    with pytest.raises(ValueError, match="C must be 6"):
        f.set_diode_params(C=np.ones(5))
    with pytest.raises(ValueError, match="scale factors"):
        f.set_mag_params(s=u([1.0, 0.0, 1.0]))


def test_magnetometer_correction_inverts_the_model():
    f = mekf.MEKF()
    s = onp.array([1.1, 0.85, 1.2])
    z = onp.radians([3.0, -4.0, 2.5])
    b = onp.array([1.0, -2.0, 0.7])
    f.set_mag_params(u(s), u(z), u(b))
    BB = onp.array([22.0, -13.0, 31.0])
    raw = Tmat(s, z) @ BB + b
    assert onp.allclose(f64(f.correct_mag(u(raw))), BB, atol=2e-5)


def test_33_state_step_fits_the_heap_budget():
    from boards.twin import heap
    tr = Truth(seed=7, mag_cal=True)
    with heap.measure() as m0:                 # construction + warm-up (lazy workspace)
        f = mekf.MEKF({"mode": "simultaneous"})
        run(f, tr, 0, 3)
    g, m, cur, lit = tr.meas(3.0)
    gu, mu, cu, Bu, su = u(g), u(m), u(cur), u(tr.BN(3.0)), u(tr.s)
    with heap.measure() as ms:
        f.predict(gu, 1.0)
        f.update(mu, cu, Bu, su, lit)
    assert f.last_rows >= 5
    persistent = m0.live_bytes
    # the whole filter (its persistent arrays) plus one step's transients: 22.5 KiB measured
    # (adcs bench --only mekf; 31.2 KiB with the Householder/Joseph-QR steps it replaced)
    assert persistent + ms.peak_bytes <= 24 * 1024, (persistent, ms.peak_bytes)
    assert ms.live_bytes <= 512


def test_real_memory_errors_from_the_heap_limit_keep_a_valid_filter():
    from boards.twin import heap
    f, tr = _lit_filter()
    g, m, cur, lit = tr.meas(20.0)
    gu, mu, cu, Bu, su = u(g), u(m), u(cur), u(tr.BN(20.0)), u(tr.s)
    snap = _snapshot(f)
    old = heap.set_limit(heap.live_bytes() + 300)      # too little for a 24-state step (~1 KB)
    try:
        ok_p = f.predict(gu, 1.0)
        r = f.update(mu, cu, Bu, su, lit)
    finally:
        heap.set_limit(old)
    assert not ok_p and r == mekf.UPD_NONE
    assert f.rejected["memory"] == 2
    assert onp.array_equal(f64(f.F), snap[2])           # factor untouched; attitude propagated
    assert onp.array_equal(f64(f.C), snap[3])
    assert f.predict(gu, 1.0) and f.update(mu, cu, Bu, su, lit) == mekf.UPD_OK


def test_noise_profiles():
    f = mekf.MEKF(mekf.profile("thesis-effective", mode="diode-cal"))
    assert f.n == 24 and f.cfg["gyro_noise_rad_s"] == 5.46e-5 and f.cfg["q_bias_rad_s_rts"] == 3.4e-6
    assert mekf.MEKF(mekf.profile("thesis-stated-derived")).cfg["gyro_noise_rad_s"] == 2.73e-4
    assert mekf.MEKF(mekf.profile("thesis-stated")).cfg["sigma_diode"] == 0.01
    with pytest.raises(ValueError, match="unknown MEKF noise profile"):
        mekf.profile("thesis")


def test_one_stuck_diode_is_dropped_not_the_whole_sun_block():
    tr = Truth(seed=1)
    f = mekf.MEKF({"mode": "diode-cal"})
    rec = []
    for k in range(120):
        t = 2.0 * k
        g, m, cur, lit = tr.meas(t)
        lit_true = onp.sum(tr.N @ tr.R(t).inv().apply(tr.s) > 0.05)
        cur = cur.copy()
        cur[2] = 2.5                      # diode +Y stuck high (saturated: above any sunlit reading)
        if k:
            f.predict(u(g), 2.0)
        f.update(u(m), u(cur), u(tr.BN(t)), u(tr.s), lit)
        rec.append((err_deg(f64(f.q), tr.q(t)), f.last_rows, lit_true))
    assert f.rejected["diode_row_dropped"] > 20
    # the healthy diodes keep being used (rows beyond the 3 magnetometer rows)
    assert sum(1 for r in rec[10:] if r[1] > 3) > 40
    assert onp.mean([r[0] for r in rec[-20:]]) < 3.0


def test_overconfident_noise_model_inflates_instead_of_rejecting():
    # the filter believes the magnetometer is 4x better than it is (model errors not in V):
    # moderately large innovations are used with inflated noise, not thrown away
    res = {}
    for hard in (9.0, 1.0):                     # 1.0: plain gate, no inflation
        tr = Truth(seed=8, sig_m=1.0)
        f = mekf.MEKF({"mode": "mekf", "sigma_mag_uT": 0.25, "gate_hard": hard})
        f.set_diode_params(u(tr.C), u(tr.al), u(tr.ep))
        rec = []
        run(f, tr, 0, 60, dt=2.0, record=rec)
        res[hard] = (f.inflated["mag"], f.rejected["gate_mag"], onp.mean([r[1] for r in rec[-20:]]))
    infl, rej, err = res[9.0]
    assert infl > 5 and rej <= 2 and err < 3.0
    assert res[1.0][0] == 0 and res[1.0][1] >= infl      # the plain gate rejects them all


def test_held_gyro_sample_noise_and_field_reference_error_enter_W_and_V():
    # W_att = q_att^2 dt + (sigma_g dt)^2 (one gyro sample held over the step) and
    # V_mag = sigma_mag^2 + (frac |B_N|)^2 per axis, against a float64 textbook EKF
    cfg = {"mode": "mekf", "q_att_rad_rts": 1e-4, "gyro_noise_rad_s": 3e-4,
           "q_bias_rad_s_rts": 2e-5, "sigma_mag_uT": 0.3, "sigma_mag_frac": 0.01}
    f = mekf.MEKF(cfg)
    f.set_attitude(u(R2q(Rotation.from_rotvec([0.3, -0.2, 0.5]))))
    rng = onp.random.default_rng(11)
    Fr = onp.tril(0.02 * rng.normal(size=(6, 6))) + onp.diag(0.05 + 0.1 * rng.random(6))
    f.F[:, :] = u(Fr.ravel()).reshape((6, 6))
    D = f64(f.D)[:6]
    P = onp.diag(D) @ Fr.T @ Fr @ onp.diag(D)
    gyro = onp.array([0.01, -0.02, 0.005])
    dt = 2.0
    A_ = f64(f.dynamics_jacobian(u(gyro), dt))
    W = onp.diag([1e-4 ** 2 * dt + (3e-4 * dt) ** 2] * 3 + [2e-5 ** 2 * dt] * 3)
    P_pred = A_ @ P @ A_.T + W
    assert f.predict(u(gyro), dt)
    Fp = f64(f.F)
    Pf = onp.diag(D) @ Fp.T @ Fp @ onp.diag(D)
    assert onp.allclose(Pf, P_pred, rtol=1e-4, atol=1e-12)
    # without the held-sample term the attitude block would be visibly smaller
    assert Pf[0, 0] > (A_ @ P @ A_.T)[0, 0] + 1e-4 ** 2 * dt + 0.9 * (3e-4 * dt) ** 2
    BN = onp.array([20.0, -30.0, 25.0])
    hm, Hm, _, _, _ = f.measurement_model(u(BN), u([1.0, 0.0, 0.0]), 0.0, None)
    mag = f64(hm) + onp.array([0.5, -0.4, 0.3])
    Hm64 = f64(Hm)
    Vm = onp.eye(3) * (0.3 ** 2 + (0.01 * onp.linalg.norm(BN)) ** 2)
    S = Hm64 @ Pf @ Hm64.T + Vm
    K = Pf @ Hm64.T @ onp.linalg.inv(S)
    I_KH = onp.eye(6) - K @ Hm64
    P1 = I_KH @ Pf @ I_KH.T + K @ Vm @ K.T
    assert f.update(u(mag), None, u(BN), None, 0.0) == mekf.UPD_OK
    inn = mag - f64(hm)
    assert abs(f.last_chi2_mag - inn @ onp.linalg.solve(S, inn)) < 1e-3 * max(1.0, f.last_chi2_mag)
    F1 = f64(f.F)
    P1f = onp.diag(D) @ F1.T @ F1 @ onp.diag(D)
    assert onp.allclose(P1f, P1, rtol=2e-3, atol=1e-12)
    with pytest.raises(ValueError, match="gyro_noise_rad_s"):
        mekf.MEKF({"gyro_noise_rad_s": -1e-4})
    with pytest.raises(ValueError, match="sigma_mag_frac"):
        mekf.MEKF({"sigma_mag_frac": float("nan")})


def test_dropped_diode_calibration_becomes_diode_measurement_noise():
    # diode-cal -> mekf: each diode row's variance gains sC^2 + salpha^2 + seps^2 of the
    # calibration states no longer estimated (checked through the diode block's chi2)
    f = mekf.MEKF({"mode": "diode-cal", "sigma_diode": 0.01, "consider_diode_cal": True})
    f.set_attitude(u([1.0, 0.0, 0.0, 0.0]))
    n = f.n
    sig = onp.full(n, 0.5)
    sig[6:] = onp.linspace(0.05, 0.3, n - 6)             # normalised calibration sigmas
    f.F[:, :] = u(onp.diag(sig).ravel()).reshape((n, n))
    D = f64(f.D)[:n]
    s_phys = sig * D
    f.set_mode("mekf", reset="none")
    want = s_phys[6:12] ** 2 + s_phys[12:18] ** 2 + s_phys[18:24] ** 2
    assert onp.allclose(f64(f.diode_var_cal), want, rtol=1e-5)
    s = onp.array([0.6, 0.5, 0.62])
    s /= onp.linalg.norm(s)
    _, _, hs, Hs, rows = f.measurement_model(u([20.0, -30.0, 25.0]), u(s), 1.0, None)
    cur = onp.zeros(6)
    inn = 0.02 * onp.arange(1, len(rows) + 1)
    cur[rows] = f64(hs) + inn
    Fm = f64(f.F)
    P = onp.diag(f64(f.D)[:6]) @ Fm.T @ Fm @ onp.diag(f64(f.D)[:6])
    H = f64(Hs)
    S = H @ P @ H.T + onp.diag(0.01 ** 2 + want[rows])
    assert f.update(None, u(cur), u([20.0, -30.0, 25.0]), u(s), 1.0) == mekf.UPD_OK
    assert abs(f.last_chi2_sun - inn @ onp.linalg.solve(S, inn)) < 1e-3 * max(1.0, f.last_chi2_sun)
    f.set_mode("diode-cal", reset="none")                # estimated again: no extra noise
    assert float(onp.max(f64(f.diode_var_cal))) == 0.0


def test_albedo_model_error_enters_diode_row_variance():
    # each diode row's variance gains (albedo_rel_err C_j a_j)^2: checked through the sun block's chi2
    rel = 0.3
    f = mekf.MEKF({"mode": "mekf", "sigma_diode": 0.01, "albedo_rel_err": rel})
    f.set_attitude(u([1.0, 0.0, 0.0, 0.0]))
    C = onp.array([1.1, 0.9, 1.05, 0.95, 1.0, 1.2])
    f.set_diode_params(u(C), u(NOM_A), u(NOM_E))
    s = onp.array([0.6, 0.5, 0.62])
    s /= onp.linalg.norm(s)
    alb = onp.array([0.05, 0.2, 0.0, 0.1, 0.3, 0.02])
    BN = u([20.0, -30.0, 25.0])
    _, _, hs, Hs, rows = f.measurement_model(BN, u(s), 1.0, u(alb))
    rows = list(rows)
    cur = onp.zeros(6)
    inn = 0.02 * onp.arange(1, len(rows) + 1)
    cur[rows] = f64(hs) + inn
    Fm = f64(f.F)
    Dm = onp.diag(f64(f.D)[:6])
    P = Dm @ Fm.T @ Fm @ Dm
    H = f64(Hs)
    ea = rel * C[rows] * alb[rows]
    S = H @ P @ H.T + onp.diag(0.01 ** 2 + ea ** 2)
    assert f.update(None, u(cur), BN, u(s), 1.0, u(alb)) == mekf.UPD_OK
    assert abs(f.last_chi2_sun - inn @ onp.linalg.solve(S, inn)) < 1e-3 * max(1.0, f.last_chi2_sun)
    # without the term the chi2 would be visibly larger (the test can fail)
    S0 = H @ P @ H.T + onp.diag(onp.full(len(rows), 0.01 ** 2))
    assert inn @ onp.linalg.solve(S0, inn) > 1.2 * f.last_chi2_sun
    with pytest.raises(ValueError, match="albedo_rel_err"):
        mekf.MEKF({"albedo_rel_err": -0.1})


def test_triad_waits_for_a_usable_sun_field_geometry():
    # TRIAD turns a few degrees of Sun-vector error into error / sin(angle(s, B)) about the Sun
    # line: it refuses (and counts) a separation under triad_min_sep_deg, and a measured
    # angle(s_B, B_B) that differs from angle(s_N, B_N) by more than triad_max_mismatch_deg
    tr = Truth(seed=4)
    s = tr.s
    # a field 10 deg from anti-parallel to the Sun, same magnitude
    perp = onp.cross(s, [0.0, 0.0, 1.0])
    perp /= onp.linalg.norm(perp)
    BN_bad = 40.0 * (-math.cos(math.radians(10.0)) * s + math.sin(math.radians(10.0)) * perp)
    R = tr.R(0.0)
    g, m, cur, lit = tr.meas(0.0)
    m_bad = R.inv().apply(BN_bad)
    f = mekf.MEKF({"mode": "diode-cal"})
    assert f.update(u(m_bad), u(cur), u(BN_bad), u(s), 1.0) == mekf.UPD_NONE
    assert not f.initialized and f.rejected["triad_geometry"] == 1
    f.cfg["triad_min_sep_deg"] = 5.0                  # the same geometry is accepted below the limit
    assert f.update(u(m_bad), u(cur), u(BN_bad), u(s), 1.0) == mekf.UPD_INIT
    # mismatch: the field measured 35 deg off its true body direction (about the Sun line)
    f = mekf.MEKF({"mode": "diode-cal"})
    BN = tr.BN(0.0)
    wrong = Rotation.from_rotvec(math.radians(35.0) * onp.cross(R.inv().apply(s), m) /
                                 onp.linalg.norm(onp.cross(R.inv().apply(s), m)))
    assert f.update(u(wrong.apply(m)), u(cur), u(BN), u(s), 1.0) == mekf.UPD_NONE
    assert f.rejected["triad_geometry"] == 1
    assert f.update(u(m), u(cur), u(BN), u(s), 1.0) == mekf.UPD_INIT
    assert err_deg(f64(f.q), tr.q(0.0)) < 12.0
    with pytest.raises(ValueError, match="triad_min_sep_deg"):
        mekf.MEKF({"triad_min_sep_deg": 120.0})


def _turn_about_the_sun_line(f, tr, t, deg):
    # the estimate turned about the body Sun direction: the diodes still fit, the field does not
    R = q2R(tr.q(t))                                   # body -> inertial
    s_B = R.inv().apply(onp.asarray(tr.s, float))
    s_B /= onp.linalg.norm(s_B)
    f.q[:] = u(R2q(R * Rotation.from_rotvec(math.radians(deg) * s_B)))


def test_magnetometer_lockout_triggers_triad_reinit():
    """Run 55 of the thesis-effective simultaneous pointing campaign: the attitude wrong about the
    Sun line, the magnetometer block gated at every update while the diode block kept being
    applied, so 'every block gated' never happened and the filter never re-initialised.  Now
    ``reinit_after`` consecutive magnetometer gatings whose |B| agrees with the model flag a
    TRIAD re-init too; the estimate comes back."""
    f, tr = _lit_filter()
    f.cfg["reinit_after"] = 5
    _turn_about_the_sun_line(f, tr, 20.0, 60.0)
    assert err_deg(f64(f.q), tr.q(20.0)) > 50.0
    codes = []
    for k in range(5):
        g, m, cur, lit = tr.meas(20.0 + k)
        if k:
            f.predict(u(g), 1.0)
        codes.append(f.update(u(m), u(cur), u(tr.BN(20.0 + k)), u(tr.s), lit))
    assert f.rejected["gate_mag"] == 5 and f.needs_init
    assert codes.count(mekf.UPD_OK) >= 3               # the diodes kept applying: 'all gated' never 5 in a row
    g, m, cur, lit = tr.meas(25.0)
    assert f.update(u(m), u(cur), u(tr.BN(25.0)), u(tr.s), lit) == mekf.UPD_INIT
    assert f.reinits == 1 and err_deg(f64(f.q), tr.q(25.0)) < 12.0


def test_a_magnetometer_that_disagrees_with_the_field_model_is_only_gated():
    """A magnetometer reading 3 |B| (the attitude right): gated at every update while the diodes
    apply, but the sensor, not the attitude, is suspect, so its gating never asks for a re-init
    (TRIAD would trust it)."""
    f, tr = _lit_filter()
    f.cfg["reinit_after"] = 5
    codes = []
    for k in range(12):
        g, m, cur, lit = tr.meas(20.0 + k)
        if k:
            f.predict(u(g), 1.0)
        codes.append(f.update(u(3.0 * onp.asarray(m, float)), u(cur), u(tr.BN(20.0 + k)), u(tr.s), lit))
    assert f.rejected["gate_mag"] == 12 and codes.count(mekf.UPD_OK) == 12
    assert not f.needs_init and f.reinits == 0
    assert err_deg(f64(f.q), tr.q(31.0)) < 10.0          # diodes only: the rotation about the Sun drifts
