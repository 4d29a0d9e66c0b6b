# Square-root Kalman filter primitives (Tracy 2022; thesis Algorithm 1, Eqs. 5.24-5.28).
#
# The covariance is carried as an **upper factor** ``F`` with ``P = F^T F``
# (Eq. 5.24). Sums of covariances become QR decompositions of stacked factors
# (Eq. 5.25): ``qr_r([A; B])`` is an upper factor of ``A^T A + B^T B``.
#
# * predict (Alg. 1 line 5):     ``F- = qr_r([F A^T; sqrtW])``
# * innovation (line 8):         ``G  = qr_r([F C^T; sqrtV])``
# * gain (line 9):               ``K  = P C^T G^-1 G^-T`` (triangular solves on ``G``)
# * update (lines 11, 15; Eq. 5.28, square-root Joseph form):
#                                ``dx = K z``,  ``F+ = qr_r([F (I - K C)^T; sqrtV K^T])``
#
# ``sqrtW`` / ``sqrtV`` are either a **1-D vector** (the diagonal of a diagonal
# factor: ``W = diag(sqrtW)^2``; the usual case in the MEKF) or a 2-D **upper
# triangular** factor ``S`` with ``W = S^T S``.
#
# Memory (ulab's own ``qr`` builds a full m x m Q: 17.4 KB for a 66 x 33 stack)
# -----------------------------------------------------------------------------
# :func:`qr_r` is a Householder QR done **in place on the stack** with ulab's
# vectorised row operations; it returns only R and never forms Q. Each column
# costs one ``dot`` (``w = v^T M``) and a rank-1 update ``M -= v w`` applied in
# row chunks, so the largest temporary is ``chunk_bytes`` (4 KB by default).
# When the rows below the first ``n`` are upper triangular (a diagonal
# ``sqrtW``/``sqrtV``, or a triangular factor) only ``n + 1`` rows are active per
# column, which roughly halves the work of the predict QR.
# :class:`SqrtKF` preallocates every stack and work array once; ``predict`` and
# ``update`` then allocate only small transients (the ``dot`` results).
#
# ulab's absolute epsilon (1.2e-7) is handled by design
# ----------------------------------------------------
# * ulab's ``qr`` skips a Givens rotation whenever the entry to eliminate is
#   below 1.2e-7, which corrupts the small-scale block of R (ulab-on-circuitpython
#   section 3.1). :func:`qr_r` has **no absolute threshold** at all: Householder
#   QR is invariant under column scaling (the reflector of column j depends only
#   on the direction of that column), so a gyro-bias column of scale 1e-5 rad/s
#   is factored to the same relative float32 accuracy as a column of scale 1. The
#   only test is for an exactly zero column (then nothing is eliminated).
# * ``solve_triangular`` rejects ``|g_ii| < 1.2e-7``. It is only ever given the
#   innovation factor of the **whitened** measurement: rows of ``C`` and ``z``
#   are divided by ``sqrtV`` (or multiplied by ``sqrtV^-T``) so the whitened
#   noise is ``I``; then ``G~^T G~ = C~ P C~^T + I >= I`` and every
#   ``|g~_ii| >= 1`` whatever the units. The whitening of a full ``sqrtV`` uses
#   a unit-diagonal copy (``sqrtV`` with its columns divided by its diagonal).
#   With whitening, ``K z = K~ z~``, ``K C = K~ C~`` and ``sqrtV K^T -> K~^T``,
#   so the Joseph stack is ``[F (I - K~ C~)^T; K~^T]`` (the same ``F+``).
# * ``F`` itself is never passed to a ulab routine with a tolerance.
#
# The gain uses ``G~^-1``, formed with ``m`` back-substitutions
# (``solve_triangular(G~, e_i, lower=False)``, m <= 9), then
# ``K~^T = G~^-1 (G~^-T (F C~^T)^T F)``: ``m`` solves instead of ``2 n`` and two
# small ``dot`` products. With ``|g~_ii| >= 1`` the triangular inverse is well
# conditioned whenever the innovation covariance is.
#
# The returned factors are upper triangular with a **positive diagonal**
# (Parlett's choice of the Householder vector, no sign flips needed), so ``F`` is
# unique; compare ``F^T F`` in tests anyway. ``qr_r`` needs the squares of the
# entries to stay in float32 range (about 1e-18 < |entry| < 1e18): choose units
# accordingly (ulab's ``norm`` squares too). The reflector scalars (``x0``,
# ``|x|``, ``v0``) are Python floats, 30-bit on the SAMD51; the twin truncates
# them the same way, and the figures below include that.
#
# Figures (twin, ``adcs bench --only sqrkf``; 33 states, predict + 3 + 6 rows):
# persistent workspace ~13 KiB, step transient peak ~5 KiB (largest single
# allocation 4.3 KiB, the ``F A^T``/``F - (F C^T) K^T`` products), covariance
# within ~1e-5 of a float64 reference after 10 steps with 1e-5 rad/s bias
# sigmas (the naive ulab-``qr`` step: ~47 KiB live, 1.5e-3). Pass ``A`` as its
# non-identity top rows to cut ``F A^T`` from n^3 to n^2 r multiply-adds.
import math

from ulab import numpy as np
from ulab.scipy import linalg as _spla

from adcs.linalg import check_diag, check_finite, check_shape, check_upper, shape_of

_DEFAULT_CHUNK_BYTES = 4096


def _householder_r(M, m, n, top, out, chunk_floats, mask=None):
    # Overwrite the m x n array (view) ``M`` by Householder reflections; write R (n x n) to ``out``.
    #
    # Each reflector ``H = I - (2 / v^T v) v v^T`` is kept in the column it
    # eliminates (LAPACK style, no separate work vector) and is chosen with
    # Parlett's formula so that ``R_jj = +|x|`` without cancellation: R comes out
    # with a positive diagonal and exact zeros below it.
    # ``top`` > 0: rows top..m-1 of ``M`` are upper triangular (row top+i is zero
    # left of column i), so column j only involves rows j..top+j; ``top`` = 0: dense.
    # Temporaries: one (1, n-j-1) ``dot`` result and one rank-1 chunk of at most
    # ``chunk_floats`` floats per column. No absolute threshold anywhere: only an
    # exactly zero sub-column is skipped. ``mask``: optional uint8 upper-triangular
    # ones (>= n x n); with it the sub-diagonal is cleared by one multiply at the
    # end instead of one store per column.
    for j in range(n):
        r1 = m
        if top > 0:
            r1 = top + j + 1
            if r1 > m:
                r1 = m
        k = r1 - j
        x0 = M[j, j]
        nb = 0.0
        if k > 1:
            nb = np.linalg.norm(M[j + 1:r1, j])
        if not (nb > 0.0):                  # nothing to eliminate (or NaN: callers check finiteness)
            if x0 < 0.0:
                row = M[j, j:n]
                row *= -1.0                 # reflect the row alone: R_jj > 0
            continue
        a = math.sqrt(x0 * x0 + nb * nb)    # R_jj = |x| > 0
        if x0 > 0.0:
            v0 = -(nb * nb) / (x0 + a)      # = x0 - a without cancellation (Parlett)
        else:
            v0 = x0 - a
        c0 = j + 1
        if c0 < n:
            vk = M[j:r1, j:c0]              # (k, 1) view: the reflector v = [v0; x_1..]
            M[j, j] = v0
            sub = M[j:r1, c0:n]
            w = np.dot(vk.T, sub)           # (1, n - c0) = v^T M
            w *= 2.0 / (v0 * v0 + nb * nb)
            if k * (n - c0) <= chunk_floats:
                sub -= vk * w               # rank-1 update in one piece (in place, through the view)
            else:
                step = chunk_floats // (n - c0)
                if step < 1:
                    step = 1
                r = 0
                while r < k:
                    e = r + step
                    if e > k:
                        e = k
                    blk = M[j + r:j + e, c0:n]
                    blk -= vk[r:e] * w      # rank-1 update, one row chunk
                    r = e
        M[j, j] = a
        if mask is None:
            M[j + 1:r1, j] = 0.0
    out[:, :] = M[0:n, 0:n]                 # R: upper triangle of M
    if mask is not None:
        out *= mask[0:n, 0:n]               # zeros below the diagonal
    return out


def qr_r(M, out=None, tail_triangular=False, overwrite=False, chunk_bytes=_DEFAULT_CHUNK_BYTES):
    # Upper-triangular R (n x n, positive diagonal) of the m x n stack ``M`` (m >= n), without Q.
    #
    # ``R^T R = M^T M`` (Eq. 5.25). ``tail_triangular=True`` promises that rows
    # n..m-1 form an upper-triangular block (e.g. a diagonal noise factor) and
    # skips the zeros. ``overwrite=True`` works in ``M`` itself (destroys it);
    # otherwise a copy of ``M`` is made. No absolute epsilon (module docstring).
    s = shape_of(M, "M")
    if len(s) != 2:
        raise ValueError("qr_r: M must be 2-D, got shape %s" % (tuple(s),))
    m, n = s
    if m < n or n < 1:
        raise ValueError("qr_r: M must be m x n with m >= n >= 1, got %d x %d" % (m, n))
    check_finite(M, "M")
    if out is None:
        out = np.zeros((n, n))
    else:
        check_shape(out, (n, n), "out")
    W = M if overwrite else M.copy()
    return _householder_r(W, m, n, n if tail_triangular else 0, out, max(1, chunk_bytes // 4))


def sigmas(F, out=None):
    # Standard deviations ``sqrt(diag(F^T F))`` = column norms of ``F`` (1-D, length n).
    s = shape_of(F, "F")
    n = s[1]
    if out is None:
        out = np.zeros(n)
    for i in range(n):
        out[i] = np.linalg.norm(F[:, i])
    return out


class SqrtKF:
    # Preallocated square-root Kalman predict/update for up to ``n_max`` states, ``m_max`` rows.
    #
    # ``F`` is owned by the caller (n x n ulab array, upper triangular, positive
    # diagonal, ``P = F^T F``; e.g. ``diag(sigma)`` or ``cholesky(P).T.copy()``);
    # ``n`` may be anything up to ``n_max`` and is read from ``F`` at each call,
    # ``m`` (rows of a measurement batch) anything up to ``m_max``, so sequential
    # updates with small batches are fine. Both calls update ``F`` **in place**
    # unless ``out`` is given.
    #
    # Workspace allocated here (float32): ``max(2 n_max, n_max + m_max) x
    # max(n_max, m_max)`` stack, plus ``m_max x n_max`` twice, ``n_max x m_max``; per distinct ``m``
    # three small dense arrays (2 m^2 + m floats) on first use; a uint8 triangular mask.
    #
    # After :meth:`update`, ``self.nis`` holds the normalised innovation squared
    # ``z^T S^-1 z`` (chi-square with m degrees of freedom when consistent) and
    # ``self.G`` the whitened innovation factor (m x m, ``G^T G = C~ P C~^T + I``).

    def __init__(self, n_max, m_max, chunk_bytes=_DEFAULT_CHUNK_BYTES):
        if int(n_max) != n_max or n_max < 1:
            raise ValueError("SqrtKF: n_max must be a positive int, got %r" % (n_max,))
        if int(m_max) != m_max or m_max < 1:
            raise ValueError("SqrtKF: m_max must be a positive int, got %r" % (m_max,))
        n_max = int(n_max)
        m_max = int(m_max)
        self.n_max = n_max
        self.m_max = m_max
        rows = 2 * n_max
        if n_max + m_max > rows:
            rows = n_max + m_max
        cols = n_max if n_max >= m_max else m_max
        self._M = np.zeros((rows, cols))          # stacked pre-array, factored in place
        self._Ct = np.zeros((m_max, n_max))       # whitened C~
        self._Kt = np.zeros((m_max, n_max))       # whitened gain, transposed: K~^T
        self._FC = np.zeros((n_max, m_max))       # F C~^T
        self._zt = np.zeros(m_max)                # whitened innovation z~
        self._mask = np.zeros((cols, cols), dtype=np.uint8)   # upper-triangular ones
        for i in range(cols):
            self._mask[i, i:cols] = 1
        self._dense = {}                          # m -> (G~, G~^-1, e_i) dense m x m, m x m, m
        self._chunk = max(1, int(chunk_bytes) // 4)
        self.nis = 0.0
        self.G = None

    def workspace_bytes(self):
        # Device bytes of the preallocated workspace (headers + 16-B blocks), for budgets.
        total = 0
        for a in (self._M, self._Ct, self._Kt, self._FC, self._zt, self._mask):
            total += 48 + (a.size * a.itemsize + 15) // 16 * 16
        return total

    def _n_of(self, F):
        s = shape_of(F, "F")
        if len(s) != 2 or s[0] != s[1]:
            raise ValueError("F must be a square n x n factor, got shape %s" % (tuple(s),))
        n = s[0]
        if n > self.n_max:
            raise ValueError("F is %d x %d but this SqrtKF holds at most n_max = %d states"
                             % (n, n, self.n_max))
        return n

    def _dense_for(self, m):
        d = self._dense.get(m)
        if d is None:
            d = (np.zeros((m, m)), np.zeros((m, m)), np.zeros(m))
            self._dense[m] = d
        return d

    def predict(self, F, A, sqrtW, out=None):
        # ``F- = qr_r([F A^T; sqrtW])`` (Alg. 1 line 5): the factor of ``A P A^T + W``.
        #
        # ``A``: the n x n error-state transition Jacobian, **or** only its first r
        # rows (an r x n array, r < n) when rows r..n-1 of A are identity rows
        # (the MEKF: attitude rows 0..2 carry ``exp(-[w]x dt)`` and ``-dt I``; bias
        # and calibration states are random walks). Then ``F A^T`` costs ``n^2 r``
        # instead of ``n^3`` multiply-adds. ``sqrtW``: length-n vector (diagonal,
        # entries >= 0) or n x n upper-triangular factor of the process noise ``W``.
        # Writes ``out`` (default: ``F``, in place) and returns it.
        n = self._n_of(F)
        sa = shape_of(A, "A")
        if len(sa) != 2 or sa[1] != n or sa[0] < 1 or sa[0] > n:
            raise ValueError("A must be n x n, or its first r rows (r x n, 1 <= r <= n), with n = %d;"
                             " got shape %s" % (n, tuple(sa)))
        r = sa[0]
        check_finite(F, "F")
        check_diag(F, "F")
        check_finite(A, "A")
        sw = shape_of(sqrtW, "sqrtW")
        check_finite(sqrtW, "sqrtW")
        if len(sw) == 1:
            if sw[0] != n:
                raise ValueError("sqrtW must have length n = %d, got %d" % (n, sw[0]))
            check_diag(sqrtW, "sqrtW", allow_zero=True)
        else:
            check_shape(sqrtW, (n, n), "sqrtW")
            check_upper(sqrtW, "sqrtW")
            check_diag(sqrtW, "sqrtW", allow_zero=True)
        if out is None:
            out = F
        else:
            check_shape(out, (n, n), "out")
        M = self._M[0:2 * n, 0:n]
        if r == n:
            M[0:n, :] = np.dot(F, A.T)            # F A^T
        else:
            top = M[0:n, :]
            top[:, :] = F                         # identity rows of A: columns of F unchanged
            top[:, 0:r] = np.dot(F, A.T)          # F A[0:r, :]^T
        bot = M[n:2 * n, :]
        if len(sw) == 1:
            bot[:, :] = 0.0
            for i in range(n):
                bot[i, i] = sqrtW[i]
        else:
            bot[:, :] = sqrtW
        return _householder_r(M, 2 * n, n, n, out, self._chunk, self._mask)

    def _whiten(self, C, sqrtV, z, n, m, full):
        Ct = self._Ct[0:m, 0:n]
        zt = self._zt[0:m]
        if not full:
            inv = 1.0 / sqrtV                     # m floats
            zt[:] = z
            zt *= inv
            Ct[:, :] = C
            Ct *= inv.reshape((m, 1))             # row i divided by sqrtV[i]
            return Ct, zt
        # full upper factor S (V = S^T S): C~ = S^-T C, z~ = S^-T z. Solve with the
        # unit-diagonal lower matrix Lu = (S D^-1)^T, D = diag(S): S^-T b = Lu^-1 (b / d).
        d = np.zeros(m)
        for i in range(m):
            d[i] = sqrtV[i, i]
        Lu = np.zeros((m, m))
        for j in range(m):
            Lu[j, :] = sqrtV[:, j]
            Lu[j, :] *= 1.0 / d[j]
        for c in range(n):
            Ct[:, c] = _spla.solve_triangular(Lu, C[:, c] / d, lower=True)
        zt[:] = _spla.solve_triangular(Lu, z / d, lower=True)
        return Ct, zt

    def update(self, F, C, sqrtV, z, dx=None, out=None):
        # Measurement update (Alg. 1 lines 8-15, square-root Joseph form, Eq. 5.28).
        #
        # ``C``: m x n measurement Jacobian; ``z``: length-m innovation (measured
        # minus predicted); ``sqrtV``: length-m vector (diagonal, entries > 0) or
        # m x m upper-triangular factor of the measurement noise ``V``.
        # Returns ``(dx, F+)``: ``dx = K z`` (length n; written into ``dx`` if
        # given) and the updated factor (``out``, default ``F`` in place).
        # Sets ``self.nis`` and ``self.G``.
        n = self._n_of(F)
        sc = shape_of(C, "C")
        if len(sc) != 2 or sc[1] != n:
            raise ValueError("C must be m x n with n = %d, got shape %s" % (n, tuple(sc)))
        m = sc[0]
        if m < 1 or m > self.m_max:
            raise ValueError("C has %d rows; this SqrtKF takes 1..m_max = %d" % (m, self.m_max))
        check_shape(z, (m,), "z")
        check_finite(F, "F")
        check_diag(F, "F")
        check_finite(C, "C")
        check_finite(z, "z")
        sv = shape_of(sqrtV, "sqrtV")
        check_finite(sqrtV, "sqrtV")
        full = len(sv) == 2
        if full:
            check_shape(sqrtV, (m, m), "sqrtV")
            check_upper(sqrtV, "sqrtV")
        else:
            check_shape(sqrtV, (m,), "sqrtV")
        check_diag(sqrtV, "sqrtV")
        if out is None:
            out = F
        else:
            check_shape(out, (n, n), "out")
        if dx is None:
            dx = np.zeros(n)
        else:
            check_shape(dx, (n,), "dx")

        Ct, zt = self._whiten(C, sqrtV, z, n, m, full)
        FC = self._FC[0:n, 0:m]
        FC[:, :] = np.dot(F, Ct.T)                # F C~^T (n x m)

        # innovation factor G~ = qr_r([F C~^T; I]); |g_ii| >= 1 by construction
        G, Gi, e = self._dense_for(m)
        M = self._M[0:n + m, 0:m]
        M[0:n, :] = FC
        M[n:n + m, :] = 0.0
        for i in range(m):
            M[n + i, i] = 1.0
        _householder_r(M, n + m, m, n, G, self._chunk, self._mask)

        # G~^-1 by m back-substitutions (dense G, dense unit vector, lower=False)
        for i in range(m):
            e[:] = 0.0
            e[i] = 1.0
            Gi[:, i] = _spla.solve_triangular(G, e, lower=False)

        # K~^T = G~^-1 G~^-T C~ P = G~^-1 (G~^-T ((F C~^T)^T F))   (m x n)
        Kt = self._Kt[0:m, 0:n]
        Kt[:, :] = np.dot(Gi, np.dot(Gi.T, np.dot(FC.T, F)))
        dx[:] = np.dot(zt, Kt)                    # dx = K~ z~ (Alg. 1 line 11)
        y = np.dot(zt, Gi)                        # (G~^-T z~)^T
        self.nis = np.dot(y, y)
        self.G = G

        # Joseph stack [F (I - K~ C~)^T; K~^T] = [F - (F C~^T) K~^T; K~^T]  ((n+m) x n)
        M = self._M[0:n + m, 0:n]
        M[0:n, :] = F
        M[0:n, :] -= np.dot(FC, Kt)
        M[n:n + m, :] = Kt
        _householder_r(M, n + m, n, 0, out, self._chunk, self._mask)
        return dx, out


def predict(F, A, sqrtW, out=None):
    # One-off :meth:`SqrtKF.predict` (allocates a workspace; use a SqrtKF in loops).
    s = shape_of(F, "F")
    return SqrtKF(max(1, s[0]), 1).predict(F, A, sqrtW, out=out)


def update(F, C, sqrtV, z, dx=None, out=None):
    # One-off :meth:`SqrtKF.update` (allocates a workspace; use a SqrtKF in loops). Returns ``(dx, F+)``.
    sf = shape_of(F, "F")
    sc = shape_of(C, "C")
    return SqrtKF(max(1, sf[0]), max(1, sc[0])).update(F, C, sqrtV, z, dx=dx, out=out)
