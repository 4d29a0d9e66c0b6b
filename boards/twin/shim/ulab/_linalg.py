"""ulab 6.5.3 linear algebra, re-implemented in float32 with ulab's algorithms.

Each routine follows ulab's C code (code/numpy/linalg/linalg.c, linalg_tools.c,
code/scipy/linalg/linalg.c): the same loop order, the same ABSOLUTE tolerance
LINALG_EPSILON = 1.2e-7, float32 arithmetic, and the same error messages.
Inner loops over a row are vectorised with numpy float32 operations (the same
elementwise products; sums that ulab accumulates sequentially are accumulated
sequentially with cumsum).
"""

import numpy as _np

from ._core import ndarray, FLOAT, s30, LINALG_EPSILON as EPS
from . import _kernels
from boards.twin import heap as _heap

_W = ndarray._wrap
_f32 = _np.float32
ONE = _f32(1.0)
JACOBI_MAX = 20


def _nd(x, name):
    if not isinstance(x, ndarray):
        raise TypeError("%s: argument must be an ndarray, got %s" % (name, type(x).__name__))
    return x


def _square(x, name):
    _nd(x, name)
    if x._a.ndim != 2 or x._a.shape[0] != x._a.shape[1]:
        raise ValueError("input must be square matrix (%s got shape %r)" % (name, x.shape))
    return x._a.astype(_np.float32)


def _finite(a, name):
    if not _np.isfinite(a).all():
        raise ValueError("%s: input contains inf or nan" % name)


# --- qr --------------------------------------------------------------------------
def qr(A, mode="reduced"):
    """Givens-rotation QR as ulab: always builds the full m×m Q; returns (Q, R)."""
    _nd(A, "qr")
    if mode not in ("reduced", "complete"):
        raise ValueError("mode must be complete, or reduced")
    if A._a.ndim != 2:
        raise ValueError("operation is defined for 2D arrays only")
    m, n = A._a.shape
    Qo = _W(_np.zeros((m, m), dtype=_np.float32), FLOAT)      # charged: full m×m Q
    Ro = _W(_np.array(A._a, dtype=_np.float32, order="C"), FLOAT)
    _heap.transient(16)   # shape vector
    # work on W = [R | Q^T]: a row rotation of W updates R (rows) and Q (columns) at once
    W = _np.zeros((m, n + m), dtype=_np.float32)
    W[:, :n] = Ro._a
    W[:, n:] = _np.eye(m, dtype=_np.float32)
    absf = abs
    for j in range(n):
        col = W[:, j]
        for i in range(m - 1, j, -1):
            rij = col[i]
            rim = col[i - 1]
            if absf(rij) < EPS:
                c = ONE if rim >= 0 else -ONE
                s = _f32(0.0)
            elif absf(rim) < EPS:
                c = _f32(0.0)
                s = -ONE if rij >= 0 else ONE
            elif absf(rim) > absf(rij):
                t = rij / rim
                u = _np.sqrt(ONE + t * t)
                c = -ONE / u
                s = c * t
            else:
                t = rim / rij
                u = _np.sqrt(ONE + t * t)
                s = -ONE / u
                c = s * t
            if s == 0 and c == ONE:
                # rotation [[1, 0], [0, -1]]: row i just changes sign
                W[i] = -W[i]
                continue
            r1 = W[i - 1]
            r2 = W[i]
            a = c * r1 + s * r2
            W[i] = s * r1 - c * r2
            W[i - 1] = a
    Ro._a[...] = W[:, :n]
    Qo._a[...] = W[:, n:].T
    if mode == "complete":
        return Qo, Ro
    # ulab's 'reduced' sizing: k = max(m, n) - min(m, n); keeps m - k columns of Q and rows of R
    k = max(m, n) - min(m, n)
    keep = m - k
    if keep <= 0:
        raise ValueError("qr 'reduced' of a %dx%d (wide, n >= 2m) matrix fails on ulab 6.5.3: use mode='complete'"
                         % (m, n))
    if m < n:
        raise ValueError("qr 'reduced' of a wide %dx%d matrix returns only %d rows of R on ulab 6.5.3 (bug): "
                         "use mode='complete'" % (m, n, keep))
    q = _W(_np.ascontiguousarray(Qo._a[:, :keep]), FLOAT)
    r = _W(_np.ascontiguousarray(Ro._a[:keep, :]), FLOAT)
    del Qo, Ro
    return q, r


# --- inv / det -----------------------------------------------------------------
_EPS32 = _np.float32(EPS)      # |pivot| < eps is a float32 comparison in _invert (numpy scalars)


def _invert(data):
    """linalg_invert_matrix: Gauss–Jordan, swap only when |pivot| < eps. Returns None if singular.
    The reference of the compiled _kernels.gauss_jordan that inv() calls (the same numbers)."""
    N = data.shape[0]
    unit = _np.eye(N, dtype=_np.float32)
    for m in range(N):
        if abs(data[m, m]) < EPS:
            m1 = m + 1
            while m1 < N:
                if not abs(data[m1, m]) < EPS:
                    data[[m, m1]] = data[[m1, m]]
                    unit[[m, m1]] = unit[[m1, m]]
                    break
                m1 += 1
            if m1 >= N:
                return None
        rows = _np.arange(N) != m
        ratio = (data[rows, m] / data[m, m]).astype(_np.float32)
        data[rows] -= ratio[:, None] * data[m][None, :]
        unit[rows] -= ratio[:, None] * unit[m][None, :]
    d = _np.diagonal(data).copy()
    unit /= d[:, None]
    return unit


def inv(A):
    a = _square(A, "inv")
    _finite(a, "inv")
    out = _W(_np.array(a, dtype=_np.float32, order="C"), FLOAT)
    N = a.shape[0]
    tok = _heap.charge(_heap.block_round(4 * N * N))       # the m_new'd unit matrix
    try:
        unit = _np.eye(N, dtype=_np.float32)
        res = unit if _kernels.gauss_jordan(out._a, unit, _EPS32) else None   # compiled _invert
    finally:
        _heap.free(tok, _heap.block_round(4 * N * N))
    if res is None:
        raise ValueError("input matrix is singular")
    out._a[...] = res
    return out


def det(A):
    tmp = _square(A, "det").copy()
    _finite(tmp, "det")
    N = tmp.shape[0]
    nb = _heap.block_round(4 * N * N)
    tok = _heap.charge(nb)
    try:
        sign = ONE
        with _np.errstate(all="ignore"):
            for m in range(N - 1):
                if abs(tmp[m, m]) < EPS:
                    m1 = m + 1
                    while m1 < N:
                        if not abs(tmp[m1, m]) < EPS:
                            tmp[[m, m1]] = tmp[[m1, m]]
                            sign = -sign
                            break
                        m1 += 1
                    if m1 >= N:
                        return 0.0
                rows = _np.arange(N) != m
                c = (tmp[rows, m] / tmp[m, m]).astype(_np.float32)
                tmp[rows] -= c[:, None] * tmp[m][None, :]
            d = sign
            for m in range(N):
                d = _f32(d * tmp[m, m])
    finally:
        _heap.free(tok, nb)
    return s30(d)


# --- cholesky ------------------------------------------------------------------
def cholesky(A):
    a = _square(A, "cholesky")
    _finite(a, "cholesky")
    L = _W(_np.array(a, dtype=_np.float32, order="C"), FLOAT)
    La = L._a
    # |a_ij - a_ji| > eps anywhere above the diagonal -> asymmetric; else the upper triangle
    # zeroed (compiled; the numpy form was La[iu] - La.T[iu] on triu_indices(N, 1))
    if _kernels.asym_zero_upper(La, EPS):
        raise ValueError("input matrix is asymmetric")
    with _np.errstate(all="ignore"):
        if _kernels.cholesky_lower(La) >= 0:            # compiled; _cholesky_loop is the reference
            raise ValueError("matrix is not positive definite")
    return L


def _cholesky_loop(La):
    """Reference of the compiled cholesky loop (numpy float32, same operations in the same order)."""
    N = La.shape[0]
    # ulab loops row by row: sum = L[i,j]; sum -= L[i,k] L[j,k] (k < j, in order); diagonal sqrt, else / L[j,j].
    # Every entry needs only entries left of it, so computing column by column gives the same float32
    # operations in the same order (and the same first failing pivot).
    with _np.errstate(all="ignore"):
        for j in range(N):
            if j:
                prod = La[j:, :j] * La[j, :j][None, :]
                seq = _np.concatenate((La[j:, j:j + 1], -prod), axis=1)
                s = _np.cumsum(seq, axis=1, dtype=_np.float32)[:, -1]
            else:
                s = La[j:, 0].copy()
            if not s[0] > 0:
                raise ValueError("matrix is not positive definite")
            d = _np.sqrt(s[0])
            La[j, j] = d
            La[j + 1:, j] = s[1:] / d
    return La


# --- eig (Jacobi) ----------------------------------------------------------------
def eig(A):
    """Jacobi rotations as ulab; symmetric only; returns (eigenvalues, eigenvectors), unsorted."""
    a = _square(A, "eig")
    _finite(a, "eig")
    S = a.shape[0]
    M_ = _np.array(a, dtype=_np.float32)
    if S > 1:
        iu = _np.triu_indices(S, 1)
        if _np.any(_np.abs(M_[iu] - M_.T[iu]) > EPS):
            raise ValueError("input matrix is asymmetric")
    vecs = _W(_np.eye(S, dtype=_np.float32), FLOAT)
    nb = _heap.block_round(4 * S * S)
    tok = _heap.charge(nb)   # working copy of the matrix
    try:
        V = vecs._a
        iters = JACOBI_MAX * S * S
        iu = _np.triu_indices(S, 1) if S > 1 else None
        with _np.errstate(all="ignore"):
            while S > 1:
                iters -= 1
                off = _np.abs(M_[iu])
                off = _np.where(off > EPS, off, _f32(0.0))
                k = int(_np.argmax(off))
                if off[k] == 0:
                    # ulab's do-while has already counted this pass: converging on the last allowed
                    # iteration still returns 0 iterations left, i.e. "did not converge"
                    if iters <= 0:
                        raise ValueError("iterations did not converge")
                    break
                P, Q = int(iu[0][k]), int(iu[1][k])
                w = (M_[Q, Q] - M_[P, P]) / (_f32(2.0) * M_[P, Q])
                if w > 0:
                    t = _np.sqrt(w * w + ONE) - w
                else:
                    t = -ONE * (_np.sqrt(w * w + ONE) + w)
                s = t / _np.sqrt(t * t + ONE)
                c = ONE / _np.sqrt(t * t + ONE)
                tau = (ONE - c) / s
                M_[P, P] = M_[P, P] - t * M_[P, Q]
                M_[Q, Q] = M_[Q, Q] + t * M_[P, Q]
                M_[P, Q] = M_[Q, P] = 0
                ks = _np.ones(S, dtype=bool)
                ks[P] = ks[Q] = False
                aMk = M_[P, ks].copy()
                aNk = M_[Q, ks].copy()
                M_[P, ks] = aMk - s * (aNk + tau * aMk)
                M_[Q, ks] = aNk + s * (aMk - tau * aNk)
                M_[ks, P] = M_[P, ks]
                M_[ks, Q] = M_[Q, ks]
                vm = V[:, P].copy()
                vn = V[:, Q].copy()
                V[:, P] = c * vm - s * vn
                V[:, Q] = s * vm + c * vn
                if iters <= 0:
                    raise ValueError("iterations did not converge")
    finally:
        _heap.free(tok, nb)
    vals = _W(_np.ascontiguousarray(_np.diagonal(M_)).astype(_np.float32), FLOAT)
    return vals, vecs


# --- norm ------------------------------------------------------------------------
def norm(x, axis=None, **kwargs):
    if kwargs:
        raise TypeError("norm() got unexpected keyword(s) %s: ulab's norm has no ord= (2-norm/Frobenius only)"
                        % ", ".join(sorted(kwargs)))
    if isinstance(x, ndarray):
        a = x._a.astype(_np.float32)
    elif isinstance(x, (list, tuple, range)):
        from ._numpy_impl import _nested
        a = _nested(x).astype(_np.float32)
    else:
        raise TypeError("norm: argument must be an ndarray or an iterable")
    # ulab's running mean: dot += (v*v - dot) / count; result sqrt(dot * n), all in float32
    if axis is None:
        v = _np.ascontiguousarray(a.ravel())
        with _np.errstate(all="ignore"):
            dot = _f32(_kernels.run_mean_sq(v))     # compiled; _norm_loop is the reference
            return s30(_np.sqrt(dot * _f32(v.size)))
    if not isinstance(axis, int) or not -a.ndim <= axis < a.ndim:
        raise ValueError("wrong axis index")
    a = _np.moveaxis(a, axis, 0)
    dot = _np.zeros(a.shape[1:], dtype=_np.float32)
    with _np.errstate(all="ignore"):
        for k in range(a.shape[0]):
            x = a[k]
            dot = dot + (x * x - dot) / _f32(k + 1)
        r = _np.sqrt(dot * _f32(a.shape[0]))
    return _W(_np.ascontiguousarray(r).astype(_np.float32), FLOAT)


def _norm_loop(v):
    """Reference of the compiled accumulation in norm (numpy float32 scalars, same order)."""
    dot = _f32(0.0)
    with _np.errstate(all="ignore"):
        for k in range(v.size):
            x = v[k]
            dot = dot + (x * x - dot) / _f32(k + 1)
    return dot


# --- scipy.linalg ------------------------------------------------------------------
def _dense(x):
    return x._a.flags["C_CONTIGUOUS"]


def _seq_sum(v):
    if v.size == 0:
        return _f32(0.0)
    return _np.cumsum(v, dtype=_np.float32)[-1]


def solve_triangular(A, b, lower=True):
    """ulab scipy.linalg.solve_triangular(A, b, lower=True): dense A, vector b."""
    if not isinstance(A, ndarray) or not isinstance(b, ndarray):
        raise TypeError("first two arguments must be ndarrays")
    if not _dense(A) or not _dense(b):
        raise TypeError("input must be a dense ndarray (a transpose, column slice or strided slice is a view: "
                        "copy() it first)")
    a = A._a
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError("first argument must be a square matrix")
    if b._a.ndim != 1:
        raise ValueError("b must be a vector: ulab walks b as one vector along its last axis "
                         "(solve a matrix right-hand side column by column, each column copy()'d)")
    n = a.shape[0]
    if b._a.shape[0] != n:
        raise ValueError("shapes do not match: A is %dx%d, b has length %d" % (n, n, b._a.shape[0]))
    a = a.astype(_np.float32, copy=False)
    bb = b._a.astype(_np.float32, copy=False)
    # the singular check (|a[i, i]| < eps, float32) and the substitution in one compiled call;
    # the result is the kernel's new dense vector (charged as the zeros(n) ulab allocates)
    x = _kernels.tri_solve_checked(a, bb, bool(lower), _EPS32)
    if x.shape[0] != n:
        raise ValueError("input matrix is singular")
    return _W(x, FLOAT)


def _tri_solve_loop(a, bb, lower):
    """Reference of the compiled substitution in solve_triangular (numpy float32, same order)."""
    n = a.shape[0]
    x = _np.zeros(n, dtype=_np.float32)
    with _np.errstate(all="ignore"):
        if lower:
            for i in range(n):
                s = _seq_sum(a[i, :i] * x[:i])
                x[i] = (bb[i] - s) / a[i, i]
        else:
            for i in range(n - 1, -1, -1):
                s = _seq_sum(a[i, i + 1:] * x[i + 1:])
                x[i] = (bb[i] - s) / a[i, i]
    return x


def cho_solve(L, b):
    """ulab scipy.linalg.cho_solve(L, b): L is the LOWER Cholesky factor itself (not SciPy's (c, lower))."""
    if isinstance(L, tuple):
        raise TypeError("first two arguments must be ndarrays (ulab's cho_solve takes L directly, "
                        "not SciPy's (c, lower) tuple)")
    if not isinstance(L, ndarray) or not isinstance(b, ndarray):
        raise TypeError("first two arguments must be ndarrays")
    if not _dense(L) or not _dense(b):
        raise TypeError("input must be a dense ndarray (copy() views first)")
    a = L._a
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError("first argument must be a square matrix")
    if b._a.ndim != 1 or b._a.shape[0] != a.shape[0]:
        raise ValueError("b must be a vector of length %d" % a.shape[0])
    a = a.astype(_np.float32)
    if _np.any(_np.abs(_np.diagonal(a)) < EPS):
        raise ValueError("cho_solve: |L_ii| < 1.2e-7 (the device would divide by it and return inf/nan silently)")
    n = a.shape[0]
    Lt = _W(_np.ascontiguousarray(a.T), FLOAT)          # ulab builds the transpose
    y = _W(_np.zeros(n, dtype=_np.float32), FLOAT)
    out = _W(_np.zeros(n, dtype=_np.float32), FLOAT)
    bb = b._a.astype(_np.float32)
    yv, xv, lt = y._a, out._a, Lt._a
    with _np.errstate(all="ignore"):
        for i in range(n):
            yv[i] = (bb[i] - _seq_sum(a[i, :i] * yv[:i])) / a[i, i]
        for i in range(n - 1, -1, -1):
            xv[i] = (yv[i] - _seq_sum(lt[i, i + 1:] * xv[i + 1:])) / lt[i, i]
    del Lt, y
    return out
