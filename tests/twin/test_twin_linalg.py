"""ulab linear algebra on the twin: ulab's algorithms, float32, ABSOLUTE 1.2e-7 epsilon.

References are numpy/scipy float64 (LAPACK); the device behaviour being reproduced is
ulab-on-circuitpython.md §3 (measured on ulab 6.5.3 float32).
"""

import time

import numpy
import pytest
import scipy.linalg

from ulab import numpy as np
from ulab.scipy import linalg as slinalg

RNG = numpy.random.default_rng(20240601)


def U(a):
    return np.array(numpy.asarray(a, dtype=float).tolist())


def N(a):
    return numpy.asarray(a, dtype=numpy.float64)


def rtr_error(A64, r):
    R = N(r)
    ref = A64.T @ A64
    return numpy.linalg.norm(R.T @ R - ref) / numpy.linalg.norm(ref)


# --- qr ------------------------------------------------------------------------------
def test_qr_scale_one_matches_float64():
    A = RNG.random((66, 33))
    q, r = np.linalg.qr(U(A))
    assert q.shape == (66, 33) and r.shape == (33, 33)
    assert rtr_error(A, r) < 5e-6
    assert numpy.abs(N(q) @ N(r) - A).max() < 1e-5
    assert numpy.abs(N(q).T @ N(q) - numpy.eye(33)).max() < 1e-5
    # only rounding residue below the absolute epsilon stays below the diagonal
    assert numpy.abs(numpy.tril(N(r), -1)).max() < 1.2e-7


def test_qr_corrupted_at_scale_1e7_as_on_device():
    """Device: 57 % at uniform scale 1e-7 (66x33); several % to >50 % depending on the matrix."""
    A = RNG.random((66, 33)) * 1e-7
    q, r = np.linalg.qr(U(A))
    err = rtr_error(A, r)
    assert err > 0.05, err
    # small entries (< 1.2e-7) are left below the diagonal: R is not even triangular
    assert numpy.abs(numpy.tril(N(r), -1)).max() > 1e-9
    # LAPACK in float32 is fine at that scale: the corruption is ulab's absolute epsilon
    r32 = numpy.linalg.qr(A.astype(numpy.float32), mode="r")
    assert rtr_error(A, r32) < 1e-5


def test_qr_small_column_block_corrupts_its_block_only():
    A = RNG.random((40, 12))
    A[:, 8:] *= 1e-7
    r = N(np.linalg.qr(U(A))[1])
    ref = A.T @ A
    P = r.T @ r
    big = numpy.linalg.norm(P[:8, :8] - ref[:8, :8]) / numpy.linalg.norm(ref[:8, :8])
    small = numpy.linalg.norm(P[8:, 8:] - ref[8:, 8:]) / numpy.linalg.norm(ref[8:, 8:])
    assert big < 1e-5
    assert small > 0.05, small
    # column normalisation (the documented fix) restores float32 accuracy
    d = numpy.linalg.norm(A, axis=0)
    r2 = N(np.linalg.qr(U(A / d))[1]) * d
    assert rtr_error(A, r2) < 5e-6


def test_qr_modes_and_wide_matrices():
    A = U(RNG.random((5, 3)))
    q, r = np.linalg.qr(A, mode="complete")
    assert q.shape == (5, 5) and r.shape == (5, 3)
    for mode in ("r", "raw", "economic"):
        with pytest.raises(ValueError, match="mode must be complete, or reduced"):
            np.linalg.qr(A, mode=mode)
    W = U(RNG.random((3, 5)))
    with pytest.raises(ValueError, match="use mode='complete'"):
        np.linalg.qr(W)
    q, r = np.linalg.qr(W, mode="complete")
    assert numpy.abs(N(q) @ N(r) - N(W)).max() < 1e-5
    with pytest.raises(ValueError, match="2D"):
        np.linalg.qr(np.zeros(3))


def test_qr_row_signs_follow_ulabs_rotation_not_lapack():
    A = RNG.random((6, 4)) + 0.5
    r = N(np.linalg.qr(U(A))[1])
    r_np = numpy.linalg.qr(A, mode="r")
    assert numpy.allclose(numpy.abs(numpy.diag(r)), numpy.abs(numpy.diag(r_np)), rtol=1e-5)
    # ulab's [[c, s], [s, -c]] rotation gives a negative R[0, 0] for a positive first column
    assert r[0, 0] < 0 < -r_np[0, 0] or r[0, 0] < 0


def test_qr_66x33_is_vectorised():
    """The shim's Givens QR is vectorised per rotation, not an element loop in Python: a 66x33
    QR costs well under 0.3 s of this process's CPU time (an element loop takes seconds).  CPU
    time, not wall time, so a loaded machine does not fail it."""
    A = U(RNG.random((66, 33)))
    np.linalg.qr(A)
    t = time.process_time()
    for _ in range(3):
        np.linalg.qr(A)
    dt = (time.process_time() - t) / 3
    assert dt < 0.3, "qr 66x33 took %.1f ms of CPU" % (dt * 1e3)


# --- inv / det --------------------------------------------------------------------------
def test_inv_and_det_match_float64():
    M = RNG.standard_normal((6, 6)) + 4 * numpy.eye(6)
    assert numpy.abs(N(np.linalg.inv(U(M))) - numpy.linalg.inv(M)).max() < 1e-5
    assert np.linalg.det(U(M)) == pytest.approx(numpy.linalg.det(M), rel=1e-5)
    assert type(np.linalg.det(U(M))) is float


def test_inv_of_tiny_but_well_conditioned_matrix_is_singular():
    with pytest.raises(ValueError, match="input matrix is singular"):
        np.linalg.inv(np.eye(3) * 1e-8)
    assert numpy.allclose(numpy.linalg.inv(numpy.eye(3) * 1e-8), numpy.eye(3) * 1e8)   # LAPACK is fine
    assert np.linalg.det(np.eye(3) * 1e-8) == 0.0   # ulab's det returns 0.0 instead of raising


def test_inv_swaps_rows_only_for_tiny_pivots():
    # zero pivot -> swap works
    P = U([[0.0, 1.0], [1.0, 0.0]])
    assert N(np.linalg.inv(P)).tolist() == [[0.0, 1.0], [1.0, 0.0]]
    # small-but-not-tiny pivot is used as is (no partial pivoting): accuracy is lost
    M = numpy.array([[3e-7, 1.0], [1.0, 1.0]])
    ref = numpy.linalg.inv(M)
    err_ulab = numpy.abs(N(np.linalg.inv(U(M))) - ref).max()
    err_lapack32 = numpy.abs(numpy.linalg.inv(M.astype(numpy.float32)) - ref).max()
    assert err_ulab > 10 * err_lapack32, (err_ulab, err_lapack32)


def test_inv_rejects_non_square_and_non_finite():
    with pytest.raises(ValueError, match="square"):
        np.linalg.inv(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="inf or nan"):
        np.linalg.inv(U([[1.0, float("nan")], [0.0, 1.0]]))


# --- cholesky ---------------------------------------------------------------------------
def test_cholesky_lower_matches_numpy():
    B = RNG.standard_normal((5, 5))
    S = B @ B.T + numpy.eye(5)
    S = (S + S.T) / 2
    L = N(np.linalg.cholesky(U(S)))
    assert numpy.abs(numpy.triu(L, 1)).max() == 0.0
    assert numpy.abs(L - numpy.linalg.cholesky(S)).max() < 1e-5


def test_cholesky_absolute_asymmetry_check():
    S = numpy.array([[4.0, 1.0], [1.0 + 2e-7, 3.0]])
    with pytest.raises(ValueError, match="input matrix is asymmetric"):
        np.linalg.cholesky(U(S))
    numpy.linalg.cholesky(S)    # numpy does not check
    # large-valued float32 matrices fail from rounding alone (km^2-scale covariance)
    F = U(RNG.standard_normal((4, 4)))
    B = RNG.standard_normal((4, 4)) * 1e3
    P = U(B @ B.T + 1e6 * numpy.eye(4))
    C = np.dot(np.dot(F, P), F.T)          # F P F^T in float32, as on the board
    assert numpy.abs(N(C) - N(C).T).max() > 1.2e-7
    with pytest.raises(ValueError, match="asymmetric"):
        np.linalg.cholesky(C)
    np.linalg.cholesky((C + C.T) * 0.5)    # the documented fix: symmetrise first


def test_cholesky_not_positive_definite():
    with pytest.raises(ValueError, match="matrix is not positive definite"):
        np.linalg.cholesky(U([[1.0, 2.0], [2.0, 1.0]]))


# --- eig -------------------------------------------------------------------------------
def test_eig_symmetric_unsorted_values_then_vectors():
    vals, vecs = np.linalg.eig(U(numpy.diag([3.0, 1.0, 2.0])))
    assert vals.tolist() == [3.0, 1.0, 2.0]             # unsorted (numpy eigh sorts)
    B = RNG.standard_normal((5, 5))
    S = (B + B.T) / 2
    vals, vecs = np.linalg.eig(U(S))
    assert numpy.allclose(numpy.sort(N(vals)), numpy.linalg.eigvalsh(S), atol=1e-5)
    V = N(vecs)
    # ulab's Jacobi stops at |off-diagonal| < 1.2e-7; its vectors are good to ~1e-4
    assert numpy.abs(S @ V - V * N(vals)).max() < 1e-3
    assert numpy.abs(V.T @ V - numpy.eye(5)).max() < 1e-3


def test_eig_iteration_cap_counts_like_ulabs_do_while(monkeypatch):
    """ulab's Jacobi loop is do { iterations--; ...; if converged break; rotate } while (iterations > 0)
    and raises when 0 are left. A 2x2 needs one rotation, then one more pass to see convergence:
    2 passes. With a cap of 2 it raises although converged; with 3 it succeeds."""
    from ulab import _linalg
    A = U([[2.0, 1.0], [1.0, 3.0]])
    monkeypatch.setattr(_linalg, "JACOBI_MAX", 0.5)          # cap = 0.5 * 2 * 2 = 2 passes
    with pytest.raises(ValueError, match="iterations did not converge"):
        np.linalg.eig(A)
    monkeypatch.setattr(_linalg, "JACOBI_MAX", 0.75)         # cap = 3 passes
    vals, _ = np.linalg.eig(A)
    assert numpy.allclose(numpy.sort(N(vals)), numpy.linalg.eigvalsh([[2.0, 1.0], [1.0, 3.0]]), atol=1e-6)


def test_eig_rejects_asymmetric():
    with pytest.raises(ValueError, match="input matrix is asymmetric"):
        np.linalg.eig(U([[1.0, 2.0], [0.0, 1.0]]))


# --- norm ------------------------------------------------------------------------------
def test_norm():
    v = RNG.standard_normal(50)
    assert np.linalg.norm(U(v)) == pytest.approx(numpy.linalg.norm(v), rel=2e-6)
    M = RNG.standard_normal((4, 3))
    assert numpy.allclose(N(np.linalg.norm(U(M), axis=0)), numpy.linalg.norm(M, axis=0), rtol=2e-6)
    assert np.linalg.norm([3, 4]) == 5.0
    with pytest.raises(TypeError, match="no ord="):
        np.linalg.norm(U(v), ord=1)


# --- scipy.linalg ----------------------------------------------------------------------
def test_solve_triangular_default_is_lower():
    A = RNG.standard_normal((4, 4)) + 4 * numpy.eye(4)
    b = RNG.standard_normal(4)
    x = N(slinalg.solve_triangular(U(A), U(b)))         # ulab default lower=True
    assert numpy.allclose(x, scipy.linalg.solve_triangular(A, b, lower=True), rtol=1e-5, atol=1e-6)
    assert not numpy.allclose(x, scipy.linalg.solve_triangular(A, b), rtol=1e-3)   # scipy default is upper
    xu = N(slinalg.solve_triangular(U(A), U(b), lower=False))
    assert numpy.allclose(xu, scipy.linalg.solve_triangular(A, b, lower=False), rtol=1e-5, atol=1e-6)


def test_solve_triangular_rejects_views_matrix_rhs_and_tiny_diagonal():
    L = U(numpy.tril(RNG.random((3, 3))) + numpy.eye(3))
    b = U([1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="input must be a dense ndarray"):
        slinalg.solve_triangular(L.T, b, lower=False)
    x = slinalg.solve_triangular(L.T.copy(), b, lower=False)   # the documented fix
    assert numpy.allclose(N(L).T @ N(x), N(b), atol=1e-5)
    with pytest.raises(TypeError, match="input must be a dense ndarray"):
        slinalg.solve_triangular(L, np.eye(3)[:, 0])
    with pytest.raises(ValueError, match="must be a vector"):
        slinalg.solve_triangular(L, np.eye(3))
    with pytest.raises(ValueError, match="input matrix is singular"):
        slinalg.solve_triangular(np.eye(3) * 1e-8, b)
    with pytest.raises(TypeError, match="first two arguments must be ndarrays"):
        slinalg.solve_triangular(L, [1.0, 2.0, 3.0])


def test_cho_solve_takes_L_directly():
    B = RNG.standard_normal((4, 4))
    S = B @ B.T + numpy.eye(4)
    S = (S + S.T) / 2
    b = RNG.standard_normal(4)
    L = np.linalg.cholesky(U(S))
    x = N(slinalg.cho_solve(L, U(b)))
    assert numpy.allclose(x, numpy.linalg.solve(S, b), rtol=1e-4, atol=1e-5)
    with pytest.raises(TypeError, match="takes L directly"):
        slinalg.cho_solve((L, True), U(b))


def test_norm_running_mean_rounding_like_ulab():
    # dot += (v*v - dot)/count in float32: a unit quaternion does not come out as exactly 1
    n = np.linalg.norm(np.array([1.0, 0.0, 0.0, 0.0]))
    assert n != 1.0 and abs(n - 1.0) < 5e-7
