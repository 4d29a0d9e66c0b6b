"""adcs.sqrkf on the strict twin against a float64 numpy/scipy covariance-form reference.

Factors are compared through F^T F (never F itself). Covariance errors are stated
relative to the reference sigmas: err = max |dP_ij| / (sigma_i sigma_j).
Tolerances (float32, eps 1.2e-7):
  * one QR / one predict / one update: err <= 5e-6;
  * 30 full steps (predict + 3-row magnetometer + 6-row diode update) of a 33-state
    filter with gyro-bias sigmas 1e-5 rad/s beside sigmas ~1: err <= 1e-4 and
    |dx - dx_ref| <= 1e-4 sigma.
"""
import math

import numpy as onp
import pytest
import scipy.linalg as sla
from hypothesis import given, settings, strategies as st

from ulab import numpy as np

from adcs import sqrkf
from adcs.sqrkf import SqrtKF, qr_r


def u(x):
    x = onp.asarray(x, dtype=float)
    if x.ndim == 1:
        return np.array([float(v) for v in x])
    return np.array([[float(v) for v in row] for row in x])


def f64(a):
    return onp.array(a.tolist(), dtype=float)


def rel_err(P, Pref):
    s = onp.sqrt(onp.diag(Pref))
    return float(onp.max(abs(P - Pref) / onp.outer(s, s)))


def cov(F):
    F = f64(F)
    return F.T @ F


def ref_update(P, C, V, z):
    """float64 covariance form, Joseph update (thesis Eq. 5.23)."""
    S = C @ P @ C.T + V
    K = P @ C.T @ onp.linalg.inv(S)
    IKC = onp.eye(P.shape[0]) - K @ C
    return IKC @ P @ IKC.T + K @ V @ K.T, K @ z, float(z @ onp.linalg.solve(S, z))


# --- the 33-state MEKF-like problem: attitude 3, gyro bias 3, diodes 6 x (C, az, el), magnetometer 9
N33 = 33
SIG33 = onp.concatenate([
    onp.full(3, math.radians(8.0)),        # attitude, rad
    onp.full(3, 1e-5),                     # gyro bias, rad/s (converged)
    onp.full(6, 0.15), onp.full(12, math.radians(4.0)),   # diode scale, azimuth, elevation
    onp.full(3, 0.2), onp.full(3, math.radians(4.0)), onp.full(3, 1.0),   # mag scale, non-orth, bias uT
])


def mekf_like(seed, dt=1.0):
    rng = onp.random.default_rng(seed)
    n = N33
    X = rng.standard_normal((n, n))
    corr = X @ X.T / n + onp.eye(n)
    d = onp.sqrt(onp.diag(corr))
    P0 = onp.diag(SIG33) @ (corr / onp.outer(d, d)) @ onp.diag(SIG33)
    A = onp.eye(n)
    A[0:3, 0:3] = sla.expm(-dt * onp.cross(onp.eye(3), rng.standard_normal(3) * 0.05))
    A[0:3, 3:6] = -dt * onp.eye(3)
    sw = onp.concatenate([onp.full(3, 5e-4), onp.full(3, 5e-7), onp.full(6, 1e-5),
                          onp.full(12, math.radians(0.01)), onp.full(9, 1e-5)])
    return P0, A, sw, rng


def mag_rows(rng):
    B = rng.standard_normal(3) * 30.0                     # uT
    C = onp.zeros((3, N33))
    C[:, 0:3] = -onp.cross(onp.eye(3), B)                 # [B]x
    C[:, 24:33] = rng.standard_normal((3, 9)) * onp.concatenate([onp.full(6, 20.0), onp.ones(3)])
    return C, onp.full(3, 0.5)                            # sigma 0.5 uT


def diode_rows(rng):
    C = onp.zeros((6, N33))
    C[:, 0:3] = rng.standard_normal((6, 3)) * 0.7
    for j in range(6):
        C[j, 6 + j] = 0.5 + rng.random() * 0.5
        C[j, 12 + j] = rng.standard_normal() * 0.7
        C[j, 18 + j] = rng.standard_normal() * 0.7
    return C, onp.full(6, 0.01)


# ---------------------------------------------------------------- qr_r

@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.integers(1, 12), st.integers(0, 14), st.integers(0, 10_000), st.floats(-6.0, 2.0))
def test_qr_r_gram_and_triangle(n, extra, seed, log_scale):
    rng = onp.random.default_rng(seed)
    m = n + extra
    M = rng.standard_normal((m, n)) * 10.0 ** log_scale
    M[:, 0] *= 1e-4                                       # one badly scaled column
    R = f64(qr_r(u(M)))
    Mf = f64(u(M))                                        # the float32 input actually factored
    G = Mf.T @ Mf
    assert rel_err(R.T @ R, G) < 5e-6
    assert onp.all(onp.tril(R, -1) == 0.0)
    assert onp.all(onp.diag(R) > 0.0)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.integers(1, 10), st.integers(0, 10_000), st.sampled_from([16, 64, 4096]))
def test_qr_r_tail_triangular_and_chunking(n, seed, chunk):
    """Rows below n upper triangular (a noise factor): the skipped zeros change nothing;
    nor does the size of the rank-1 row chunks (16 B = one row at a time)."""
    rng = onp.random.default_rng(seed)
    M = onp.vstack([rng.standard_normal((n, n)), onp.triu(rng.standard_normal((n, n)))])
    Mf = f64(u(M))
    for tail in (False, True):
        R = f64(qr_r(u(M), tail_triangular=tail, chunk_bytes=chunk))
        assert rel_err(R.T @ R, Mf.T @ Mf) < 5e-6
        assert onp.all(onp.tril(R, -1) == 0.0) and onp.all(onp.diag(R) > 0.0)


def test_sqrtkf_chunk_size_does_not_change_results():
    P0, A, sw, rng = mekf_like(13)
    C, sv = diode_rows(rng)
    z = rng.standard_normal(6) * 0.02
    res = []
    for chunk in (64, 4096, 1 << 20):
        kf = SqrtKF(N33, 9, chunk_bytes=chunk)
        F = u(onp.linalg.cholesky(P0).T)
        kf.predict(F, u(A), u(sw))
        dx, _ = kf.update(F, u(C), u(sv), u(z))
        res.append((cov(F), f64(dx)))
    for P, dx in res[1:]:
        assert rel_err(P, res[0][0]) < 2e-6
        assert onp.allclose(dx, res[0][1], rtol=1e-4, atol=1e-9)


def test_qr_r_matches_lapack_r_up_to_nothing():
    """With a positive diagonal R is unique: compare with LAPACK's R (rows sign-fixed)."""
    rng = onp.random.default_rng(3)
    M = rng.standard_normal((20, 7))
    Rl = onp.linalg.qr(f64(u(M)), mode="r")
    Rl = onp.sign(onp.diag(Rl))[:, None] * Rl
    assert onp.allclose(f64(qr_r(u(M))), Rl, rtol=2e-5, atol=2e-6)


def test_qr_r_tail_triangular_equals_dense():
    rng = onp.random.default_rng(4)
    n = 9
    top = rng.standard_normal((n, n))
    tail = onp.triu(rng.standard_normal((n, n)))
    M = onp.vstack([top, tail])
    a = f64(qr_r(u(M), tail_triangular=True))
    b = f64(qr_r(u(M)))
    assert onp.allclose(a.T @ a, b.T @ b, rtol=1e-5, atol=1e-5)
    assert rel_err(a.T @ a, M.T @ M) < 5e-6


def test_qr_r_zero_column_and_does_not_touch_input():
    M = onp.array([[1.0, 0.0, 2.0], [3.0, 0.0, -1.0], [0.5, 0.0, 4.0], [2.0, 0.0, 1.0]])
    Mu = u(M)
    R = f64(qr_r(Mu))
    assert onp.allclose(R.T @ R, M.T @ M, atol=1e-5)
    assert R[1, 1] == 0.0
    assert onp.array_equal(f64(Mu), M)                    # overwrite=False keeps M


def test_qr_r_never_allocates_q():
    """66 x 33: ulab's qr needs a 17,424-B Q; qr_r's largest transient is one row chunk."""
    from boards.twin import heap

    rng = onp.random.default_rng(5)
    M = u(rng.standard_normal((66, 33)))
    out = np.zeros((33, 33))
    with heap.measure() as m:
        qr_r(M, out=out, overwrite=True)
    assert m.largest_bytes <= 4096 + 48, m
    assert m.peak_bytes < 6000, m
    with heap.measure() as m2:
        np.linalg.qr(u(rng.standard_normal((66, 33))), mode="complete")
    assert m2.largest_bytes >= 66 * 66 * 4                # the shim charges ulab's Q


# -------------------------------------------- the point of the design: ulab's epsilon

def _bad_scaled_predict_stack(bias_sigma, seed=1):
    rng = onp.random.default_rng(seed)
    n = N33
    sig = onp.ones(n)
    sig[3:6] = bias_sigma
    X = rng.standard_normal((n, n))
    corr = X @ X.T / n + onp.eye(n)
    d = onp.sqrt(onp.diag(corr))
    P0 = onp.diag(sig) @ (corr / onp.outer(d, d)) @ onp.diag(sig)
    A = onp.eye(n)
    A[0:3, 3:6] = -onp.eye(3)
    sw = onp.full(n, 1e-3)
    sw[3:6] = 0.05 * bias_sigma
    M = onp.vstack([onp.linalg.cholesky(P0).T @ A.T, onp.diag(sw)])
    return M


@pytest.mark.parametrize("bias_sigma, naive_min", [(1e-5, 2e-5), (1e-7, 0.1)])
def test_naive_ulab_qr_is_wrong_where_qr_r_is_right(bias_sigma, naive_min):
    """Measured on the twin (ulab's Givens qr with its absolute 1.2e-7 skip):
    bias sigma 1e-5 -> naive err ~1.3e-4, ours ~6e-7; 1e-7 -> naive ~0.9, ours ~6e-7."""
    M = _bad_scaled_predict_stack(bias_sigma)
    Mu = u(M)
    Mf = f64(Mu)
    G = Mf.T @ Mf
    n = M.shape[1]
    _, Rn = np.linalg.qr(Mu, mode="complete")
    Rn = f64(Rn)[:n]
    R = f64(qr_r(Mu, tail_triangular=True))
    naive = rel_err(Rn.T @ Rn, G)
    ours = rel_err(R.T @ R, G)
    assert ours < 3e-6
    assert naive > naive_min
    assert naive > 20 * ours


def test_tiny_measurement_units_do_not_hit_solve_triangular_epsilon():
    """A converged filter, the same magnetometer update (noise 0.1 uT) in uT and in tesla:
    in tesla the innovation factor's diagonal is ~1e-7 < ulab's 1.2e-7 solve_triangular trap."""
    P0, A, sw, rng = mekf_like(11)
    P0 = P0 * 1e-6                                       # sigmas / 1000 (converged)
    C, sv = mag_rows(rng)
    sv = sv * 0.2                                        # 0.1 uT
    z = rng.standard_normal(3) * 0.1
    F0 = onp.linalg.cholesky(P0).T
    res = []
    for scale in (1.0, 1e-6):
        kf = SqrtKF(N33, 3)
        F = u(F0)
        dx, F = kf.update(F, u(C * scale), u(sv * scale), u(z * scale))
        res.append((cov(F), f64(dx), kf.nis))
    Pref, dxref, nisref = ref_update(P0, C, onp.diag(sv ** 2), z)
    for P, dx, nis in res:
        assert rel_err(P, Pref) < 5e-6
        assert onp.max(abs(dx - dxref) / (SIG33 * 1e-3)) < 1e-5
        assert abs(nis - nisref) < 1e-4 * nisref
    # and the naive route indeed trips ulab's check in tesla
    from ulab.scipy import linalg as spla
    S = C @ P0 @ C.T * 1e-12 + onp.diag((sv * 1e-6) ** 2)
    Gt = u(onp.linalg.cholesky(S).T)
    with pytest.raises(ValueError):
        for i in range(3):
            e = np.zeros(3)
            e[i] = 1.0
            spla.solve_triangular(Gt, e, lower=False)


# ---------------------------------------------------------------- predict / update

def test_predict_matches_reference():
    P0, A, sw, _ = mekf_like(1)
    kf = SqrtKF(N33, 9)
    F = u(onp.linalg.cholesky(P0).T)
    out = kf.predict(F, u(A), u(sw))
    assert out is F                                      # in place by default
    assert rel_err(cov(F), A @ P0 @ A.T + onp.diag(sw ** 2)) < 5e-6
    assert onp.all(onp.tril(f64(F), -1) == 0.0)


def test_predict_with_top_rows_of_A():
    """A given as its first 6 rows (the rest identity) = the same predict with the full A."""
    P0, A, sw, _ = mekf_like(12)
    kf = SqrtKF(N33, 9)
    Ft = u(onp.linalg.cholesky(P0).T)
    kf.predict(Ft, u(A[0:6]), u(sw))
    Pref = A @ P0 @ A.T + onp.diag(sw ** 2)
    assert rel_err(cov(Ft), Pref) < 5e-6
    # and the top-row form really means "identity below": a non-identity lower block is not used
    A2 = A.copy()
    A2[10, 11] = 0.3
    Fx = u(onp.linalg.cholesky(P0).T)
    kf.predict(Fx, u(A2[0:6]), u(sw))
    assert rel_err(cov(Fx), Pref) < 5e-6


def test_predict_full_sqrtW_equals_diagonal():
    P0, A, sw, rng = mekf_like(2)
    Sw = onp.triu(rng.standard_normal((N33, N33)), 1) * 1e-3 + onp.diag(sw)
    kf = SqrtKF(N33, 9)
    F = u(onp.linalg.cholesky(P0).T)
    kf.predict(F, u(A), u(Sw))
    assert rel_err(cov(F), A @ P0 @ A.T + Sw.T @ Sw) < 5e-6


def test_update_matches_reference_and_nis():
    P0, A, sw, rng = mekf_like(3)
    C, sv = diode_rows(rng)
    z = rng.standard_normal(6) * 0.02
    kf = SqrtKF(N33, 9)
    F = u(onp.linalg.cholesky(P0).T)
    dx_out = np.zeros(N33)
    dx, F2 = kf.update(F, u(C), u(sv), u(z), dx=dx_out)
    assert dx is dx_out and F2 is F
    Pref, dxref, nis = ref_update(P0, C, onp.diag(sv ** 2), z)
    assert rel_err(cov(F), Pref) < 5e-6
    assert onp.max(abs(f64(dx) - dxref) / onp.sqrt(onp.diag(P0))) < 1e-5
    assert abs(kf.nis - nis) < 1e-4 * nis
    G = f64(kf.G)                                        # whitened innovation factor
    Ct = C / sv[:, None]
    assert onp.allclose(G.T @ G, Ct @ P0 @ Ct.T + onp.eye(6), rtol=1e-5)
    assert onp.all(abs(onp.diag(G)) >= 1.0 - 1e-6)


def test_update_full_sqrtV_equals_reference():
    P0, A, sw, rng = mekf_like(4)
    C, sv = mag_rows(rng)
    Sv = onp.triu(rng.standard_normal((3, 3)), 1) * 0.1 + onp.diag(sv)
    z = rng.standard_normal(3)
    kf = SqrtKF(N33, 9)
    F = u(onp.linalg.cholesky(P0).T)
    dx, _ = kf.update(F, u(C), u(Sv), u(z))
    Pref, dxref, nis = ref_update(P0, C, Sv.T @ Sv, z)
    assert rel_err(cov(F), Pref) < 5e-6
    assert onp.max(abs(f64(dx) - dxref) / onp.sqrt(onp.diag(P0))) < 1e-5
    assert abs(kf.nis - nis) < 1e-4 * nis


def test_sequential_equals_batch():
    P0, A, sw, rng = mekf_like(5)
    Cm, svm = mag_rows(rng)
    Cd, svd = diode_rows(rng)
    z = rng.standard_normal(9) * 0.1
    C = onp.vstack([Cm, Cd])
    sv = onp.concatenate([svm, svd])
    kf = SqrtKF(N33, 9)
    Fb = u(onp.linalg.cholesky(P0).T)
    dxb, _ = kf.update(Fb, u(C), u(sv), u(z))
    Fs = u(onp.linalg.cholesky(P0).T)
    dx1, _ = kf.update(Fs, u(Cm), u(svm), u(z[:3]))
    # second batch linearised at the same point: innovation shifts by -C dx1
    z2 = z[3:] - Cd @ f64(dx1)
    dx2, _ = kf.update(Fs, u(Cd), u(svd), u(z2))
    Pref = ref_update(P0, C, onp.diag(sv ** 2), z)[0]
    assert rel_err(cov(Fs), Pref) < 1e-5
    assert rel_err(cov(Fb), Pref) < 1e-5
    assert onp.max(abs(f64(dx1) + f64(dx2) - f64(dxb)) / onp.sqrt(onp.diag(P0))) < 1e-4


def test_fewer_states_than_capacity():
    kf = SqrtKF(N33, 9)
    for n in (6, 24, 33):
        P0, A, sw, rng = mekf_like(6)
        P0, A, sw = P0[:n, :n], A[:n, :n], sw[:n]
        C, sv = diode_rows(rng)
        C = C[:, :n]
        z = rng.standard_normal(6) * 0.02
        F = u(onp.linalg.cholesky(P0).T)
        kf.predict(F, u(A), u(sw))
        Pm = A @ P0 @ A.T + onp.diag(sw ** 2)
        dx, _ = kf.update(F, u(C), u(sv), u(z))
        Pref, dxref, _ = ref_update(Pm, C, onp.diag(sv ** 2), z)
        assert rel_err(cov(F), Pref) < 5e-6, n
        assert onp.max(abs(f64(dx) - dxref) / onp.sqrt(onp.diag(Pm))) < 1e-5


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(1, 10), st.integers(1, 5), st.integers(0, 10_000))
def test_random_small_filters(n, m, seed):
    rng = onp.random.default_rng(seed)
    sig = 10.0 ** rng.uniform(-5, 1, n)
    X = rng.standard_normal((n, n))
    corr = X @ X.T / n + onp.eye(n)
    d = onp.sqrt(onp.diag(corr))
    P0 = onp.diag(sig) @ (corr / onp.outer(d, d)) @ onp.diag(sig)
    A = onp.eye(n) + 0.1 * rng.standard_normal((n, n))
    sw = sig * 0.01
    kf = SqrtKF(n, m)
    F = u(onp.linalg.cholesky(P0).T)
    kf.predict(F, u(A), u(sw))
    Pm = A @ P0 @ A.T + onp.diag(sw ** 2)
    # measurement units anywhere in 1e-8..1e2 (C columns scaled by 1/sigma), but a
    # bounded information gain per update (noise 0.01..10 x the predicted spread):
    # float32 Joseph keeps eps x (prior/posterior sigma), like any square-root form.
    scale = 10.0 ** rng.uniform(-6, 2, (m, 1))
    C = rng.standard_normal((m, n)) / onp.sqrt(onp.diag(Pm))[None, :] * scale
    sv = onp.sqrt(onp.diag(C @ Pm @ C.T)) * 10.0 ** rng.uniform(-2, 1, m)
    z = rng.standard_normal(m) * sv * 3
    assert rel_err(cov(F), Pm) < 1e-5
    dx, _ = kf.update(F, u(C), u(sv), u(z))
    Pref, dxref, _ = ref_update(Pm, C, onp.diag(sv ** 2), z)
    assert rel_err(cov(F), Pref) < 5e-5
    assert onp.max(abs(f64(dx) - dxref) / onp.sqrt(onp.diag(Pm))) < 5e-4


def test_float32_conditioning_33_states_30_steps():
    """Gyro-bias sigmas 1e-5 rad/s beside sigmas ~0.1-1: the float32 square-root filter
    tracks the float64 covariance-form reference over 30 full steps."""
    P, A, sw, rng = mekf_like(7)
    kf = SqrtKF(N33, 9)
    F = u(onp.linalg.cholesky(P).T)
    Au, swu = u(A), u(sw)
    W = onp.diag(sw ** 2)
    worst_P = worst_dx = 0.0
    for _ in range(30):
        kf.predict(F, Au, swu)
        P = A @ P @ A.T + W
        for C, sv in (mag_rows(rng), diode_rows(rng)):
            z = rng.standard_normal(len(sv)) * sv * 2.0
            Cu = u(C)
            Cf = f64(Cu)                                 # the float32 Jacobian the filter saw
            dx, _ = kf.update(F, Cu, u(sv), u(z))
            Pn, dxref, _ = ref_update(P, Cf, onp.diag(sv ** 2), f64(u(z)))
            worst_dx = max(worst_dx, float(onp.max(abs(f64(dx) - dxref) / onp.sqrt(onp.diag(P)))))
            P = Pn
        worst_P = max(worst_P, rel_err(cov(F), P))
    assert onp.sqrt(P[3, 3]) < 2e-5                      # the tiny block stayed tiny ...
    assert worst_P < 1e-4, worst_P                       # ... and accurate
    assert worst_dx < 1e-4, worst_dx


def test_step_heap_budget():
    """33 states, mag (3) + diodes (6) per step: workspace + step transients <= 32 KiB."""
    from boards.twin import heap

    P0, A, sw, rng = mekf_like(8)
    Cm, svm = mag_rows(rng)
    Cd, svd = diode_rows(rng)
    args = [u(a) for a in (A, sw, Cm, svm, Cd, svd)]
    zm, zd = u(onp.ones(3)), u(onp.ones(6) * 0.01)
    with heap.measure() as setup:
        kf = SqrtKF(N33, 9)
        F = u(onp.linalg.cholesky(P0).T)
        dx = np.zeros(N33)
        kf.update(F, args[2], args[3], zm, dx=dx)       # first use of m = 3 and m = 6
        kf.update(F, args[4], args[5], zd, dx=dx)
    with heap.measure() as step:
        kf.predict(F, args[0], args[1])
        kf.update(F, args[2], args[3], zm, dx=dx)
        kf.update(F, args[4], args[5], zd, dx=dx)
    assert step.live_bytes == 0
    assert step.largest_bytes < 66 * 66 * 4
    assert setup.live_bytes + step.peak_bytes <= 32 * 1024, (setup, step)


# ---------------------------------------------------------------- bad input

def test_bad_input_raises():
    kf = SqrtKF(6, 3)
    F = u(onp.eye(6))
    A = u(onp.eye(6))
    sw = u(onp.full(6, 0.1))
    C = u(onp.ones((3, 6)))
    sv = u(onp.full(3, 0.1))
    z = u(onp.zeros(3))
    with pytest.raises(ValueError, match="A must be n x n, or its first r rows"):
        kf.predict(F, u(onp.eye(5)), sw)
    with pytest.raises(ValueError, match="A must be n x n, or its first r rows"):
        kf.predict(F, u(onp.ones((7, 6))), sw)
    with pytest.raises(ValueError, match="sqrtW must have length"):
        kf.predict(F, A, u(onp.ones(5)))
    with pytest.raises(ValueError, match="A contains non-finite"):
        kf.predict(F, u(onp.diag([1, 1, 1, 1, 1, onp.nan])), sw)
    with pytest.raises(ValueError, match=r"F\[2, 2\]"):
        kf.predict(u(onp.diag([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])), A, sw)
    with pytest.raises(ValueError, match="sqrtW has a negative"):
        kf.predict(F, A, u([0.1, 0.1, -0.1, 0.1, 0.1, 0.1]))
    with pytest.raises(ValueError, match="sqrtW must be upper triangular"):
        kf.predict(F, A, u(onp.tril(onp.ones((6, 6)))))
    with pytest.raises(ValueError, match="at most n_max"):
        kf.predict(u(onp.eye(7)), u(onp.eye(7)), u(onp.ones(7)))
    with pytest.raises(ValueError, match="F must be a square"):
        kf.predict(u(onp.ones((6, 5))), A, sw)
    with pytest.raises(TypeError, match="F must be a ulab ndarray"):
        kf.predict([[1.0]], A, sw)
    with pytest.raises(ValueError, match="sqrtV has a non-positive"):
        kf.update(F, C, u([0.1, 0.0, 0.1]), z)
    with pytest.raises(ValueError, match="m_max"):
        kf.update(F, u(onp.ones((4, 6))), u(onp.ones(4)), u(onp.zeros(4)))
    with pytest.raises(ValueError, match="C must be m x n"):
        kf.update(F, u(onp.ones((3, 5))), sv, z)
    with pytest.raises(ValueError, match="z must have shape"):
        kf.update(F, C, sv, u(onp.zeros(2)))
    with pytest.raises(ValueError, match="z contains non-finite"):
        kf.update(F, C, sv, u([0.0, onp.inf, 0.0]))
    with pytest.raises(ValueError, match="sqrtV must be upper triangular"):
        kf.update(F, C, u(onp.tril(onp.ones((3, 3)))), z)
    with pytest.raises(ValueError, match="qr_r: M must be m x n with m >= n"):
        qr_r(u(onp.ones((2, 3))))
    with pytest.raises(ValueError, match="M contains non-finite"):
        qr_r(u([[1.0], [onp.nan]]))
    with pytest.raises(ValueError, match="n_max"):
        SqrtKF(0, 3)


def test_module_level_helpers():
    P0, A, sw, rng = mekf_like(9)
    C, sv = mag_rows(rng)
    z = rng.standard_normal(3)
    F = u(onp.linalg.cholesky(P0).T)
    sqrkf.predict(F, u(A), u(sw))
    Pm = A @ P0 @ A.T + onp.diag(sw ** 2)
    dx, F = sqrkf.update(F, u(C), u(sv), u(z))
    Pref, dxref, _ = ref_update(Pm, C, onp.diag(sv ** 2), z)
    assert rel_err(cov(F), Pref) < 5e-6
    s = f64(sqrkf.sigmas(F))
    assert onp.allclose(s, onp.sqrt(onp.diag(Pref)), rtol=1e-5)
