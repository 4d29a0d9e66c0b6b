# Magnetometer calibration (adcs/magcal.py): the model and its Jacobian.  Eq. 3.11 maps between
# the parameters p = [a, b, c, rho, lam, phi, x0, y0, z0] and the lower-triangular T, the cost pass
# over the stored samples (residuals, blocked normal equations J^T J, J^T r with the analytic
# Jacobian), the field-variation check, the two linear first guesses and the float32-safe SPD solve.
# Split from magcal.py so that no single file's compile peak is large on the device; the functions
# take the MagCal object (its samples and work arrays) as ``cal``.  Method: see adcs/magcal.py.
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
REASON_UNOBSERVED = "scale or axes not observed (parameter sigma too large)"

_NP = 9
_INF = float("inf")
# plausibility bounds of the result (hard-iron bias bound is a constructor argument)
_SCALE_MIN = 0.25
_SCALE_MAX = 4.0
_ANGLE_MAX = 0.6  # rad, about 34 deg of non-orthogonality


def _t_from_params(p):
    # Eq. 3.11: entries (T00, T10, T11, T20, T21, T22) of T from p = [a, b, c, rho, lam, phi, ...].
    a, b, c, rho, lam, phi = p[0], p[1], p[2], p[3], p[4], p[5]
    cl = math.cos(lam)
    return (a, b * math.sin(rho), b * math.cos(rho),
            c * math.sin(lam), c * math.sin(phi) * cl, c * math.cos(phi) * cl)


def _lower_inv(t00, t10, t11, t20, t21, t22):
    # Inverse of a 3x3 lower-triangular matrix (closed form); returns its 6 lower entries.
    i00 = 1.0 / t00
    i11 = 1.0 / t11
    i22 = 1.0 / t22
    i10 = -t10 * i00 * i11
    i21 = -t21 * i11 * i22
    i20 = (t10 * t21 - t11 * t20) * i00 * i11 * i22
    return i00, i10, i11, i20, i21, i22


def _params_from_t(t00, t10, t11, t20, t21, t22):
    # Inverse of Eq. 3.11 (as the thesis code extracted them). None if T is not of that form.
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
    # Solve nmat x = rhs for a symmetric positive (semi)definite n x n nmat, stably in float32:
    # Jacobi scaling to a unit diagonal, optional Levenberg damping on the scaled matrix, lower
    # Cholesky, two triangular solves on dense copies.  Returns (x, L, dinv) or (None, reason).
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


def model_u(cal, i0, i1, q, inv_s):
    # u = T^-1 (B~ - beta) of samples i0..i1-1 (scaled units, chunk-sized arrays); q = the six
    # lower entries of T^-1 and the bias (x0, y0, z0)
    i00, i10, i11, i20, i21, i22, x0, y0, z0 = q
    dx = cal._mx[i0:i1] * inv_s - x0
    dy = cal._my[i0:i1] * inv_s - y0
    dz = cal._mz[i0:i1] * inv_s - z0
    return i00 * dx, i10 * dx + i11 * dy, i20 * dx + i21 * dy + i22 * dz


def cost_pass(cal, p, s, want_jac, squared):
    # One sweep over the samples at parameters p (biases in units of s).  Returns the cost
    # 0.5*sum(r^2) (scaled units) and, if want_jac, fills cal._N2 = J^T J and cal._g2 = J^T r
    # block by block (Eq. 2.13 and its analytic Jacobian).
    t00, t10, t11, t20, t21, t22 = _t_from_params(p)
    if not (t00 > 1e-6 and t11 > 1e-6 and t22 > 1e-6):
        return _INF
    i00, i10, i11, i20, i21, i22 = _lower_inv(t00, t10, t11, t20, t21, t22)
    b, c = p[1], p[2]
    sr, cr = math.sin(p[3]), math.cos(p[3])
    sl, cl = math.sin(p[4]), math.cos(p[4])
    sp, cp = math.sin(p[5]), math.cos(p[5])
    q = (i00, i10, i11, i20, i21, i22, p[6], p[7], p[8])
    inv_s = 1.0 / s
    n = cal._n
    ch = cal.chunk
    J = cal._J
    rb = cal._r
    if want_jac:
        cal._N2[:, :] = 0.0
        cal._g2[:] = 0.0
    cost = 0.0
    for i0 in range(0, n, ch):
        i1 = min(i0 + ch, n)
        m = i1 - i0
        u0, u1, u2 = model_u(cal, i0, i1, q, inv_s)
        nu = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        e = cal._pm[i0:i1] * inv_s
        wt = cal._wt[i0:i1]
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
        cal._N2 += np.dot(Jv, Jv.T)
        cal._g2 += np.dot(Jv, rb)
    if not _finite(cost):
        return _INF
    return cost


def scatter_ok(cal, s):
    # Too-little-variation check: the smallest std of B~ along any direction (eigenvalues of
    # the 3x3 scatter matrix) must be >= min_spread * (RMS of |B~|).  Scaled by s for float32.
    n = cal._n
    inv_s = 1.0 / s
    cols = (cal._mx[:n] * inv_s, cal._my[:n] * inv_s, cal._mz[:n] * inv_s)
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
    return _finite(lmin) and lmin >= cal.min_spread * cal.min_spread * ms2


def guess_ellipsoid(cal, s):
    # Linear magnitude fit B~^T M B~ - 2 v^T B~ + k = |B_pred|^2 (10 unknowns, blocked normal
    # equations), M = A^T A with A = T^-1 lower-triangular.  Returns p (9) or None.
    n = cal._n
    ch = cal.chunk
    Q = cal._J
    rb = cal._r
    N = cal._N
    g = cal._g
    N[:, :] = 0.0
    g[:] = 0.0
    inv_s = 1.0 / s
    for i0 in range(0, n, ch):
        i1 = min(i0 + ch, n)
        m = i1 - i0
        x = cal._mx[i0:i1] * inv_s
        y = cal._my[i0:i1] * inv_s
        z = cal._mz[i0:i1] * inv_s
        e = cal._pm[i0:i1] * inv_s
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


def guess_body(cal, s):
    # Thesis Eqs. 5.2-5.4: B~ = T B_pred + beta, linear least squares in the lower entries of T
    # and beta (one 4x4 Gram matrix of [Bx, By, Bz, 1], three nested sub-problems).
    n = cal._n
    ch = cal.chunk
    D = cal._J
    inv_s = 1.0 / s
    G = np.zeros((4, 4))
    hx = np.zeros(4)
    hy = np.zeros(4)
    hz = np.zeros(4)
    for i0 in range(0, n, ch):
        i1 = min(i0 + ch, n)
        m = i1 - i0
        D[:, :] = 0.0
        D[0, :m] = cal._px[i0:i1] * inv_s
        D[1, :m] = cal._py[i0:i1] * inv_s
        D[2, :m] = cal._pz[i0:i1] * inv_s
        D[3, :m] = 1.0
        Dv = D[:4, :]
        G += np.dot(Dv, Dv.T)
        cal._r[:] = 0.0
        cal._r[:m] = cal._mx[i0:i1] * inv_s
        hx += np.dot(Dv, cal._r)
        cal._r[:m] = cal._my[i0:i1] * inv_s
        hy += np.dot(Dv, cal._r)
        cal._r[:m] = cal._mz[i0:i1] * inv_s
        hz += np.dot(Dv, cal._r)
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


def n_eff(cal):
    return float(np.sum(cal._wt[:cal._n]))
