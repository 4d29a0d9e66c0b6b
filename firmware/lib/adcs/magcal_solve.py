# Magnetometer calibration (adcs/magcal.py): the solver.  Gauss-Newton with a backtracking
# (Armijo) line search on the magnitude cost (Eq. 2.13), robust outlier down-weighting, the quality
# gate and the parameter uncertainty; solve() runs the whole pipeline described in adcs/magcal.py.
# Functions take the MagCal object as ``cal``; MagCal.solve() calls solve(cal, res, apply).
import math
from ulab import numpy as np
from ulab import scipy as spy

from adcs.magcal_model import (
    REASON_DIVERGED, REASON_FEW, REASON_IMPLAUSIBLE, REASON_MAXITER, REASON_NONFINITE, REASON_OK,
    REASON_RESIDUAL, REASON_UNOBSERVED, REASON_VARIATION, _ANGLE_MAX, _NP, _SCALE_MAX, _SCALE_MIN, _finite, _lower_inv,
    _spd_solve, _t_from_params, cost_pass, guess_body, guess_ellipsoid, model_u, n_eff, scatter_ok)


def gauss_newton(cal, p, s, squared, cost):
    # Gauss-Newton with backtracking (Armijo) line search from p (updated in place); cal._N2,
    # cal._g2 must hold J^T J, J^T r at p.  Returns (converged, reason, iterations).
    N = cal._N[:_NP, :_NP]
    g = cal._g[:_NP]
    N[:, :] = cal._N2
    g[:] = cal._g2
    it = 0
    pn = [0.0] * _NP
    while it < cal.max_iter:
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
            cn = cost_pass(cal, pn, s, True, squared)
            if _finite(cn) and cn <= cost + 1e-4 * t * slope:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            # no decrease possible: at the float32 floor (converged) or a failure
            if -slope <= 1e-6 * cost + 1e-12 or step_max < 1e-5:
                cost_pass(cal, p, s, True, squared)  # restore J^T J at p
                return True, REASON_OK, it
            return False, REASON_DIVERGED, it
        dec = cost - cn
        for i in range(_NP):
            p[i] = pn[i]
        cost = cn
        N[:, :] = cal._N2
        g[:] = cal._g2
        if t * step_max < 1e-5 or (t == 1.0 and dec <= 1e-7 * cost):
            return True, REASON_OK, it
    return False, REASON_MAXITER, it


def _abs_resid(cal, i0, i1, q, inv_s):
    # |r_i| = ||B|/s - |u|| of samples i0..i1-1 (a chunk-sized transient; magcal_model.model_u)
    u0, u1, u2 = model_u(cal, i0, i1, q, inv_s)
    return abs(cal._pm[i0:i1] * inv_s - np.sqrt(u0 * u0 + u1 * u1 + u2 * u2))


def mark_outliers(cal, p, s):
    # Robust outlier rejection: residuals |r_i| (scaled units) of the used samples, robust
    # sigma = 1.4826 * median |r|, and weight 0 for |r_i| > max(outlier_k * sigma, floor).
    # Only chunk-sized transients (an n-sized one needs a hole that size in a fragmented heap):
    # the residuals go to cal._abs, the rejected samples' and the unused tail's as 1e30 so that
    # they sort last; sorted in place, the m used ones' median is read from the front; a second
    # pass derives each chunk's residuals again for the weights.  -> number newly rejected.
    t00, t10, t11, t20, t21, t22 = _t_from_params(p)
    q = _lower_inv(t00, t10, t11, t20, t21, t22) + (p[6], p[7], p[8])
    inv_s = 1.0 / s
    n = cal._n
    ch = cal.chunk
    absr = cal._abs
    absr[n:] = 1e30
    for i0 in range(0, n, ch):
        i1 = min(i0 + ch, n)
        absr[i0:i1] = np.where(cal._wt[i0:i1] > 0.5, _abs_resid(cal, i0, i1, q, inv_s), 1e30)
    before = n_eff(cal)
    m = int(before + 0.5)
    if m < 1:
        return 0
    absr.sort()
    med = float(absr[(m - 1) // 2]) if m % 2 else 0.5 * (float(absr[m // 2 - 1]) + float(absr[m // 2]))
    thr = max(cal.outlier_k * 1.4826 * med, cal.outlier_floor_uT * inv_s)
    for i0 in range(0, n, ch):
        i1 = min(i0 + ch, n)
        cal._wt[i0:i1] = np.where(_abs_resid(cal, i0, i1, q, inv_s) > thr, 0.0, cal._wt[i0:i1])
    return int(before - n_eff(cal) + 0.5)


def solve(cal, res, apply=True):
    # Run the calibration on the stored samples.  Returns a MagCalResult (never raises on bad
    # data, never returns non-finite numbers).  If it converged and apply is True, the result
    # becomes the active calibration used by correct().
    n = cal._n
    res.n_samples = n
    if n < cal.min_samples:
        res.reason = REASON_FEW
        return res
    s = float(np.mean(cal._pm[:n]))
    if not (_finite(s) and s > 0.0):
        res.reason = REASON_NONFINITE
        return res
    if not scatter_ok(cal, s):
        res.reason = REASON_VARIATION
        return res
    squared = cal.squared_cost
    cal._wt[:n] = 1.0  # every solve starts from all samples

    # ---- first guess
    p = None
    used = cal.first_guess
    if used == "ellipsoid":
        p = guess_ellipsoid(cal, s)
    elif used == "body":
        p = guess_body(cal, s)
    if p is None:
        used = "identity"
        p = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    res.first_guess = used
    cost = cost_pass(cal, p, s, True, squared)
    if not _finite(cost):
        # a first guess can be far off; restart from the identity once
        if used != "identity":
            used = "identity"
            res.first_guess = used
            p = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            cost = cost_pass(cal, p, s, True, squared)
        if not _finite(cost):
            res.reason = REASON_NONFINITE
            return res
    res.initial_rms_uT = rms_uT(cal, p, s, squared, cost)

    # ---- Gauss-Newton (Eq. 2.13); then down-weight outliers (e.g. a reading taken with a coil
    # still energised) and refine, at most three rounds
    converged, reason, it = gauss_newton(cal, p, s, squared, cost)
    res.iterations = it
    rounds = 0
    while converged and cal.outlier_k > 0.0 and rounds < 3:
        rounds += 1
        if mark_outliers(cal, p, s) == 0:
            break
        if n_eff(cal) < cal.min_samples:
            converged, reason = False, REASON_FEW
            break
        cost = cost_pass(cal, p, s, True, squared)
        converged, reason, it = gauss_newton(cal, p, s, squared, cost)
        res.iterations += it
    res.n_outliers = cal._n - int(n_eff(cal) + 0.5)
    if not converged:
        res.reason = reason
        c_abs = cost_pass(cal, p, s, False, False)   # report where it stopped (telemetry)
        if _finite(c_abs):
            res.residual_rms_uT = math.sqrt(2.0 * c_abs / max(n_eff(cal), 1.0)) * s
        return res

    # ---- quality gate and uncertainty (residual in uT, so always evaluate the |.| residual)
    cost_abs = cost_pass(cal, p, s, True, False)
    if not _finite(cost_abs):
        res.reason = REASON_NONFINITE
        return res
    for v in p:
        if not _finite(v):
            res.reason = REASON_NONFINITE
            return res
    rms = math.sqrt(2.0 * cost_abs / n_eff(cal)) * s
    ok_params = True
    for i in range(3):
        if not (_SCALE_MIN <= p[i] <= _SCALE_MAX):
            ok_params = False
        if not (abs(p[3 + i]) <= _ANGLE_MAX):
            ok_params = False
        if not (abs(p[6 + i]) * s <= cal.max_bias_uT):
            ok_params = False
    res.residual_rms_uT = rms
    if not ok_params:
        res.reason = REASON_IMPLAUSIBLE
        return res
    if rms > cal.max_residual_uT:
        res.reason = REASON_RESIDUAL
        return res
    if not sigma(cal, res, s, rms / s) and cal.max_sigma > 0.0:
        res.reason = REASON_UNOBSERVED
        return res
    if cal.max_sigma > 0.0:
        for i in range(6):
            if not (res.params_sigma[i] <= cal.max_sigma):
                res.reason = REASON_UNOBSERVED
                return res
    res._set(p, s)
    res.converged = True
    res.reason = REASON_OK
    if apply:
        cal.set_calibration(res.T, res.bias)
    return res


def rms_uT(cal, p, s, squared, cost):
    if squared:
        cost = cost_pass(cal, p, s, False, False)
    return math.sqrt(2.0 * cost / n_eff(cal)) * s


def sigma(cal, res, s, rms_scaled):
    # 1-sigma parameter uncertainty: rms * sqrt(diag((J^T J)^-1)) (cal._N2 from the last pass).
    # -> False when the normal matrix is singular (nothing is known about the parameters).
    sol, aux = _spd_solve(cal._N2, cal._g2, _NP, 0.0, 1e-9)
    if sol is None:
        return False
    low, d = aux
    e = np.zeros(_NP)
    for i in range(_NP):
        e[:] = 0.0
        e[i] = 1.0
        col = spy.linalg.solve_triangular(low, e, lower=True)
        v = math.sqrt(float(np.dot(col, col))) * d[i] * rms_scaled
        res.params_sigma[i] = v * s if i >= 6 else v
    return True
