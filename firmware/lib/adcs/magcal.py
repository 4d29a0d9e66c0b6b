# Batch magnetometer calibration on board (thesis §2.3.1 and §5, Eqs. 2.10-2.13, 3.11, 5.2-5.4).
#
# Measurement model (Eq. 3.10/3.11, additive noise):  B~ = T B_B + beta + eta, with the lower-triangular
#     T = [[a, 0, 0], [b sin(rho), b cos(rho), 0], [c sin(lam), c sin(phi) cos(lam), c cos(phi) cos(lam)]].
# Attitude-independent: |T^-1 (B~ - beta)| = |B_B| = |B_pred|, so only the MAGNITUDE of the predicted
# field (on-board IGRF at the on-board position, inertial or body frame alike) is needed.  The lower-
# triangular form of T fixes the rotation that magnitude data cannot see (T and T*Q give the same
# magnitudes for any rotation Q); it is the sensor-frame convention of Eq. 3.11.
#
# Pipeline of solve():
#   1. checks: enough samples, enough field variation in the sensor frame (3x3 scatter of B~);
#   2. first guess:
#        "ellipsoid" (default): linear least squares on magnitudes, (B~-beta)^T M (B~-beta) = |B_pred|^2
#            with M = T^-T T^-1, i.e. B~^T M B~ - 2 v^T B~ + k = |B_pred|^2 (10 unknowns, linear).
#            M -> T^-1 by an upper-lower ("reverse Cholesky") factorisation, beta = M^-1 v.
#            Needs no attitude, unlike Eq. 5.4.
#        "body": the thesis's linear guess, Eqs. 5.2-5.4 (B~ = T B_pred + beta, linear in the entries
#            of T and beta); valid ONLY if the predicted fields given to add_sample() are body-frame
#            (attitude known).  With inertial predictions (the thesis code's defect #12) it is a poor
#            start that Gauss-Newton may or may not rescue.
#        "identity": T = I, beta = 0 (the thesis code's "ideal" initial estimate).
#   3. Gauss-Newton with backtracking (Armijo) line search on the magnitude cost (Eq. 2.13) over
#      p = [a, b, c, rho, lam, phi, x0, y0, z0].  Residual r_i = |B_pred,i| - |T^-1(B~_i - beta)|
#      (default; equal noise weight per sample, i.e. maximum likelihood for isotropic sensor noise)
#      or, with squared_cost=True, Eq. 2.13 literally: r_i = |B_pred,i|^2 - |T^-1(B~_i - beta)|^2.
#      Analytic Jacobian.  The 9x9 normal equations J^T J, J^T r are accumulated over blocks of
#      `chunk` samples (no 3n x 9 matrix, no QR: heap use does not grow with n), Jacobi-scaled to a
#      unit diagonal (against ulab's absolute 1.2e-7 epsilon) and solved by cholesky + two
#      solve_triangular on dense copies.  All fields are handled in units of the mean predicted
#      magnitude s, so every quantity is of order 1.
#   4. outliers: samples whose residual exceeds max(5 robust sigma (MAD), 1 uT) get weight 0, then
#      refine (at most 3 rounds);
#   5. quality gate: convergence, finite, plausible parameters, residual RMS; otherwise converged=False
#      with a reason string and the previous calibration stays active.
#
# Flight code: CircuitPython + ulab 6.5.3 only.

import math
from ulab import numpy as np
from ulab import scipy as spy

REASON_OK = "ok"
REASON_FEW = "too few samples"
REASON_VARIATION = "too little field variation"
REASON_DIVERGED = "divergence"
REASON_NONFINITE = "non-finite"
REASON_MAXITER = "not converged in max iterations"
REASON_IMPLAUSIBLE = "implausible parameters"
REASON_RESIDUAL = "residual too large"
REASON_EMPTY = "not solved"

_NP = 9
_INF = float("inf")
# plausibility bounds of the result (hard-iron bias bound is a constructor argument)
_SCALE_MIN = 0.25
_SCALE_MAX = 4.0
_ANGLE_MAX = 0.6  # rad, about 34 deg of non-orthogonality


def _t_from_params(p):
    """Eq. 3.11: entries (T00, T10, T11, T20, T21, T22) of T from p = [a, b, c, rho, lam, phi, ...]."""
    a, b, c, rho, lam, phi = p[0], p[1], p[2], p[3], p[4], p[5]
    cl = math.cos(lam)
    return (a, b * math.sin(rho), b * math.cos(rho),
            c * math.sin(lam), c * math.sin(phi) * cl, c * math.cos(phi) * cl)


def _lower_inv(t00, t10, t11, t20, t21, t22):
    """Inverse of a 3x3 lower-triangular matrix (closed form); returns its 6 lower entries."""
    i00 = 1.0 / t00
    i11 = 1.0 / t11
    i22 = 1.0 / t22
    i10 = -t10 * i00 * i11
    i21 = -t21 * i11 * i22
    i20 = (t10 * t21 - t11 * t20) * i00 * i11 * i22
    return i00, i10, i11, i20, i21, i22


def _params_from_t(t00, t10, t11, t20, t21, t22):
    """Inverse of Eq. 3.11 (as the thesis code extracted them). None if T is not of that form."""
    if not (t00 > 0.0 and t11 > 0.0 and t22 > 0.0):
        return None
    b = math.sqrt(t10 * t10 + t11 * t11)
    c = math.sqrt(t20 * t20 + t21 * t21 + t22 * t22)
    rho = math.atan2(t10, t11)
    lam = math.atan2(t20, math.sqrt(t21 * t21 + t22 * t22))
    phi = math.atan2(t21, t22)
    return [t00, b, c, rho, lam, phi]


def _finite(x):
    return math.isfinite(x)


def _spd_solve(nmat, rhs, n, damping, min_pivot):
    """Solve nmat x = rhs for a symmetric positive (semi)definite n x n nmat, stably in float32:
    Jacobi scaling to a unit diagonal, optional Levenberg damping on the scaled matrix, lower
    Cholesky, two triangular solves on dense copies.  Returns (x, L, dinv) or (None, reason)."""
    d = np.zeros(n)
    for i in range(n):
        v = nmat[i, i]
        if not (v > 0.0) or not _finite(v):
            return None, REASON_VARIATION if _finite(v) else REASON_NONFINITE
        d[i] = 1.0 / math.sqrt(v)
    ns = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            v = nmat[i, j] * d[i] * d[j]
            if i == j:
                v = 1.0 + damping
            ns[i, j] = v
            ns[j, i] = v
    try:
        low = np.linalg.cholesky(ns)
    except ValueError:
        return None, REASON_VARIATION
    for i in range(n):
        piv = low[i, i]
        if not (piv * piv > min_pivot):
            return None, REASON_VARIATION
    y = spy.linalg.solve_triangular(low, rhs * d, lower=True)
    x = spy.linalg.solve_triangular(low.T.copy(), y, lower=False)
    return x * d, (low, d)


class MagCalResult:
    """Outcome of MagCal.solve().  Always finite: on failure T = I, bias = 0, params nominal.

    T (3x3, Eq. 3.11), T_inv (3x3, lower), bias (3, uT), params (9: a, b, c, rho, lam, phi [rad],
    x0, y0, z0 [uT]), params_sigma (9, 1-sigma from the final normal equations, same units),
    converged (bool), iterations (int), residual_rms_uT (RMS of |B_pred| - |corrected B~|),
    initial_rms_uT (same, at the first guess), reason (REASON_OK or the failure), n_samples,
    first_guess (which first guess was used)."""

    def __init__(self):
        self.T = np.eye(3)
        self.T_inv = np.eye(3)
        self.bias = np.zeros(3)
        self.params = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        self.params_sigma = np.zeros(_NP)
        self.converged = False
        self.iterations = 0
        self.residual_rms_uT = 0.0
        self.initial_rms_uT = 0.0
        self.reason = REASON_EMPTY
        self.n_samples = 0
        self.n_outliers = 0
        self.first_guess = ""

    def _set(self, p, s):
        t = _t_from_params(p)
        ti = _lower_inv(t[0], t[1], t[2], t[3], t[4], t[5])
        self.T[0, 0] = t[0]
        self.T[1, 0] = t[1]
        self.T[1, 1] = t[2]
        self.T[2, 0] = t[3]
        self.T[2, 1] = t[4]
        self.T[2, 2] = t[5]
        self.T_inv[0, 0] = ti[0]
        self.T_inv[1, 0] = ti[1]
        self.T_inv[1, 1] = ti[2]
        self.T_inv[2, 0] = ti[3]
        self.T_inv[2, 1] = ti[4]
        self.T_inv[2, 2] = ti[5]
        for i in range(6):
            self.params[i] = p[i]
        for i in range(3):
            self.params[6 + i] = p[6 + i] * s
            self.bias[i] = p[6 + i] * s

    def __repr__(self):
        return "MagCalResult(converged=%s, reason=%r, iterations=%d, rms=%.3f uT, n=%d)" % (
            self.converged, self.reason, self.iterations, self.residual_rms_uT, self.n_samples)


class MagCal:
    """Batch magnetometer calibration (thesis §2.3.1, §5).

    cal = MagCal(n_max=200)
    cal.add_sample(B_meas_uT, B_pred_uT)   # once a minute, coils off; -> bool accepted
    res = cal.solve()                      # -> MagCalResult; applied if res.converged
    cal.correct(B_meas_uT, out)            # out = T^-1 (B~ - beta) with the active calibration

    Parameters: n_max (storage), min_samples, min_spread (smallest std of B~ along any direction, as
    a fraction of the RMS measured |B~|), first_guess ("ellipsoid" | "body" | "identity"),
    squared_cost (Eq. 2.13 literally), max_iter, max_residual_uT, max_bias_uT, chunk (samples per
    normal-equation block; bounds the transient heap), outlier_k / outlier_floor_uT (after
    convergence, samples with |residual| > max(outlier_k * 1.4826 * median|residual|, floor) get
    weight 0 and the fit is refined; at most three rounds; outlier_k = 0 disables)."""

    def __init__(self, n_max=200, min_samples=20, min_spread=0.1, first_guess="ellipsoid",
                 squared_cost=False, max_iter=50, max_residual_uT=3.0, max_bias_uT=200.0, chunk=32,
                 outlier_k=5.0, outlier_floor_uT=1.0):
        if n_max < 10 or chunk < 1:
            raise ValueError("MagCal: n_max must be >= 10 and chunk >= 1")
        if first_guess not in ("ellipsoid", "body", "identity"):
            raise ValueError("MagCal: first_guess must be 'ellipsoid', 'body' or 'identity'")
        self.n_max = n_max
        self.min_samples = max(int(min_samples), _NP + 1)
        self.min_spread = min_spread
        self.first_guess = first_guess
        self.squared_cost = squared_cost
        self.max_iter = max_iter
        self.max_residual_uT = max_residual_uT
        self.max_bias_uT = max_bias_uT
        self.chunk = chunk
        self.outlier_k = outlier_k
        self.outlier_floor_uT = outlier_floor_uT
        # sample storage: measured B~ (uT), predicted B (uT) and |predicted B| (uT), one array per axis
        self._mx = np.zeros(n_max)
        self._my = np.zeros(n_max)
        self._mz = np.zeros(n_max)
        self._px = np.zeros(n_max)
        self._py = np.zeros(n_max)
        self._pz = np.zeros(n_max)
        self._pm = np.zeros(n_max)
        self._wt = np.ones(n_max)  # 1 = used, 0 = rejected as an outlier
        self._n = 0
        self.n_rejected = 0
        # work arrays for the blocked normal equations
        self._J = np.zeros((_NP + 1, chunk))
        self._r = np.zeros(chunk)
        self._N = np.zeros((_NP + 1, _NP + 1))
        self._g = np.zeros(_NP + 1)
        self._N2 = np.zeros((_NP, _NP))
        self._g2 = np.zeros(_NP)
        # active calibration (identity until a solve converges or set_calibration is called)
        self.calibrated = False
        self.T_inv = np.eye(3)
        self.bias = np.zeros(3)
        self._ti = (1.0, 0.0, 1.0, 0.0, 0.0, 1.0)
        self._b = (0.0, 0.0, 0.0)
        self.result = None

    # ---------------------------------------------------------------- samples
    @property
    def n(self):
        return self._n

    def full(self):
        return self._n >= self.n_max

    def reset(self):
        """Forget the samples (the active calibration is kept)."""
        self._n = 0
        self.n_rejected = 0

    def add_sample(self, B_meas_uT, B_pred_uT):
        """Store one sample (coils off).  B_pred_uT: on-board IGRF at the on-board position; only its
        magnitude is used unless first_guess='body'.  Returns False (and counts it in n_rejected) for
        a non-finite or implausible sample or when the storage is full."""
        if len(B_meas_uT) != 3 or len(B_pred_uT) != 3:
            raise ValueError("MagCal.add_sample: B_meas_uT and B_pred_uT must have 3 components")
        if self._n >= self.n_max:
            self.n_rejected += 1
            return False
        mx, my, mz = float(B_meas_uT[0]), float(B_meas_uT[1]), float(B_meas_uT[2])
        px, py, pz = float(B_pred_uT[0]), float(B_pred_uT[1]), float(B_pred_uT[2])
        for v in (mx, my, mz, px, py, pz):
            if not _finite(v) or abs(v) > 1.0e4:
                self.n_rejected += 1
                return False
        pm = math.sqrt(px * px + py * py + pz * pz)
        if pm < 1.0:  # |B| < 1 uT is not a LEO field: a bad prediction
            self.n_rejected += 1
            return False
        i = self._n
        self._mx[i] = mx
        self._my[i] = my
        self._mz[i] = mz
        self._px[i] = px
        self._py[i] = py
        self._pz[i] = pz
        self._pm[i] = pm
        self._wt[i] = 1.0
        self._n = i + 1
        return True

    # ---------------------------------------------------------------- correction
    def set_calibration(self, T, bias_uT):
        """Make (T, bias) the active calibration (e.g. uplinked or restored); T lower-triangular."""
        t00, t10, t11 = float(T[0, 0]), float(T[1, 0]), float(T[1, 1])
        t20, t21, t22 = float(T[2, 0]), float(T[2, 1]), float(T[2, 2])
        if not (abs(t00) > 1e-3 and abs(t11) > 1e-3 and abs(t22) > 1e-3):
            raise ValueError("MagCal.set_calibration: T is singular")
        ti = _lower_inv(t00, t10, t11, t20, t21, t22)
        self._ti = ti
        self._b = (float(bias_uT[0]), float(bias_uT[1]), float(bias_uT[2]))
        self.T_inv[:, :] = 0.0
        self.T_inv[0, 0] = ti[0]
        self.T_inv[1, 0] = ti[1]
        self.T_inv[1, 1] = ti[2]
        self.T_inv[2, 0] = ti[3]
        self.T_inv[2, 1] = ti[4]
        self.T_inv[2, 2] = ti[5]
        for i in range(3):
            self.bias[i] = self._b[i]
        self.calibrated = True

    def correct(self, B_meas_uT, out):
        """out[0:3] = T^-1 (B~ - beta) (uT), with the precomputed lower-triangular inverse. -> bool."""
        ti = self._ti
        b = self._b
        d0 = B_meas_uT[0] - b[0]
        d1 = B_meas_uT[1] - b[1]
        d2 = B_meas_uT[2] - b[2]
        out[0] = ti[0] * d0
        out[1] = ti[1] * d0 + ti[2] * d1
        out[2] = ti[3] * d0 + ti[4] * d1 + ti[5] * d2
        return _finite(out[0]) and _finite(out[1]) and _finite(out[2])

    # ---------------------------------------------------------------- solver
    def _pass(self, p, s, want_jac, squared):
        """One sweep over the samples at parameters p (biases in units of s).  Returns the cost
        0.5*sum(r^2) (scaled units) and, if want_jac, fills self._N2 = J^T J and self._g2 = J^T r
        block by block (Eq. 2.13 and its analytic Jacobian)."""
        t00, t10, t11, t20, t21, t22 = _t_from_params(p)
        if not (t00 > 1e-6 and t11 > 1e-6 and t22 > 1e-6):
            return _INF
        i00, i10, i11, i20, i21, i22 = _lower_inv(t00, t10, t11, t20, t21, t22)
        b, c = p[1], p[2]
        sr, cr = math.sin(p[3]), math.cos(p[3])
        sl, cl = math.sin(p[4]), math.cos(p[4])
        sp, cp = math.sin(p[5]), math.cos(p[5])
        x0, y0, z0 = p[6], p[7], p[8]
        inv_s = 1.0 / s
        n = self._n
        ch = self.chunk
        J = self._J
        rb = self._r
        if want_jac:
            self._N2[:, :] = 0.0
            self._g2[:] = 0.0
        cost = 0.0
        for i0 in range(0, n, ch):
            i1 = min(i0 + ch, n)
            m = i1 - i0
            dx = self._mx[i0:i1] * inv_s - x0
            dy = self._my[i0:i1] * inv_s - y0
            dz = self._mz[i0:i1] * inv_s - z0
            # u = T^-1 (B~ - beta)
            u0 = i00 * dx
            u1 = i10 * dx + i11 * dy
            u2 = i20 * dx + i21 * dy + i22 * dz
            nu = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            e = self._pm[i0:i1] * inv_s
            wt = self._wt[i0:i1]
            if squared:
                r = (e * e - nu * nu) * wt
            else:
                r = (e - nu) * wt
            cost += 0.5 * np.dot(r, r)
            if not want_jac:
                continue
            # w = T^-T u;  dr/dbeta = g w;  dr/dtheta = g w^T (dT/dtheta) u, g = 1/|u| or 2
            w0 = i00 * u0 + i10 * u1 + i20 * u2
            w1 = i11 * u1 + i21 * u2
            w2 = i22 * u2
            if squared:
                gf = 2.0 * wt
            else:
                gf = wt / nu
            w0 = w0 * gf
            w1 = w1 * gf
            w2 = w2 * gf
            if m < ch:
                J[:, :] = 0.0
                rb[:] = 0.0
            J[0, :m] = w0 * u0                                           # d/da
            J[1, :m] = w1 * (sr * u0 + cr * u1)                          # d/db
            J[2, :m] = w2 * (sl * u0 + (sp * cl) * u1 + (cp * cl) * u2)  # d/dc
            J[3, :m] = w1 * ((b * cr) * u0 - (b * sr) * u1)              # d/drho
            J[4, :m] = w2 * ((c * cl) * u0 - (c * sp * sl) * u1 - (c * cp * sl) * u2)  # d/dlam
            J[5, :m] = w2 * ((c * cp * cl) * u1 - (c * sp * cl) * u2)    # d/dphi
            J[6, :m] = w0                                                # d/dx0
            J[7, :m] = w1                                                # d/dy0
            J[8, :m] = w2                                                # d/dz0
            rb[:m] = r
            Jv = J[:_NP, :]
            self._N2 += np.dot(Jv, Jv.T)
            self._g2 += np.dot(Jv, rb)
        if not _finite(cost):
            return _INF
        return cost

    def _scatter_ok(self, s):
        """Too-little-variation check: the smallest std of B~ along any direction (eigenvalues of
        the 3x3 scatter matrix) must be >= min_spread * (RMS of |B~|).  Scaled by s for float32."""
        n = self._n
        inv_s = 1.0 / s
        cols = (self._mx[:n] * inv_s, self._my[:n] * inv_s, self._mz[:n] * inv_s)
        means = [np.mean(c_) for c_ in cols]
        ms2 = 0.0
        S = np.zeros((3, 3))
        for i in range(3):
            ms2 += np.dot(cols[i], cols[i]) / n
            di = cols[i] - means[i]
            for j in range(i + 1):
                v = np.dot(di, cols[j] - means[j]) / n
                S[i, j] = v
                S[j, i] = v
        if not (_finite(ms2) and ms2 > 0.0):
            return False
        try:
            vals, _vecs = np.linalg.eig(S)
        except ValueError:
            return False
        lmin = np.min(vals)
        return _finite(lmin) and lmin >= self.min_spread * self.min_spread * ms2

    def _guess_ellipsoid(self, s):
        """Linear magnitude fit B~^T M B~ - 2 v^T B~ + k = |B_pred|^2 (10 unknowns, blocked normal
        equations), M = A^T A with A = T^-1 lower-triangular.  Returns p (9) or None."""
        n = self._n
        ch = self.chunk
        Q = self._J
        rb = self._r
        N = self._N
        g = self._g
        N[:, :] = 0.0
        g[:] = 0.0
        inv_s = 1.0 / s
        for i0 in range(0, n, ch):
            i1 = min(i0 + ch, n)
            m = i1 - i0
            x = self._mx[i0:i1] * inv_s
            y = self._my[i0:i1] * inv_s
            z = self._mz[i0:i1] * inv_s
            e = self._pm[i0:i1] * inv_s
            if m < ch:
                Q[:, :] = 0.0
                rb[:] = 0.0
            Q[0, :m] = x * x
            Q[1, :m] = y * y
            Q[2, :m] = z * z
            Q[3, :m] = 2.0 * x * y
            Q[4, :m] = 2.0 * x * z
            Q[5, :m] = 2.0 * y * z
            Q[6, :m] = -2.0 * x
            Q[7, :m] = -2.0 * y
            Q[8, :m] = -2.0 * z
            Q[9, :m] = 1.0
            rb[:m] = e * e
            N += np.dot(Q, Q.T)
            g += np.dot(Q, rb)
        sol, _aux = _spd_solve(N, g, _NP + 1, 0.0, 1e-7)
        if sol is None:
            return None
        m00, m11, m22 = sol[0], sol[1], sol[2]
        m01, m02, m12 = sol[3], sol[4], sol[5]
        v0, v1, v2 = sol[6], sol[7], sol[8]
        # M = A^T A, A lower-triangular ("reverse Cholesky", closed form for 3x3)
        if not m22 > 0.0:
            return None
        a22 = math.sqrt(m22)
        a21 = m12 / a22
        a20 = m02 / a22
        q = m11 - a21 * a21
        if not q > 0.0:
            return None
        a11 = math.sqrt(q)
        a10 = (m01 - a20 * a21) / a11
        q = m00 - a10 * a10 - a20 * a20
        if not q > 0.0:
            return None
        a00 = math.sqrt(q)
        # T = A^-1 (lower), beta = M^-1 v = T T^T v
        t = _lower_inv(a00, a10, a11, a20, a21, a22)
        t00, t10, t11, t20, t21, t22 = t
        w0 = t00 * v0 + t10 * v1 + t20 * v2
        w1 = t11 * v1 + t21 * v2
        w2 = t22 * v2
        beta = (t00 * w0, t10 * w0 + t11 * w1, t20 * w0 + t21 * w1 + t22 * w2)
        p = _params_from_t(t00, t10, t11, t20, t21, t22)
        if p is None:
            return None
        return p + [beta[0], beta[1], beta[2]]

    def _guess_body(self, s):
        """Thesis Eqs. 5.2-5.4: B~ = T B_pred + beta, linear least squares in the lower entries of T
        and beta (one 4x4 Gram matrix of [Bx, By, Bz, 1], three nested sub-problems)."""
        n = self._n
        ch = self.chunk
        D = self._J
        inv_s = 1.0 / s
        G = np.zeros((4, 4))
        hx = np.zeros(4)
        hy = np.zeros(4)
        hz = np.zeros(4)
        for i0 in range(0, n, ch):
            i1 = min(i0 + ch, n)
            m = i1 - i0
            D[:, :] = 0.0
            D[0, :m] = self._px[i0:i1] * inv_s
            D[1, :m] = self._py[i0:i1] * inv_s
            D[2, :m] = self._pz[i0:i1] * inv_s
            D[3, :m] = 1.0
            Dv = D[:4, :]
            G += np.dot(Dv, Dv.T)
            self._r[:] = 0.0
            self._r[:m] = self._mx[i0:i1] * inv_s
            hx += np.dot(Dv, self._r)
            self._r[:m] = self._my[i0:i1] * inv_s
            hy += np.dot(Dv, self._r)
            self._r[:m] = self._mz[i0:i1] * inv_s
            hz += np.dot(Dv, self._r)
        out = []
        for idx, h in (((0, 3), hx), ((0, 1, 3), hy), ((0, 1, 2, 3), hz)):
            k = len(idx)
            Gs = np.zeros((k, k))
            hs = np.zeros(k)
            for i in range(k):
                hs[i] = h[idx[i]]
                for j in range(k):
                    Gs[i, j] = G[idx[i], idx[j]]
            sol, _aux = _spd_solve(Gs, hs, k, 0.0, 1e-7)
            if sol is None:
                return None
            out.append(sol)
        t00, x0 = out[0][0], out[0][1]
        t10, t11, y0 = out[1][0], out[1][1], out[1][2]
        t20, t21, t22, z0 = out[2][0], out[2][1], out[2][2], out[2][3]
        p = _params_from_t(t00, t10, t11, t20, t21, t22)
        if p is None:
            return None
        return p + [x0, y0, z0]

    def _gauss_newton(self, p, s, squared, cost):
        """Gauss-Newton with backtracking (Armijo) line search from p (updated in place); self._N2,
        self._g2 must hold J^T J, J^T r at p.  Returns (converged, reason, iterations)."""
        N = self._N[:_NP, :_NP]
        g = self._g[:_NP]
        N[:, :] = self._N2
        g[:] = self._g2
        it = 0
        pn = [0.0] * _NP
        while it < self.max_iter:
            it += 1
            sol, aux = _spd_solve(N, -1.0 * g, _NP, 0.0, 1e-6)
            if sol is None:
                sol, aux = _spd_solve(N, -1.0 * g, _NP, 1e-3, 1e-6)  # Levenberg-damped retry
                if sol is None:
                    return False, aux, it
            slope = float(np.dot(g, sol))  # directional derivative of the cost, < 0
            if not _finite(slope):
                return False, REASON_NONFINITE, it
            step_max = float(np.max(abs(sol)))
            t = 1.0
            accepted = False
            cn = cost
            for _k in range(20):
                for i in range(_NP):
                    pn[i] = p[i] + t * sol[i]
                cn = self._pass(pn, s, True, squared)
                if _finite(cn) and cn <= cost + 1e-4 * t * slope:
                    accepted = True
                    break
                t *= 0.5
            if not accepted:
                # no decrease possible: at the float32 floor (converged) or a failure
                if -slope <= 1e-6 * cost + 1e-12 or step_max < 1e-5:
                    self._pass(p, s, True, squared)  # restore J^T J at p
                    return True, REASON_OK, it
                return False, REASON_DIVERGED, it
            dec = cost - cn
            for i in range(_NP):
                p[i] = pn[i]
            cost = cn
            N[:, :] = self._N2
            g[:] = self._g2
            if t * step_max < 1e-5 or (t == 1.0 and dec <= 1e-7 * cost):
                return True, REASON_OK, it
        return False, REASON_MAXITER, it

    def _n_eff(self):
        return float(np.sum(self._wt[:self._n]))

    def _mark_outliers(self, p, s):
        """Robust outlier rejection: residuals |r_i| (scaled units) of the used samples, robust
        sigma = 1.4826 * median |r|, and weight 0 for |r_i| > max(outlier_k * sigma, floor).
        Allocates one transient n-vector.  -> number newly rejected."""
        t00, t10, t11, t20, t21, t22 = _t_from_params(p)
        i00, i10, i11, i20, i21, i22 = _lower_inv(t00, t10, t11, t20, t21, t22)
        x0, y0, z0 = p[6], p[7], p[8]
        inv_s = 1.0 / s
        n = self._n
        ch = self.chunk
        absr = np.zeros(n)
        for i0 in range(0, n, ch):
            i1 = min(i0 + ch, n)
            dx = self._mx[i0:i1] * inv_s - x0
            dy = self._my[i0:i1] * inv_s - y0
            dz = self._mz[i0:i1] * inv_s - z0
            u0 = i00 * dx
            u1 = i10 * dx + i11 * dy
            u2 = i20 * dx + i21 * dy + i22 * dz
            absr[i0:i1] = abs(self._pm[i0:i1] * inv_s - np.sqrt(u0 * u0 + u1 * u1 + u2 * u2))
        used = self._wt[:n] > 0.5
        sigma = 1.4826 * float(np.median(absr[used]))
        thr = max(self.outlier_k * sigma, self.outlier_floor_uT * inv_s)
        before = self._n_eff()
        self._wt[:n] = np.where(absr > thr, 0.0, self._wt[:n])
        return int(before - self._n_eff() + 0.5)

    def solve(self, apply=True):
        """Run the calibration on the stored samples.  Returns a MagCalResult (never raises on bad
        data, never returns non-finite numbers).  If it converged and apply is True, the result
        becomes the active calibration used by correct()."""
        res = MagCalResult()
        self.result = res
        n = self._n
        res.n_samples = n
        if n < self.min_samples:
            res.reason = REASON_FEW
            return res
        s = float(np.mean(self._pm[:n]))
        if not (_finite(s) and s > 0.0):
            res.reason = REASON_NONFINITE
            return res
        if not self._scatter_ok(s):
            res.reason = REASON_VARIATION
            return res
        squared = self.squared_cost
        self._wt[:n] = 1.0  # every solve starts from all samples

        # ---- first guess
        p = None
        used = self.first_guess
        if used == "ellipsoid":
            p = self._guess_ellipsoid(s)
        elif used == "body":
            p = self._guess_body(s)
        if p is None:
            used = "identity"
            p = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        res.first_guess = used
        cost = self._pass(p, s, True, squared)
        if not _finite(cost):
            # a first guess can be far off; restart from the identity once
            if used != "identity":
                used = "identity"
                res.first_guess = used
                p = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
                cost = self._pass(p, s, True, squared)
            if not _finite(cost):
                res.reason = REASON_NONFINITE
                return res
        res.initial_rms_uT = self._rms_uT(p, s, squared, cost)

        # ---- Gauss-Newton (Eq. 2.13); then down-weight outliers (e.g. a reading taken with a coil
        # still energised) and refine, at most three rounds
        converged, reason, it = self._gauss_newton(p, s, squared, cost)
        res.iterations = it
        rounds = 0
        while converged and self.outlier_k > 0.0 and rounds < 3:
            rounds += 1
            if self._mark_outliers(p, s) == 0:
                break
            if self._n_eff() < self.min_samples:
                converged, reason = False, REASON_FEW
                break
            cost = self._pass(p, s, True, squared)
            converged, reason, it = self._gauss_newton(p, s, squared, cost)
            res.iterations += it
        res.n_outliers = self._n - int(self._n_eff() + 0.5)
        if not converged:
            res.reason = reason
            c_abs = self._pass(p, s, False, False)   # report where it stopped (telemetry)
            if _finite(c_abs):
                res.residual_rms_uT = math.sqrt(2.0 * c_abs / max(self._n_eff(), 1.0)) * s
            return res

        # ---- quality gate and uncertainty (residual in uT, so always evaluate the |.| residual)
        cost_abs = self._pass(p, s, True, False)
        if not _finite(cost_abs):
            res.reason = REASON_NONFINITE
            return res
        for v in p:
            if not _finite(v):
                res.reason = REASON_NONFINITE
                return res
        rms = math.sqrt(2.0 * cost_abs / self._n_eff()) * s
        ok_params = True
        for i in range(3):
            if not (_SCALE_MIN <= p[i] <= _SCALE_MAX):
                ok_params = False
            if not (abs(p[3 + i]) <= _ANGLE_MAX):
                ok_params = False
            if not (abs(p[6 + i]) * s <= self.max_bias_uT):
                ok_params = False
        res.residual_rms_uT = rms
        if not ok_params:
            res.reason = REASON_IMPLAUSIBLE
            return res
        if rms > self.max_residual_uT:
            res.reason = REASON_RESIDUAL
            return res
        self._sigma(res, s, rms / s)
        res._set(p, s)
        res.converged = True
        res.reason = REASON_OK
        if apply:
            self.set_calibration(res.T, res.bias)
        return res

    def residual_rms_uT(self, params):
        """|B| residual RMS (uT) of a calibration found elsewhere (e.g. by the simultaneous
        filter, thesis 5.2), p = [a, b, c, rho, lam, phi, x0, y0, z0] (bias in uT), on the
        stored samples: r_i = |B_pred,i| - |T^-1 (B~_i - beta)|, attitude-independent
        (Eq. 2.13's residual).  None with fewer than min_samples or a singular T."""
        n = self._n
        if n < self.min_samples or len(params) != _NP:
            return None
        s = float(np.mean(self._pm[:n]))
        if not (_finite(s) and s > 0.0):
            return None
        p = [float(params[i]) for i in range(6)] + [float(params[i]) / s for i in range(6, 9)]
        self._wt[:n] = 1.0
        c = self._pass(p, s, False, False)
        if not _finite(c):
            return None
        return math.sqrt(2.0 * c / self._n_eff()) * s

    def _rms_uT(self, p, s, squared, cost):
        if squared:
            cost = self._pass(p, s, False, False)
        return math.sqrt(2.0 * cost / self._n_eff()) * s

    def _sigma(self, res, s, rms_scaled):
        """1-sigma parameter uncertainty: rms * sqrt(diag((J^T J)^-1)) (self._N2 from the last pass)."""
        sol, aux = _spd_solve(self._N2, self._g2, _NP, 0.0, 1e-9)
        if sol is None:
            return
        low, d = aux
        e = np.zeros(_NP)
        for i in range(_NP):
            e[:] = 0.0
            e[i] = 1.0
            col = spy.linalg.solve_triangular(low, e, lower=True)
            v = math.sqrt(float(np.dot(col, col))) * d[i] * rms_scaled
            res.params_sigma[i] = v * s if i >= 6 else v
