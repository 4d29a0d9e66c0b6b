"""DETUMBLE's gyro bias from the field predictor's TRIAD attitudes (firmware/lib/adcs/detumble.py:
TriadBias, _chol3_solve): a known bias recovered in a torque-free tumble (truth by scipy
rotations), the same least squares in an independent matrix form (numpy and scipy: rotation
matrices propagated by exp(-[w dt]x), M <- D M + I dt, the error's rotation vector), the
conditioning rule, the propagation given up across a gap, and bad input."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ulab import numpy as unp

from adcs import quat
from adcs.detumble import TB_GAP_S, TB_LAMBDA, TB_MIN_EIG_S2, TB_WIN_S, TriadBias, _chol3_solve

NS = 1_000_000_000
J = np.diag([0.0021, 0.0022, 0.0035])          # kg m^2, a 1U-like body


def _q_flight(R):
    """scipy rotation (body -> inertial) as the flight's scalar-first quaternion."""
    x, y, z, s = R.as_quat()
    return np.array([s, x, y, z])


def tumble(n_s, w0_deg_s, seed, beta_rad_s, fix_every=1, noise_rad_s=0.0):
    """A torque-free tumble (Euler's equations, 20 substeps per second, the rate held over each
    substep so the attitude is an exact product of rotations); yields (t_ns, gyro, q_fix or None)
    with the gyro sampled at each second's end, rate + bias (+ noise)."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed)
    w = rng.standard_normal(3)
    w *= math.radians(w0_deg_s) / np.linalg.norm(w)
    Jinv = np.linalg.inv(J)
    rows = []
    for k in range(1, n_s + 1):
        for _ in range(20):
            w = w + 0.05 * (Jinv @ -np.cross(w, J @ w))
            R = R * Rotation.from_rotvec(w * 0.05)
        g = w + beta_rad_s + noise_rad_s * rng.standard_normal(3)
        q = None
        if k % fix_every == 0:
            q = _q_flight(R) * (1.0 if k % 3 else -1.0)      # either sign of the TRIAD quaternion
        rows.append((k * NS, g, q, w.copy()))
    return rows


def fly(rows, tb=None, beta0=(0.0, 0.0, 0.0)):
    tb = tb or TriadBias(quat)
    for t_ns, g, q, _w in rows:
        tb.step(t_ns, unp.array(g), None if q is None else unp.array(q), list(beta0))
    return tb


def test_triad_bias_recovers_a_constant_bias_in_a_torque_free_tumble():
    beta = np.radians([0.8, -0.5, 0.3])
    rows = tumble(900, 3.0, seed=3, beta_rad_s=beta, fix_every=2, noise_rad_s=1e-4)
    tb = fly(rows)
    assert tb.valid and tb.n_sol > 30
    err_deg_s = np.degrees(np.linalg.norm(np.array(tb.beta) - beta))
    assert err_deg_s < 0.01, err_deg_s
    # its own reference started from a wrong bias and still converged: the residual rate it
    # leaves is far below the 1 deg/s the bias is
    assert np.degrees(np.linalg.norm(beta)) > 0.9


def _reference(rows, beta0):
    """The same estimator in matrix form (numpy/scipy), written from the derivation:
    A' = D A, M' = D M + I dt (D = exp(-[w dt]x), w = g - beta_ref), at a TRIAD TB_WIN_S on:
    phi = rotvec(A_triad A^T), N = l N + M^T M, y = l y + M^T phi + M^T M beta_ref."""
    A = t_fix = M = bref = None
    N = np.zeros((3, 3))
    y = np.zeros(3)
    beta = None
    t_prev = None
    for t_ns, g, q, _w in rows:
        if A is not None:
            dt = (t_ns - t_prev) / 1e9
            D = Rotation.from_rotvec(-(g - bref) * dt).as_matrix()
            A = D @ A
            M = D @ M + np.eye(3) * dt
        t_prev = t_ns
        if q is None:
            continue
        A_fix = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix().T
        if A is not None and t_ns - t_fix < TB_WIN_S * NS:
            continue
        if A is not None:
            phi = Rotation.from_matrix(A_fix @ A.T).as_rotvec()
            N = TB_LAMBDA * N + M.T @ M
            y = TB_LAMBDA * y + M.T @ phi + M.T @ M @ bref
            if np.linalg.eigvalsh(N)[0] > TB_MIN_EIG_S2:
                beta = np.linalg.solve(N, y)
        A, M, t_fix = A_fix, np.zeros((3, 3)), t_ns
        bref = np.array(beta0 if beta is None else beta, dtype=float)
    return beta


def test_triad_bias_is_the_matrix_form_least_squares():
    """Quaternion propagation and the inertial sum S (M = A(t_end) S) against the matrix recursion,
    with TRIADs every 3 s (the comparisons fall 21 s apart) and a noisy gyro."""
    beta = np.radians([-1.2, 0.4, 0.9])
    beta0 = np.radians([-0.7, 0.1, 0.5])
    rows = tumble(400, 6.0, seed=8, beta_rad_s=beta, fix_every=3, noise_rad_s=3e-4)
    tb = fly(rows, beta0=beta0)
    ref = _reference(rows, beta0)
    assert tb.valid and ref is not None
    # float32 arrays in the flight path against float64
    np.testing.assert_allclose(np.array(tb.beta), ref, atol=2e-5)


def test_triad_bias_waits_for_a_well_conditioned_normal_matrix():
    """Each 20-s window adds M^T M ~ (20 s)^2 I: the estimate exists only once
    N - TB_MIN_EIG_S2 I is positive definite, i.e. after the sixth window (sum 0.97^k 400 s^2)."""
    need = next(n for n in range(1, 50)
                if sum(TB_LAMBDA ** k for k in range(n)) * TB_WIN_S ** 2 > TB_MIN_EIG_S2)
    rows = tumble(int(TB_WIN_S) * (need + 1), 2.0, seed=5, beta_rad_s=np.radians([0.5, 0.5, -0.5]))
    tb = TriadBias(quat)
    solves = []
    for t_ns, g, q, _w in rows:
        tb.step(t_ns, unp.array(g), unp.array(q), [0.0, 0.0, 0.0])
        solves.append(tb.valid)
    first = solves.index(True)
    assert first == int(TB_WIN_S) * need, (first, need)


def test_triad_bias_gives_up_its_propagation_across_a_gap_and_restarts():
    """No TRIAD for more than TB_GAP_S (eclipse): the next TRIAD starts a new window instead of
    closing one across the gap; a reset forgets the estimate."""
    beta = np.radians([0.6, -0.3, 0.2])
    rows = tumble(600, 3.0, seed=6, beta_rad_s=beta)
    gap0, gap1 = 250, 250 + int(TB_GAP_S) + 30
    rows = [(t, g, None if gap0 <= k < gap1 else q, w) for k, (t, g, q, w) in enumerate(rows)]
    tb = TriadBias(quat)
    n_at = {}
    for k, (t_ns, g, q, _w) in enumerate(rows):
        tb.step(t_ns, unp.array(g), None if q is None else unp.array(q), [0.0, 0.0, 0.0])
        n_at[k] = tb.n_sol
    assert n_at[gap1] == n_at[gap0 - 1]                     # no solve across the gap
    assert n_at[gap1 + int(TB_WIN_S)] == n_at[gap1] + 1      # a fresh window 20 s later
    assert np.degrees(np.linalg.norm(np.array(tb.beta) - beta)) < 0.02
    tb.reset()
    assert not tb.valid and tb.step(rows[-1][0] + NS, unp.array(rows[-1][1]), None, [0.0, 0.0, 0.0]) is False


def test_triad_bias_survives_non_finite_gyro_and_wild_triads():
    """Non-finite gyro samples drop the propagation, a non-finite TRIAD is ignored (never raises
    in the flight loop), a TRIAD 90 deg off is one bad window the fading memory outlives."""
    rows = tumble(300, 3.0, seed=7, beta_rad_s=np.radians([0.4, 0.4, 0.4]))
    tb = TriadBias(quat)
    for k, (t_ns, g, q, _w) in enumerate(rows):
        if k % 37 == 0:
            g = np.array([math.nan, 0.0, math.inf])
        if k % 41 == 0 and q is not None:
            q = -q[[0, 2, 1, 3]]                             # a TRIAD 90 deg off (a bad Sun vector)
        if k % 43 == 0 and q is not None:
            q = np.array([math.nan, 0.0, 0.0, 1.0])         # a non-finite TRIAD: ignored, not propagated
        tb.step(t_ns, unp.array(g), None if q is None else unp.array(q), [0.0, 0.0, 0.0])
    assert all(math.isfinite(b) for b in tb.beta)
    assert tb.valid


def test_chol3_solve_against_numpy():
    rng = np.random.default_rng(2)
    for _ in range(20):
        A = rng.standard_normal((3, 3))
        A = A @ A.T + 0.1 * np.eye(3)
        r = rng.standard_normal(3)
        a = [A[0, 0], A[0, 1], A[0, 2], A[1, 1], A[1, 2], A[2, 2]]
        out = [0.0, 0.0, 0.0]
        assert _chol3_solve(a, r, 0.0, out)
        np.testing.assert_allclose(out, np.linalg.solve(A, r), rtol=1e-9)
        lo = np.linalg.eigvalsh(A)[0]
        assert _chol3_solve(a, r, 0.99 * lo, None) and not _chol3_solve(a, r, 1.01 * lo, None)
    assert not _chol3_solve([1.0, 2.0, 0.0, 1.0, 0.0, 1.0], [1.0, 1.0, 1.0], 0.0, None)   # indefinite
