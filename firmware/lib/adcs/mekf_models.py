# The square-root MEKF's models, as plain functions of the filter ``flt`` (an adcs.mekf.MEKF):
# the time update (thesis Eqs. 5.6-5.12, Algorithm 1 lines 4-5: attitude propagation and the
# factor's QR predict with the dynamics Jacobian of Eqs. 5.12/5.33) and the measurement models
# (magnetometer Eqs. 5.13-5.14 and, in the simultaneous mode, 2.10-2.12 / 5.34-5.36; diodes
# Eqs. 5.15-5.21, clipped, with albedo).  MEKF.predict / dynamics_jacobian / measurement_model
# call these; states, units and numerics are described in adcs/mekf.py.
import math

from ulab import numpy as np

from adcs import quat
from adcs import sunsensor


def _finite(x):
    return x == x and -3.0e38 < x < 3.0e38


def _finite_vec(a, n):
    for i in range(n):
        x = a[i]
        if not (x == x and -3.0e38 < x < 3.0e38):
            return False
    return True


# -------------------------------------------------------------- prediction
def dynamics_jacobian(flt, gyro_rad_s, dt_s):
    # Physical error-state transition A (n x n, new array), thesis Eqs. 5.12/5.33:
    # ``[[exp(-[w - beta]x dt), -dt I, 0], [0, I, 0], [0, 0, I]]``.
    n = flt.n
    A = np.eye(n)
    g = flt._tmp3
    for i in range(3):
        g[i] = (gyro_rad_s[i] - flt.bias_rad_s[i]) * dt_s
    dq = quat.exp_rv(g, flt._dq)
    PhiT = quat.Q(dq)
    for i in range(3):
        for j in range(3):
            A[i, j] = PhiT[j, i]
        A[i, 3 + i] = -dt_s
    return A


def predict(flt, gyro_rad_s, dt_s, hold_rad_s=0.0):
    # Time update (thesis Eqs. 5.6-5.12, Algorithm 1 lines 4-5). Returns True if applied.
    #
    # ``q <- q (x) exp((w~ - beta) dt)``; parameters constant; the factor is
    # propagated with ``A`` of Eq. 5.12 (attitude/bias block ``-dt I``) and the
    # process noise ``sqrt(W) = density * sqrt(dt)`` (Eq. 5.29 as densities).
    # On a linear-algebra failure the attitude is still propagated (the
    # factor is kept, the failure counted).
    try:
        dt = float(dt_s)
    except (TypeError, ValueError):
        flt.rejected["bad_dt"] += 1
        return False
    if not (_finite(dt) and 0.0 < dt <= float(flt.cfg["max_dt_s"])):
        flt.rejected["bad_dt"] += 1
        return False
    if gyro_rad_s is None or len(gyro_rad_s) != 3 or not _finite_vec(gyro_rad_s, 3):
        flt.rejected["nonfinite_input"] += 1
        return False
    g = flt._tmp3
    rmax = float(flt.cfg["max_rate_rad_s"])
    gx, gy, gz = gyro_rad_s
    bx, by, bz = flt.bias_rad_s
    g[0:3] = (gx - bx, gy - by, gz - bz)        # stored as float32, as the rate is used below
    gx, gy, gz = g
    if abs(gx) > rmax or abs(gy) > rmax or abs(gz) > rmax:
        flt.rejected["nonfinite_input"] += 1
        return False
    g[0:3] = (gx * dt, gy * dt, gz * dt)
    dq = quat.exp_rv(g, flt._dq)                 # Eqs. 5.7-5.9
    qc = quat.qmul(flt.q, dq, flt._qc)
    try:
        quat.normalize(qc)
    except ValueError:
        flt.rejected["nonfinite_result"] += 1
        return False
    ok = True
    try:
        _predict_factor(flt, dq, dt, hold_rad_s)
    except (ValueError, ZeroDivisionError):
        flt.rejected["linalg"] += 1
        ok = False
    except MemoryError:
        flt.rejected["memory"] += 1
        ok = False
    if not ok:
        _check_factor(flt)
    flt.q[:] = qc
    flt.n_predict += 1
    return ok


def _check_factor(flt):
    # After a failed in-place predict: keep U if it is still a valid factor
    # (the normal case: the failure happened before U was written), else
    # fall back to the initial covariance (never keep a broken factor).
    n = flt.n
    good = _finite(np.sum(flt._U)) and np.min(flt._diag()) > 0.0
    if not good:
        flt.reset_covariance("all")
        flt.rejected["nonfinite_result"] += 1


# The calibration states' random-walk noise (W2, tiny: ~1e-4 of sigma0 per sqrt(s)) is added
# for one block of six states every W2_EVERY predicts, by turns, each for the time since its
# last step (the same total; 33 states: five blocks, each every 150 s at 1 Hz): it needs a
# re-factorisation of the rows above the block, the attitude/bias noise of every step only a
# 6-row one.
W2_EVERY = 30


def rq_upper(Z, k, c, p0):
    # Upper-triangular R (k x k) with R R^T = Z Z^T for the k x c array Z (c >= p0 + k), by
    # Householder reflections from the right, rows k-1 .. 0 (row i eliminated into column
    # p0 + i; columns beyond it untouched). Works in place: R is Z[:, p0:p0 + k] afterwards,
    # with a positive diagonal and zeros left of it. No absolute threshold (only an exactly
    # zero row part is skipped). Temporaries: a (i, 1) and a <= 0.5 KB block of the rank-1 update.
    for i in range(k - 1, -1, -1):
        p = p0 + i
        x0 = Z[i, p]
        nb2 = np.dot(Z[i, 0:p], Z[i, 0:p]) if p > 0 else 0.0
        if not (nb2 > 0.0):
            if x0 < 0.0:
                col = Z[0:i + 1, p]
                col *= -1.0
            continue
        a = math.sqrt(x0 * x0 + nb2)
        v0 = -nb2 / (x0 + a) if x0 > 0.0 else x0 - a      # x0 - a without cancellation (Parlett)
        if i > 0:
            Z[i, p] = v0
            v = Z[i:i + 1, 0:p + 1]                      # the reflector, a row
            w = np.dot(Z[0:i, 0:p + 1], v.T)              # (i, 1)
            w *= 2.0 / (v0 * v0 + nb2)
            step = 128 // (p + 1) or 1                    # rank-1 update in blocks of <= 0.5 KB
            r = 0
            while r < i:
                e = r + step if r + step < i else i
                sub = Z[r:e, 0:p + 1]
                sub -= np.dot(w[r:e, :], v)
                r = e
        Z[i, 0:p] = 0.0
        Z[i, p] = a


def _predict_factor(flt, dq, dt, hold_rad_s=0.0):
    # U- with U- U-^T = A U U^T A^T + W (Algorithm 1 line 5) in normalised units, in place.
    # A (Eq. 5.12/5.33) differs from I only in rows 0..2: [exp(-[w]x dt), -dt I] on the
    # attitude and bias columns, so A U differs from U only in rows 0..2, and rows 6.. of U
    # stay zero left of column 6: only the 6 x 6 block [A U]_{0:6, 0:6} and sqrt(W1) (the
    # attitude/bias noise) need re-triangularising, an RQ of the 6 x 12 [block | sqrt(W1)].
    # Raises on failure before U is written.
    n = flt.n
    U = flt._U
    c = -dt * flt.D[3] / flt.D[0]          # -dt I of Eq. 5.12 in normalised units
    Phi = quat.Q(dq, flt._Phi)              # Q(dq) = exp([w]x dt); exp(-[w]x dt) = Q(dq)^T
    Y = np.dot(Phi.T, U[0:3, :])            # rows 0..2 of A U
    Y += U[3:6, :] * c
    rdt = math.sqrt(dt)
    sw = flt._sw
    sw[:] = flt._wd[0:6]
    sw *= rdt                               # sqrt(W): density * sqrt(dt)
    wg = flt._wg * dt                       # held gyro sample: sigma * dt per step
    if hold_rad_s > 0.0:                    # a stale rate (gyro outage), in quadrature
        wh = float(hold_rad_s) * dt / float(flt.cfg["sigma0_att_rad"])
        wg = math.sqrt(wg * wg + wh * wh)
    if wg > 0.0:
        s3 = sw[0:3]
        s3 *= s3
        s3 += wg * wg
        s3[:] = np.sqrt(s3)
    B = flt._B
    B[0:3, 0:6] = Y[:, 0:6]
    B[3:6, 0:6] = U[3:6, 0:6]
    B[:, 6:12] = 0.0
    flt._Bd[:] = sw
    rq_upper(B, 6, 12, 6)
    if not (_finite(np.sum(B)) and _finite(np.sum(Y))):
        raise ValueError("predict: non-finite factor")
    if n > 6:
        U[0:3, 6:n] = Y[:, 6:n]
    U[0:6, 0:6] = B[:, 6:12]
    if n > 6:
        acc = flt._w2_acc
        for i in range((n - 1) // 6):
            acc[i] += dt
        flt._w2_k += 1
        if flt._w2_k >= W2_EVERY:
            add_cal_noise(flt)


def add_cal_noise(flt, block=None):
    # U U^T + W2 for the next block of (up to) six calibration states (the next after ``block``
    # by turns, or ``block``), W2 = their random walk over the time since that block's last
    # step, in place: RQ of [G | U] (the n x (n + 6) work area), G = sqrt(W2) (g_c at row
    # 6 + 6 block + c, column c). Rows below the block have G = 0 and cost almost nothing.
    n = flt.n
    flt._w2_k = 0
    if n <= 6:
        return
    nb = (n - 1) // 6
    c = flt._w2_c if block is None else block
    flt._w2_c = (c + 1) % nb
    T = flt._w2_acc[c]
    flt._w2_acc[c] = 0.0
    if not (T > 0.0):
        return
    j0 = 6 + 6 * c
    k = 6 if j0 + 6 <= n else n - j0
    w = n + 6
    Z = flt._Z
    Z[:, 0:6] = 0.0
    g = flt._Zf[j0 * w:j0 * w + (k - 1) * (w + 1) + 1:w + 1]
    g[:] = flt._wd[j0:j0 + k]
    g *= math.sqrt(T)
    rq_upper(Z, n, w, 6)
    if not _finite(np.sum(flt._U)):
        flt.reset_covariance("all")
        flt.rejected["nonfinite_result"] += 1


# ------------------------------------------------------ measurement models
def mag_rows(flt, mag_uT, B_eci_uT):
    # Magnetometer rows (thesis Eqs. 5.13-5.14; simultaneous: 2.10-2.12, 5.34-5.36).
    # Fills flt._y, flt._h (uT), flt._H rows 0..2 (physical). Returns |B_N|.
    H = flt._H
    n = flt.n
    # (ndarrays are read by unpacking and written a row at a time: an element access allocates)
    bx, by, bz = quat.rotate_inv(flt.q, B_eci_uT, flt._tmp3)      # B_B = Q(q)^T B_N
    H[0:3, :] = 0.0
    if flt.mode == "simultaneous":
        a, bs, c = flt.mag_s
        z0, z1, z2 = flt.mag_zeta
        sr = math.sin(z0)
        cr = math.cos(z0)
        sl = math.sin(z1)
        cl = math.cos(z1)
        sp = math.sin(z2)
        cp = math.cos(z2)
        T = ((a, 0.0, 0.0), (bs * sr, bs * cr, 0.0), (c * sl, c * sp * cl, c * cp * cl))
        mb = flt.mag_bias_uT
        h = [0.0, 0.0, 0.0]
        r = 0
        for t0, t1, t2 in T:
            h[r] = t0 * bx + t1 * by + t2 * bz
            # d/d dphi = T [B_B]x
            H[r, 0:3] = (t1 * bz - t2 * by, -t0 * bz + t2 * bx, t0 * by - t1 * bx)
            r += 1
        b0, b1, b2 = mb
        flt._h[0:3] = (h[0] + b0, h[1] + b1, h[2] + b2)
        flt._y[0:3] = mag_uT
        i = flt.i_s                                          # Eq. 5.34
        H[0, i] = bx
        H[1, i + 1] = bx * sr + by * cr
        H[2, i + 2] = bx * sl + by * cl * sp + bz * cl * cp
        i = flt.i_zeta                                       # Eq. 5.35
        H[1, i] = bs * (bx * cr - by * sr)
        H[2, i + 1] = c * (bx * cl - by * sl * sp - bz * sl * cp)
        H[2, i + 2] = c * (by * cl * cp - bz * cl * sp)
        i = flt.i_bmag                                       # Eq. 5.36
        H[0, i] = 1.0
        H[1, i + 1] = 1.0
        H[2, i + 2] = 1.0
    else:
        flt._y[0:3] = flt.correct_mag(mag_uT, flt._tmp3b)
        flt._h[0:3] = (bx, by, bz)
        # d/d dphi = [B_B]x (Eq. 5.14)
        H[0, 0:3] = (0.0, -bz, by)
        H[1, 0:3] = (bz, 0.0, -bx)
        H[2, 0:3] = (-by, bx, 0.0)
    x, y, z = B_eci_uT
    return math.sqrt(x * x + y * y + z * z)


def sun_rows(flt, sun, s_eci_unit, lit, albedo, r0=0):
    # Diode rows (thesis Eqs. 5.15-5.21, clipped, albedo per diode in AM0 units).
    # Rows of dark diodes (predicted n^T s_B <= dark_margin) are dropped.
    # Fills flt._y, flt._h, flt._H rows r0..r0+m-1 (physical). Returns m.
    H = flt._H
    n = flt.n
    N = flt.N
    nrm = flt.normals
    sx, sy, sz = s_eci_unit
    sn = math.sqrt(sx * sx + sy * sy + sz * sz)
    if not (sn > 0.5):
        return 0
    sx, sy, sz = quat.rotate_inv(flt.q, s_eci_unit, flt._tmp3)    # s_B = Q(q)^T s_N
    sx /= sn
    sy /= sn
    sz /= sn
    margin = float(flt.cfg["dark_margin"])
    sd2 = float(flt.cfg["sigma_diode"])
    sd2 = sd2 * sd2
    ea_rel = float(flt.cfg["albedo_rel_err"])
    cal = n > 6
    m = r0
    for j in range(N):
        nx, ny, nz = nrm[j]
        cos_j = nx * sx + ny * sy + nz * sz
        if cos_j <= margin:
            continue
        Cj = flt.C[j]
        aj = 0.0 if albedo is None else albedo[j]
        ea = ea_rel * Cj * aj                                   # albedo-model error (1 sigma)
        flt._sig[m] = math.sqrt(sd2 + flt.diode_var_cal[j] + ea * ea)
        H[m, :] = 0.0
        flt._y[m] = sun[j]
        flt._h[m] = Cj * (lit * cos_j + aj)                   # Eq. 5.15 (clipped)
        k = Cj * lit
        # d/d dphi = C n^T [s_B]x = C (n x s_B)^T   (Eq. 5.17)
        H[m, 0:3] = (k * (ny * sz - nz * sy), k * (nz * sx - nx * sz), k * (nx * sy - ny * sx))
        if cal:
            H[m, flt.i_C + j] = lit * cos_j + aj              # Eq. 5.19 (+ albedo)
            a = flt.alpha[j]
            e = flt.eps[j]
            da = sunsensor.dnormal_dalpha(a, e)
            de = sunsensor.dnormal_deps(a, e)
            H[m, flt.i_alpha + j] = k * (da[0] * sx + da[1] * sy + da[2] * sz)   # Eq. 5.20
            H[m, flt.i_eps + j] = k * (de[0] * sx + de[1] * sy + de[2] * sz)     # Eq. 5.21 (correct)
        m += 1
    return m - r0


def measurement_model(flt, B_eci_uT, s_eci_unit, lit_fraction=1.0, albedo=None,
                      mag_uT=None, sun=None):
    # Predicted measurements and Jacobians at the current state, physical units
    # (for tests and ground tools; allocates). Returns
    # ``(h_mag (3,), H_mag (3 x n), h_sun (m,), H_sun (m x n), rows)`` where ``rows``
    # lists the diode index of each sun row (the lit ones). Jacobians are with
    # respect to the physical error state (dphi rad, beta rad/s, C, alpha rad,
    # eps rad, s, zeta rad, beta_B uT). ``h_mag`` is the predicted *raw* reading
    # in 'simultaneous' mode and the predicted body field otherwise.
    n = flt.n
    mg = mag_uT if mag_uT is not None else np.zeros(3)
    mag_rows(flt, mg, B_eci_uT)
    hm = flt._h[0:3].copy()
    Hm = flt._H[0:3, :].copy()
    sv = sun if sun is not None else np.zeros(flt.N)
    m = sun_rows(flt, sv, s_eci_unit, float(lit_fraction), albedo)
    hs = np.zeros(m)
    Hs = np.zeros((m, n))
    rows = []
    if m > 0:
        hs[:] = flt._h[0:m]
        Hs[:, :] = flt._H[0:m, :]
    # recover which diodes were used
    s = quat.rotate_inv(flt.q, s_eci_unit)
    for j in range(flt.N):
        c = flt.normals[j, 0] * s[0] + flt.normals[j, 1] * s[1] + flt.normals[j, 2] * s[2]
        if c > float(flt.cfg["dark_margin"]):
            rows.append(j)
    return hm, Hm, hs, Hs, rows
