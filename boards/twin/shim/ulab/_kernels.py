"""numba kernels for the shim's element-by-element float32 recurrences.

ulab reduces with running means (``RUN_MEAN`` / Welford), one element at a
time, in float32; the shim reproduces that order exactly, which as numpy-scalar
Python loops cost ~1 us per element (a 33x33 ``np.sum`` took 3 ms). These
kernels are the same loops compiled: every operation is a float32 operation
rounded on its own (numba's default ``fastmath=False``: no fused multiply-add),
so the results are bit-identical to the reference loops in ``_numpy_impl`` and
``_linalg`` (``tests/twin/test_twin_functions.py`` compares them).
"""
import numpy as _np
from numba import njit


@njit(cache=True)
def run_mean_sq(v):
    """ulab norm: dot += (v*v - dot) / count over the 1-D float32 ``v``; returns dot (float32)."""
    dot = _np.float32(0.0)
    for k in range(v.shape[0]):
        x = v[k]
        dot = dot + (x * x - dot) / _np.float32(k + 1)
    return dot


@njit(cache=True)
def welford_rows(x, std):
    """Running mean (and Welford S when std) down axis 0 of the 2-D float32 ``x`` -> (M, S)."""
    n, m = x.shape
    M = _np.zeros(m, _np.float32)
    S = _np.zeros(m, _np.float32)
    for i in range(n):
        d = _np.float32(i + 1)
        for j in range(m):
            v = x[i, j]
            mj = M[j]
            mm = mj + (v - mj) / d
            if std:
                S[j] = S[j] + (v - mj) * (v - mm)
            M[j] = mm
    return M, S


@njit(cache=True)
def tri_solve(a, b, lower):
    """ulab solve_triangular's substitution on float32 ``a`` (n x n) and ``b`` (n): each row's
    sum of a[i, k] x[k] accumulated in order, then x[i] = (b[i] - sum) / a[i, i], all float32
    (the reference is _linalg._tri_solve_loop)."""
    n = a.shape[0]
    x = _np.zeros(n, _np.float32)
    for t in range(n):
        i = t if lower else n - 1 - t
        s = _np.float32(0.0)
        if lower:
            for k in range(i):
                s = s + a[i, k] * x[k]
        else:
            for k in range(i + 1, n):
                s = s + a[i, k] * x[k]
        x[i] = (b[i] - s) / a[i, i]
    return x


@njit(cache=True)
def tri_solve_checked(a, b, lower, eps):
    """solve_triangular's singular check (some |a[i, i]| < eps, float32) then tri_solve; a
    zero-length result when singular."""
    n = a.shape[0]
    for i in range(n):
        if abs(a[i, i]) < eps:
            return _np.zeros(0, _np.float32)
    return tri_solve(a, b, lower)


@njit(cache=True)
def cholesky_lower(La):
    """ulab cholesky's loop, in place on the float32 ``La`` (upper triangle already zeroed):
    row by row, sum = L[i, j] - L[i, k] L[j, k] (k < j, in order), sqrt on the diagonal, else
    sum / L[j, j]. Returns the first row whose pivot is not > 0, or -1 (the reference is
    _linalg._cholesky_loop)."""
    N = La.shape[0]
    for i in range(N):
        for j in range(i + 1):
            s = La[i, j]
            for k in range(j):
                s = s - La[i, k] * La[j, k]
            if i == j:
                if not s > _np.float32(0.0):
                    return i
                La[i, i] = _np.sqrt(s)
            else:
                La[i, j] = s / La[j, j]
    return -1


@njit(cache=True)
def seqdot(x, y):
    """ulab dot's float32 product of ``x`` (m x k) and ``y`` (k x n), k >= 1: each entry the sum
    of x[i, t] y[t, j] accumulated in order t = 0 .. k-1 starting from the first product, every
    product and sum rounded to float32 (the reference is _numpy_impl._seqdot_ref: a float32
    cumsum over the products)."""
    m, k = x.shape
    n = y.shape[1]
    out = _np.empty((m, n), _np.float32)
    for i in range(m):
        for j in range(n):
            s = x[i, 0] * y[0, j]
            for t in range(1, k):
                s = s + x[i, t] * y[t, j]
            out[i, j] = s
    return out


@njit(cache=True)
def asym_zero_upper(La, eps):
    """cholesky's checks on the float32 square ``La``: True when some |L[i, j] - L[j, i]| > eps
    (i < j; then ``La`` is unchanged), else the strict upper triangle is zeroed and False."""
    N = La.shape[0]
    for i in range(N):
        for j in range(i + 1, N):
            if abs(La[i, j] - La[j, i]) > eps:
                return True
    for i in range(N):
        for j in range(i + 1, N):
            La[i, j] = 0.0
    return False


@njit(cache=True)
def s30_bits(u):
    """The device's 30-bit scalars of the float32 values whose bits are the uint32 ``u`` (1-D):
    the two low bits cleared, inf and nan kept (the reference is _core.s30, one value at a time);
    returns the new bits."""
    n = u.shape[0]
    out = _np.empty(n, _np.uint32)
    for i in range(n):
        b = u[i]
        if (b & _np.uint32(0x7F800000)) != _np.uint32(0x7F800000):
            b = b & _np.uint32(0xFFFFFFFC)
        out[i] = b
    return out


@njit(cache=True, error_model="numpy")
def gauss_jordan(data, unit, eps):
    """ulab's linalg_invert_matrix on the float32 ``data`` (N x N, overwritten) with ``unit`` the
    float32 identity: Gauss-Jordan, a row swap only when |pivot| < eps (with the first later row
    whose entry is not < eps), for each pivot m every other row r gets ratio = data[r, m] /
    data[m, m] and data[r] -= ratio * data[m], unit[r] -= ratio * unit[m] (each product and
    difference a float32), then unit /= the diagonal.  Returns False (singular) or True, the
    inverse in ``unit`` (the reference is _linalg._invert)."""
    N = data.shape[0]
    for m in range(N):
        if abs(data[m, m]) < eps:
            m1 = m + 1
            while m1 < N:
                if not abs(data[m1, m]) < eps:
                    for j in range(N):
                        t = data[m, j]
                        data[m, j] = data[m1, j]
                        data[m1, j] = t
                        t = unit[m, j]
                        unit[m, j] = unit[m1, j]
                        unit[m1, j] = t
                    break
                m1 += 1
            if m1 >= N:
                return False
        p = data[m, m]
        for r in range(N):
            if r == m:
                continue
            ratio = data[r, m] / p
            for j in range(N):
                data[r, j] = data[r, j] - ratio * data[m, j]
                unit[r, j] = unit[r, j] - ratio * unit[m, j]
    for r in range(N):
        d = data[r, r]
        for j in range(N):
            unit[r, j] = unit[r, j] / d
    return True


def warm():
    """Load every compiled form the shim calls (from numba's cache; compiled once per machine)
    with throw-away arguments of the types and layouts the shim passes.  The mission runner does
    this before it freezes the desktop's objects out of the garbage collector's scans
    (gc.freeze): numba's objects made by a first call later would stay tracked, and the flight
    loop's gc.collect() every cycle would walk them (10,000 objects, ~1 ms a cycle)."""
    f = _np.float32
    c2 = _np.zeros((3, 3), f)
    forms = {"C": c2, "F": _np.zeros((4, 3), f).T, "A": _np.zeros((3, 6), f)[:, ::2]}
    for x in forms.values():
        for y in forms.values():
            seqdot(x, y)
    v = _np.zeros(3, f)
    run_mean_sq(v)
    welford_rows(c2, True)
    tri_solve(_np.eye(3, dtype=f), v, True)
    tri_solve_checked(_np.eye(3, dtype=f), v, True, f(1.2e-7))
    cholesky_lower(_np.eye(3, dtype=f))
    asym_zero_upper(_np.eye(3, dtype=f), f(1.2e-7))
    s30_bits(v.view(_np.uint32))
    gauss_jordan(_np.eye(3, dtype=f), _np.eye(3, dtype=f), 1.2e-7)
