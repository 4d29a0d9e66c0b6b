# The square-root MEKF's measurement update, as plain functions of the filter ``flt`` (an
# adcs.mekf.MEKF): TRIAD (re)initialisation, the batch of magnetometer and lit-diode rows
# linearised at the prior state (Eq. 5.22), the per-block chi-square gates (with noise inflation
# up to gate_hard and the worst-diode drop), and the square-root Joseph update (Eq. 5.28,
# Algorithm 1 lines 7-15) with its multiplicative attitude / additive parameter commit.
# MEKF.init_triad / update call these; see adcs/mekf.py.
import math

from ulab import numpy as np
from ulab.scipy import linalg as spla

from adcs import quat
from adcs import sunsensor
from adcs import triad as _triad
from adcs.mekf_config import _DEG
from adcs import mekf_models
from adcs.mekf_models import _finite, _finite_vec

# update() return values
UPD_NONE = 0       # nothing applied (no usable data, not initialised, or all rejected)
UPD_OK = 1         # at least one measurement block applied
UPD_INIT = 2       # attitude (re)initialised by TRIAD in this call

# 99.99 % chi-square quantiles, 1..9 degrees of freedom
_CHI2 = (15.137, 18.421, 21.108, 23.513, 25.745, 27.856, 29.878, 31.828, 33.720)


def _cos_angle(u, v):
    # cos of the angle between two 3-vectors (None if either is zero)
    uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if not (uu > 0.0 and vv > 0.0):
        return None
    c = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / math.sqrt(uu * vv)
    return max(-1.0, min(1.0, c))


def _chi2_limit(m):
    if m <= len(_CHI2):
        return _CHI2[m - 1]
    return m + 6.0 * math.sqrt(2.0 * m)


def init_triad(flt, mag_uT, sun, B_eci_uT, s_eci_unit, albedo=None):
    # (Re)initialise the attitude by TRIAD: primary = diode Sun vector,
    # secondary = corrected magnetometer; references = on-board Sun and IGRF.
    #
    # First initialisation: covariance reset ``'all'``; a re-initialisation
    # resets only the attitude block (calibration and bias kept). ``albedo``
    # (per-diode, AM0 units) is subtracted from the currents before the Sun
    # fit; pass None unless it was evaluated with a usable prior attitude.
    # Returns True on success (False: no usable Sun vector or degenerate).
    try:
        if not (_finite_vec(mag_uT, 3) and _finite_vec(sun, flt.N)
                and _finite_vec(B_eci_uT, 3) and _finite_vec(s_eci_unit, 3)):
            return False
        sb = flt.sun_body(sun, albedo, flt._tmp3)
        if sb is None:
            return False
        bb = flt.correct_mag(mag_uT, flt._tmp3b)
        # geometry gates (mekf_config: triad_min_sep_deg, triad_max_mismatch_deg)
        cb = _cos_angle(sb, bb)
        cr = _cos_angle(s_eci_unit, B_eci_uT)
        lim = math.cos(float(flt.cfg["triad_min_sep_deg"]) * _DEG)
        if (cb is None or cr is None or abs(cb) > lim or abs(cr) > lim
                or abs(math.acos(cb) - math.acos(cr)) > float(flt.cfg["triad_max_mismatch_deg"]) * _DEG):
            flt.rejected["triad_geometry"] += 1
            return False
        qn = _triad.triad(sb, bb, s_eci_unit, B_eci_uT, flt._qc)
        if qn is None or not _finite_vec(qn, 4):
            return False
    except (ValueError, ZeroDivisionError):
        return False
    try:
        if flt.initialized:
            flt.reset_covariance("attitude")
            flt.reinits += 1
        else:
            flt.reset_covariance("all")
    except MemoryError:
        flt.rejected["memory"] += 1
        return False
    for i in range(4):
        flt.q[i] = qn[i]
    flt.initialized = True
    flt.needs_init = False
    flt._gated_run = 0
    flt._mag_gated_run = 0
    return True


# ------------------------------------------------------------------ update
def update(flt, mag_uT, sun, B_eci_uT, s_eci_unit, lit_fraction, albedo=None):
    # Measurement update (Algorithm 1 lines 7-15). Returns UPD_NONE/UPD_OK/UPD_INIT.
    #
    # ``mag_uT``: RAW magnetometer reading in B (uT) or None. In 'mekf' and
    # 'diode-cal' modes it is corrected with the stored calibration
    # (``set_mag_params``); in 'simultaneous' mode the raw reading is
    # modelled as ``T(s, zeta) Q(q)^T B_N + beta_B``.
    # ``sun``: the N diode signals (AM0 units) or None. ``B_eci_uT``: on-board
    # IGRF field in the inertial frame. ``s_eci_unit``: unit satellite->Sun
    # vector, inertial. ``lit_fraction``: geometric illumination in [0, 1]
    # (0 = umbra; diode rows are skipped below ``lit_min``, and the direct
    # term is scaled by it otherwise). ``albedo``: per-diode albedo
    # irradiance in AM0 units (N) evaluated at the current attitude
    # estimate, or None; it is treated as known (no Jacobian with respect
    # to the attitude).
    #
    # Not initialised (or ``needs_init``): tries TRIAD (needs sunlight) and
    # returns UPD_INIT on success.
    flt.last_rows = 0
    mag_ok = False
    sun_ok = False
    try:
        if B_eci_uT is None or len(B_eci_uT) != 3 or not _finite_vec(B_eci_uT, 3):
            flt.rejected["nonfinite_input"] += 1
            return UPD_NONE
        if mag_uT is not None:
            if len(mag_uT) == 3 and _finite_vec(mag_uT, 3):
                mag_ok = True
            else:
                flt.rejected["nonfinite_input"] += 1
        lit = 0.0
        if sun is not None:
            lit = float(lit_fraction)
            if (len(sun) == flt.N and _finite_vec(sun, flt.N) and s_eci_unit is not None
                    and len(s_eci_unit) == 3 and _finite_vec(s_eci_unit, 3) and _finite(lit)
                    and (albedo is None or (len(albedo) == flt.N and _finite_vec(albedo, flt.N)))):
                sun_ok = True
            else:
                flt.rejected["nonfinite_input"] += 1
        if sun_ok and lit < float(flt.cfg["lit_min"]):
            sun_ok = False
            flt.n_eclipse += 1
        if lit > 1.0:
            lit = 1.0
    except (TypeError, ValueError):
        flt.rejected["nonfinite_input"] += 1
        return UPD_NONE
    if not flt.initialized or flt.needs_init:
        # (albedo is attitude-dependent: not used for the TRIAD of an unknown attitude)
        if mag_ok and sun_ok and init_triad(flt, mag_uT, sun, B_eci_uT, s_eci_unit, None):
            return UPD_INIT
        if not flt.initialized:
            return UPD_NONE
    applied = False
    gated = False
    try:
        r = _batch(flt, mag_ok, mag_uT, B_eci_uT, sun_ok, sun, s_eci_unit, lit, albedo)
        if r == 1:
            applied = True
        elif r == 2:
            gated = True
    except (ValueError, ZeroDivisionError):
        flt.rejected["linalg"] += 1
    except MemoryError:
        flt.rejected["memory"] += 1
    flt._FCt = None
    if applied:
        flt._gated_run = 0
        flt.n_update += 1
    elif gated:
        flt._gated_run += 1
    lim = int(flt.cfg["reinit_after"])
    if lim > 0 and (flt._gated_run >= lim or flt._mag_gated_run >= lim):
        flt.needs_init = True
    return UPD_OK if applied else UPD_NONE


def _batch(flt, mag_ok, mag_uT, B_eci_uT, sun_ok, sun, s_eci_unit, lit, albedo):
    # Stack the magnetometer rows (0..2) and the lit diode rows (then on), all
    # linearised at the prior state, normalise them, chi-square gate each block
    # on its own normalised innovation, and apply the accepted rows in ONE
    # square-root update. Returns 1 applied, 2 all gated, 0 nothing usable.
    n = flt.n
    D = flt.D
    H = flt._H
    mm = 0
    if mag_ok:
        Bn = mekf_models.mag_rows(flt, mag_uT, B_eci_uT)
        if Bn > 1.0:                 # < 1 uT: no usable field
            sig = float(flt.cfg["sigma_mag_uT"])
            fr = float(flt.cfg["sigma_mag_frac"]) * Bn
            if fr > 0.0:
                sig = math.sqrt(sig * sig + fr * fr)
            flt._sig[0:3] = sig
            mm = 3
        else:
            flt.rejected["nonfinite_input"] += 1
    ms = 0
    if sun_ok:
        ms = mekf_models.sun_rows(flt, sun, s_eci_unit, lit, albedo, mm)   # (sets their _sig)
    m = mm + ms
    if m == 0:
        return 0
    # whitened rows in normalised units: z~ = (y - h) / sigma, H~ = H diag(D) / sigma
    z = flt._z[0:m]
    z[:] = flt._y[0:m]
    z -= flt._h[0:m]
    iv = 1.0 / flt._sig[0:m]
    z *= iv
    Hm = H[0:m, :]
    Hm *= D[0:n]
    Hm *= iv.reshape((m, 1))
    iv = None
    if not _finite(np.sum(z)):
        flt.rejected["nonfinite_result"] += 1
        return 0
    # C~ P^(1/2): FCt = H~ U (P = U U^T); the gates, the gain and the new factor all start here.
    # Into the preallocated rows, 3 at a time (<= 0.4 KB transients)
    FC = flt._FC[0:m, :]
    U = flt._U
    r = 0
    while r < m:
        e = r + 3 if r + 3 < m else m
        FC[r:e, :] = np.dot(Hm[r:e, :], U)
        r = e
    flt._FCt = FC
    FC = U = None
    # per-block gates (thesis has none; an absurd innovation must not enter)
    a = 0
    b = m
    gated = False
    if mm:
        chi2 = _block_chi2(flt, 0, mm)
        flt.last_chi2_mag = chi2
        if _gate(flt, chi2, 0, mm, "gate_mag", "mag", True):
            a = mm
            gated = True
            # gated although |B| agrees with the model: counted towards a re-init (lockout)
            y, h = flt._y, flt._h
            hn = math.sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2])
            yn = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
            if abs(yn - hn) <= float(flt.cfg["lockout_norm_frac"]) * hn + 1.0:
                flt._mag_gated_run += 1
            else:
                flt._mag_gated_run = 0
        else:
            flt._mag_gated_run = 0
    if ms:
        chi2 = _block_chi2(flt, mm, ms)
        if ms >= 3 and not (mm and a) and _over(flt, chi2, ms) > float(flt.cfg["gate_hard"]):
            # one bad diode (stuck, shadowed, glint) must not veto the others:
            # drop the row with the largest standardised innovation, gate again
            # (only when the magnetometer block, if any, agreed with the state)
            ms = _drop_worst_row(flt, mm, ms)
            chi2 = _block_chi2(flt, mm, ms)
            flt.rejected["diode_row_dropped"] += 1
        flt.last_chi2_sun = chi2
        b = mm + ms
        # (no inflation for the diodes when the magnetometer block was rejected)
        if _gate(flt, chi2, mm, ms, "gate_sun", "sun", not (mm and a)):
            b = mm
            gated = True
    if b <= a:
        flt._FCt = None
        return 2 if gated else 0
    r = _apply(flt, a, b)
    flt._FCt = None
    return r


def _over(flt, chi2, m):
    # chi2 / L (L = the gate); 0 when gating is off
    if not flt.cfg["gate"]:
        return 0.0
    return chi2 / (float(flt.cfg["gate_scale"]) * _chi2_limit(m))


def _gate(flt, chi2, r0, m, reason, block, may_inflate):
    # True = reject the block. Between the gate L and gate_hard L the block is
    # kept with its noise inflated by sqrt(chi2 / L) (so its chi2 drops to <= L):
    # an overconfident filter (model errors not in V) keeps using good data,
    # while garbage (far beyond the gate) is rejected.
    if not _finite(chi2):
        flt.rejected["nonfinite_result"] += 1
        return True
    r = _over(flt, chi2, m)
    if r <= 1.0:
        return False
    if may_inflate and r <= float(flt.cfg["gate_hard"]):
        k = 1.0 / math.sqrt(r)               # noise sigma x sqrt(r): whitened rows / sqrt(r)
        rows = flt._FCt[r0:r0 + m, :]
        rows *= k
        zb = flt._z[r0:r0 + m]
        zb *= k
        flt.inflated[block] += 1
        return False
    flt.rejected[reason] += 1
    return True


def _drop_worst_row(flt, r0, m):
    # Remove, among rows r0..r0+m-1, the one with the largest z~_r^2 / S~_rr
    # (S~_rr = |FCt_r|^2 + 1, whitened); the last row moves into its slot. Returns m - 1.
    FCt = flt._FCt
    z = flt._z
    worst = r0
    wv = -1.0
    for r in range(r0, r0 + m):
        c = FCt[r, :]
        zr = z[r]
        v = zr * zr / (np.dot(c, c) + 1.0)
        if v > wv:
            wv = v
            worst = r
    last = r0 + m - 1
    if worst != last:
        FCt[worst, :] = FCt[last, :]
        z[worst] = z[last]
    return m - 1


def _gram(R):
    # R R^T + I (m x m, exactly symmetric: the same products in the same order both ways)
    k = R.shape[0]
    S = np.dot(R, R.T)
    d = S.reshape((k * k,))[0:k * k:k + 1]
    d += 1.0
    return S


def _block_chi2(flt, r0, m):
    # Normalised innovation squared z^T S^-1 z of rows r0..r0+m-1, whitened:
    # S~ = C~ P C~^T + I = FCt FCt^T + I (>= I), chi2 = |L^-1 z~|^2 with L L^T = S~.
    L = np.linalg.cholesky(_gram(flt._FCt[r0:r0 + m, :]))
    w = spla.solve_triangular(L, flt._z[r0:r0 + m], lower=True)
    return np.dot(w, w)


def _apply(flt, a, b):
    # Square-root update with the whitened rows a..b-1 (Algorithm 1 lines 8-15) in normalised
    # units, P = U U^T, R = FCt[a:b] = C~ U:
    #   dx = P C~^T S~^-1 z~ = U R^T (S~^-1 z~),  S~ = R R^T + I                (lines 9, 11)
    #   P+ = P - P C~^T S~^-1 C~ P = U (I + R^T R)^-1 U^T                       (Woodbury)
    #      = U+ U+^T with U+ = U L^-T, L L^T = I + R^T R (Cholesky in place, _cholesky_lower;
    #        I + R^T R >= I, so no
    #        cancellation and every pivot >= 1); U+ is upper (U upper, L^-T upper): row j of U+
    #        solves L x = U[j, :] (Eq. 5.28's factor without the (n + m) x n Joseph QR).
    # dx and its checks come first; then the factor is replaced in place.
    n = flt.n
    D = flt.D
    R = flt._FCt[a:b, :]
    zr = flt._z[a:b]
    U = flt._U
    y = np.dot(np.linalg.inv(_gram(R)), zr)
    dx = flt._dx
    dx[:] = np.dot(U, np.dot(y, R))
    y = None
    if not _finite(np.sum(dx)):
        flt.rejected["nonfinite_result"] += 1
        return 0
    # physical correction
    p = flt._tmp3b
    p[:] = dx[0:3]
    p *= D[0:3]
    if not (np.dot(p, p) < 1.0):                        # > 57 deg in one step
        flt.rejected["absurd_step"] += 1
        return 2
    N = flt.N
    if n > 6:
        iC = flt.i_C
        if not np.min(flt.C + dx[iC:iC + N] * D[iC:iC + N]) > 0.05:
            flt.rejected["absurd_step"] += 1
            return 2
        if n > flt.i_s:
            i = flt.i_s
            if not np.min(flt.mag_s + dx[i:i + 3] * D[i:i + 3]) > 0.05:
                flt.rejected["absurd_step"] += 1
                return 2
    dq = quat.exp_rv(p, flt._dq)
    qc = quat.qmul(flt.q, dq, flt._qc)
    quat.normalize(qc)
    # the new factor, row by row in place (row j of U+ needs only row j of U)
    # I + R^T R into the preallocated n x n G, in blocks of <= 3 rows (<= 0.4 KB transients:
    # two n x n arrays at once, this product and cholesky's result, needed two free 4.4 KB
    # blocks, which a fragmented heap may not have)
    G = flt._G
    r = 0
    while r < n:
        e = r + 3 if r + 3 < n else n
        G[r:e, :] = np.dot(R[:, r:e].T, R)
        r = e
    d = flt._Gf[0:n * n:n + 1]
    d += 1.0
    d = None
    _cholesky_lower(G, n)
    for j in range(n):
        U[j, :] = spla.solve_triangular(G, U[j, :], lower=True)
    if not _finite(np.sum(U)):                          # (never with finite rows: L >= I)
        flt.reset_covariance("all")
        flt.rejected["nonfinite_result"] += 1
    # commit (Algorithm 1 line 15): multiplicative attitude, additive rest
    flt.q[:] = qc
    _add(flt.bias_rad_s, dx, D, 3, 3)
    if n > 6:
        _add(flt.C, dx, D, flt.i_C, N)
        _add(flt.alpha, dx, D, flt.i_alpha, N)
        _add(flt.eps, dx, D, flt.i_eps, N)
        sunsensor.normals(flt.alpha, flt.eps, flt.normals)
        if n > flt.i_s:
            _add(flt.mag_s, dx, D, flt.i_s, 3)
            _add(flt.mag_zeta, dx, D, flt.i_zeta, 3)
            _add(flt.mag_bias_uT, dx, D, flt.i_bmag, 3)
    m = b - a
    flt.last_rows = m
    return 1


def _cholesky_lower(G, n):
    # In place: the lower triangle of the symmetric n x n G becomes L with L L^T = G (the upper
    # triangle is left as it was, solve_triangular(lower=True) reads only the lower one).
    # Right-looking, in diagonal blocks of <= 11: L11 = chol(G11) (ulab), L21 = G21 L11^-T (row
    # solves), G22 -= L21 L21^T (4 rows at a time), then the same on G22.  ulab's cholesky of the
    # whole G would allocate an n x n result (4.4 KB at 33 states); here no transient exceeds
    # 11 x 11 or 4 x (n - 11) floats (0.5 KB).  G = I + R^T R, so every pivot is >= 1; G22 stays
    # exactly symmetric (each entry of L21 L21^T is the same products in the same order both
    # ways), as ulab's symmetry check wants.
    k0 = 0
    while k0 < n:
        k1 = k0 + 11 if k0 + 11 < n else n
        L11 = np.linalg.cholesky(G[k0:k1, k0:k1])
        G[k0:k1, k0:k1] = L11
        if k1 < n:
            for i in range(k1, n):
                G[i, k0:k1] = spla.solve_triangular(L11, G[i, k0:k1], lower=True)
            L21 = G[k1:n, k0:k1]
            r = k1
            while r < n:
                e = r + 4 if r + 4 < n else n
                G2 = G[r:e, k1:n]
                G2 -= np.dot(G[r:e, k0:k1], L21.T)
                r = e
            L21 = G2 = None
        L11 = None
        k0 = k1


def _add(x, dx, D, i, k):
    # x += dx[i:i+k] D[i:i+k] (normalised correction to physical units)
    t = dx[i:i + k] * D[i:i + k]
    x += t
