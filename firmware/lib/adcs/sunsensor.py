# Coarse sun sensor: six photodiodes, their model, and the body-frame Sun vector.
#
# Flight code (CircuitPython + ulab 6.5.3). Conventions of boards/README.md:
#
# * diodes in the order +X, -X, +Y, -Y, +Z, -Z of the frame rotated +45 deg about
#   body Y (thesis section 5); nominal azimuth ``alpha = [0, pi, pi/2, -pi/2, 0, pi]``
#   and elevation ``eps = [-pi/4, pi/4, 0, 0, pi/4, -pi/4]``;
# * normal (thesis Eq. 5.16) ``n = [cos eps cos alpha, cos eps sin alpha, sin eps]``
#   in the body frame B;
# * signal normalised so that 1.0 is AM0 at normal incidence on a diode of C = 1.
#
# Diode model (thesis Eq. 5.15 with the clipping the reference code lacked,
# defect #6)::
#
#     I_j = C_j * (lit * max(0, n_j^T s_B) + a_j)
#
# with ``s_B`` the unit satellite->Sun vector in B, ``lit`` in [0, 1] the
# geometric illumination (0 in umbra) and ``a_j`` the Earth-albedo irradiance on
# diode j in units of AM0 (0 if not modelled).
#
# Albedo handling in :func:`sun_vector`: when ``albedo`` is given it is
# subtracted from every calibrated current before the fit (``I_j/C_j - a_j``),
# which removes the albedo bias to the accuracy of the albedo model (it must be
# evaluated at an attitude estimate, so at the very first TRIAD it is usually
# not available). Without it the fitted Sun vector is pulled toward the
# sunlit Earth by up to the albedo fraction (~0.1-0.3 AM0 at 400 km, i.e. up to
# ~10 deg); the MEKF does model it in its diode rows (see mekf.py).
import math

from ulab import numpy as np

N_DIODES = 6
PI = math.pi
# Nominal normals (boards/README.md): R_y(+45 deg) applied to +-x, +-y, +-z.
ALPHA_NOMINAL = (0.0, PI, 0.5 * PI, -0.5 * PI, 0.0, PI)
EPS_NOMINAL = (-0.25 * PI, 0.25 * PI, 0.0, 0.0, 0.25 * PI, -0.25 * PI)
# Opposite-face pairs (nominal normals are exact negatives of each other).
PAIRS = ((0, 1), (2, 3), (4, 5))

LIT_THRESHOLD = 0.05      # calibrated current above which a diode counts as lit
RESID_MAX = 0.15          # least-squares residual above which a lit diode is an outlier
NORM_MAX = 1.8            # |fit| above this: a diode is stuck high (1 + 2-3 sigma C error + albedo slack)
_DET_MIN = 1e-3           # det(N^T N) below this: lit normals are (near) coplanar


def nominal_alpha():
    return np.array(ALPHA_NOMINAL)


def nominal_eps():
    return np.array(EPS_NOMINAL)


def normals(alpha, eps, out=None):
    # Unit normals (thesis Eq. 5.16) as the rows of ``out`` (N x 3), body frame.
    #
    # ``alpha``, ``eps``: azimuth and elevation in rad (length N).
    n = len(alpha)
    if len(eps) != n:
        raise ValueError("normals: alpha and eps differ in length (%d, %d)" % (n, len(eps)))
    if out is None:
        out = np.zeros((n, 3))
    j = 0
    for a, e in zip(alpha, eps):         # (iterating an ndarray allocates nothing per element)
        ce = math.cos(e)
        out[j, :] = (ce * math.cos(a), ce * math.sin(a), math.sin(e))
        j += 1
    return out


def dnormal_dalpha(a, e):
    # d n / d alpha (thesis Eq. 5.20): ``[-cos e sin a, cos e cos a, 0]`` as a tuple.
    ce = math.cos(e)
    return (-ce * math.sin(a), ce * math.cos(a), 0.0)


def dnormal_deps(a, e):
    # d n / d eps (correct form of the garbled thesis Eq. 5.21): ``[-sin e cos a, -sin e sin a, cos e]``.
    se = math.sin(e)
    return (-se * math.cos(a), -se * math.sin(a), math.cos(e))


def predict_currents(s_body, C, nrm, lit=1.0, albedo=None, out=None):
    # Diode model ``I_j = C_j (lit max(0, n_j^T s_B) + a_j)`` (thesis Eq. 5.15, clipped).
    n = len(C)
    if out is None:
        out = np.zeros(n)
    sx = s_body[0]
    sy = s_body[1]
    sz = s_body[2]
    for j in range(n):
        c = nrm[j, 0] * sx + nrm[j, 1] * sy + nrm[j, 2] * sz
        if c < 0.0:
            c = 0.0
        c = lit * c
        if albedo is not None:
            c += albedo[j]
        out[j] = C[j] * c
    return out


def _solve3(a00, a01, a02, a11, a12, a22, b0, b1, b2):
    # symmetric 3x3 solve by Cramer's rule; returns None if (near) singular
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not (abs(det) > _DET_MIN):
        return None
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    k = 1.0 / det
    x0 = (c00 * b0 + c01 * b1 + c02 * b2) * k
    x1 = (c01 * b0 + c11 * b1 + c12 * b2) * k
    x2 = (c02 * b0 + c12 * b1 + c22 * b2) * k
    return x0, x1, x2


def _finish(x, out):
    if x is None:
        return None
    nn = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
    if not (nn > 1e-12) or nn != nn or nn > 1e30:
        return None
    k = 1.0 / math.sqrt(nn)
    out[0:3] = (x[0] * k, x[1] * k, x[2] * k)
    return out


def _cal(currents, C, albedo, j):
    # calibrated current of diode j: I~_j = I_j / C_j - a_j (a_j = 0 without an albedo term)
    v = currents[j] / C[j]
    if albedo is not None:
        v -= albedo[j]
    return v


def _lit_fit(currents, C, nrm, albedo, threshold, skip, mask=0):
    # normal equations of the lit diodes (excluding index ``skip`` and the
    # diodes whose bit is set in ``mask``): (A, b, k)
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    b0 = b1 = b2 = 0.0
    k = 0
    for j in range(len(currents)):
        if j == skip or (mask >> j) & 1:
            continue
        v = _cal(currents, C, albedo, j)
        if v > threshold:
            x, y, z = nrm[j]             # (a row unpacks without an allocation per element)
            a00 += x * x
            a01 += x * y
            a02 += x * z
            a11 += y * y
            a12 += y * z
            a22 += z * z
            b0 += x * v
            b1 += y * v
            b2 += z * v
            k += 1
    return (a00, a01, a02, a11, a12, a22, b0, b1, b2), k


def _worst_resid(currents, C, nrm, albedo, threshold, skip, x):
    # largest |I~_j - n_j^T x| over the lit diodes other than ``skip``
    w = 0.0
    for j in range(len(currents)):
        if j == skip:
            continue
        v = _cal(currents, C, albedo, j)
        if v > threshold:
            nx, ny, nz = nrm[j]
            r = abs(v - (nx * x[0] + ny * x[1] + nz * x[2]))
            if r > w:
                w = r
    return w


def sun_vector(currents, C, nrm, albedo=None, out=None, threshold=LIT_THRESHOLD,
               resid_max=RESID_MAX):
    # Unit Sun vector in B from the diode currents, or None.
    #
    # 1. Calibrate: ``I~_j = I_j / C_j - a_j`` (``a_j`` = albedo, 0 if None).
    # 2. If at least three diodes have ``I~_j > threshold`` and their normals are
    #    not coplanar: least squares ``s = (N^T N)^-1 N^T I~`` over the lit
    #    diodes (N = their normals), normalised.  Six diodes (three opposite
    #    pairs): at most one diode per pair is taken as lit, the choice in a pair
    #    with both above threshold being the one whose fit has |x| closest to 1
    #    (_sun_vector_pairs: the other reads albedo, or is stuck).  Other N: with
    #    four or more lit the fit is checked: if a residual ``|I~_j - n_j^T x|``
    #    exceeds ``resid_max`` each lit diode is left out in turn and the most
    #    self-consistent fit is kept (smallest own worst residual plus
    #    ``| |x| - 1 |``).
    # 3. Otherwise (one or two lit, e.g. the Sun along a diode normal) the
    #    opposite-face fallback: for each pair (+X/-X, +Y/-Y, +Z/-Z) the lit
    #    diode gives ``n^T s = I~`` and an unlit pair gives ``n_+^T s = 0``
    #    (the Sun is edge-on to that pair), i.e. the differences of opposite
    #    diodes; the 3x3 system is solved and normalised.
    # 4. None when no diode is lit (eclipse, or everything below threshold), on
    #    non-finite input, or when the system is degenerate.
    n = len(currents)
    if len(C) != n or nrm.shape[0] != n:
        raise ValueError("sun_vector: currents, C and normals differ in length")
    if out is None:
        out = np.zeros(3)
    for j in range(n):
        cj = C[j]
        ij = currents[j]
        if ij != ij or cj != cj or not (abs(cj) > 1e-6) or ij > 1e30 or ij < -1e30:
            return None
    if n == 6:
        return _sun_vector_pairs(currents, C, nrm, albedo, out, threshold)
    A, k = _lit_fit(currents, C, nrm, albedo, threshold, -1)
    if k == 0:
        return None
    if k >= 3:
        x = _solve3(A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8])
        if x is not None and k >= 4 and _worst_resid(currents, C, nrm, albedo, threshold, -1, x) > resid_max:
            # an outlier (stuck / shadowed diode): leave each lit diode out in turn and
            # keep the fit that is most self-consistent: its own worst residual plus
            # how far |s| is from 1 (calibrated currents of a unit Sun vector)
            best = None
            bs = 1e30
            for j in range(n):
                v = _cal(currents, C, albedo, j)
                if not (v > threshold):
                    continue
                A, k2 = _lit_fit(currents, C, nrm, albedo, threshold, j)
                if k2 < 3:
                    continue
                xj = _solve3(A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8])
                if xj is None:
                    continue
                score = (_worst_resid(currents, C, nrm, albedo, threshold, j, xj)
                         + abs(math.sqrt(xj[0] * xj[0] + xj[1] * xj[1] + xj[2] * xj[2]) - 1.0))
                if score < bs:
                    bs = score
                    best = xj
            if best is not None:
                x = best
        return _finish(x, out)
    return None


def _pair_fit(currents, C, nrm, albedo, threshold, mask):
    # (x, |x|, k) of the lit diodes not in ``mask`` (x None if < 3 or degenerate)
    A, k = _lit_fit(currents, C, nrm, albedo, threshold, -1, mask)
    if k < 3:
        return None, 0.0, k
    x = _solve3(A[0], A[1], A[2], A[3], A[4], A[5], A[6], A[7], A[8])
    if x is None:
        return None, 0.0, k
    return x, math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]), k


def _sun_vector_pairs(currents, C, nrm, albedo, out, threshold):
    # Six diodes in three opposite pairs (PAIRS). Opposite diodes cannot both
    # see the Sun: when both of a pair are above the threshold, the dimmer one
    # is reading Earth albedo (up to ~0.1-0.3 AM0 on an Earth-facing face, far
    # above the noise); letting it into the fit as "n^T s = I~" drags the
    # vector by tens of degrees.  So the brighter diode of each pair is used,
    # unless that fit is implausibly long (|x| > NORM_MAX: calibrated currents
    # of a unit vector, plus calibration and albedo slack), i.e. the brighter
    # one is stuck high: then every choice (at most 2^3) is tried and the one
    # with |x| closest to 1 kept.  Fewer than three pairs lit: the
    # opposite-face fallback below.
    nconf = 0
    conf = 0                                # bit i: pair i has both diodes above threshold
    dim = 0                                 # mask of the dimmer member of each such pair
    anylit = False
    for i in range(3):
        p = PAIRS[i]
        vp = _cal(currents, C, albedo, p[0])
        vm = _cal(currents, C, albedo, p[1])
        if vp > threshold or vm > threshold:
            anylit = True
        if vp > threshold and vm > threshold:
            conf |= 1 << i
            nconf += 1
            dim |= 1 << (p[1] if vp >= vm else p[0])
    if not anylit:
        return None
    best, nb, k = _pair_fit(currents, C, nrm, albedo, threshold, dim)
    if best is not None and nb > NORM_MAX and nconf > 0:
        bs = abs(nb - 1.0)
        for combo in range(1 << nconf):
            mask = 0
            c = 0
            for i in range(3):
                if (conf >> i) & 1:
                    p = PAIRS[i]
                    mask |= 1 << (p[1] if ((combo >> c) & 1) == 0 else p[0])
                    c += 1
            x, nx, k = _pair_fit(currents, C, nrm, albedo, threshold, mask)
            if x is not None and abs(nx - 1.0) < bs:
                bs = abs(nx - 1.0)
                best = x
    if best is not None:
        r = _finish(best, out)
        if r is not None:
            return r
    # opposite-face fallback (6 diodes in three opposite pairs)
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    b0 = b1 = b2 = 0.0
    for p in PAIRS:
        jp = p[0]
        jm = p[1]
        vp = _cal(currents, C, albedo, jp)
        vm = _cal(currents, C, albedo, jm)
        if vp >= vm:
            j = jp
            v = vp
        else:
            j = jm
            v = vm
        if v <= threshold:
            v = 0.0          # pair edge-on: n^T s ~ 0
        x = nrm[j, 0]
        y = nrm[j, 1]
        z = nrm[j, 2]
        a00 += x * x
        a01 += x * y
        a02 += x * z
        a11 += y * y
        a12 += y * z
        a22 += z * z
        b0 += x * v
        b1 += y * v
        b2 += z * v
    return _finish(_solve3(a00, a01, a02, a11, a12, a22, b0, b1, b2), out)
