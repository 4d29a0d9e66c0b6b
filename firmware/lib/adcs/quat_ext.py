# Quaternion matrices, maps and error metrics (thesis section 2.1) that the flight path does not
# call: L, R, G, H, skew, axis-angle and Cayley maps, log, attitude-error metrics, integrate.
# Split from adcs/quat.py so that the device does not compile or keep them (the flight path uses
# adcs.quat's Q, qmul, normalize, rotate, rotate_inv and exp_rv); ``adcs.quat.<name>`` still
# reaches them (adcs.quat imports this module on first use).  Conventions: adcs/quat.py.
import math

from ulab import numpy as np

from adcs.quat import _INF, _SMALL_ANGLE_RAD, _check_finite4, _check_len, _check_q, _vec, normalize

_RAD2DEG = 57.29577951308232


# H of Eq. 2.6: embeds a 3-vector as a pure quaternion. Read-only by convention.
H = np.array([[0.0, 0.0, 0.0],
              [1.0, 0.0, 0.0],
              [0.0, 1.0, 0.0],
              [0.0, 0.0, 1.0]])


def skew(v, out=None):
    # Cross-product matrix ``[v]x`` (3x3), so that ``[v]x w = v x w``.
    _check_len(v, 3, "v")
    if out is None:
        out = np.zeros((3, 3))
    x = v[0]
    y = v[1]
    z = v[2]
    out[0, 0] = 0.0
    out[0, 1] = -z
    out[0, 2] = y
    out[1, 0] = z
    out[1, 1] = 0.0
    out[1, 2] = -x
    out[2, 0] = -y
    out[2, 1] = x
    out[2, 2] = 0.0
    return out


def L(q, out=None):
    # Left-multiplication matrix of Eq. 2.3: ``L(p) q = p (x) q`` (4x4).
    _check_len(q, 4, "q")
    if out is None:
        out = np.zeros((4, 4))
    s = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    _check_finite4(s, x, y, z, "L")
    out[0, 0] = s
    out[0, 1] = -x
    out[0, 2] = -y
    out[0, 3] = -z
    out[1, 0] = x
    out[1, 1] = s
    out[1, 2] = -z
    out[1, 3] = y
    out[2, 0] = y
    out[2, 1] = z
    out[2, 2] = s
    out[2, 3] = -x
    out[3, 0] = z
    out[3, 1] = -y
    out[3, 2] = x
    out[3, 3] = s
    return out


def R(q, out=None):
    # Right-multiplication matrix of Eq. 2.4: ``R(q) p = p (x) q`` (4x4).
    _check_len(q, 4, "q")
    if out is None:
        out = np.zeros((4, 4))
    s = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    _check_finite4(s, x, y, z, "R")
    out[0, 0] = s
    out[0, 1] = -x
    out[0, 2] = -y
    out[0, 3] = -z
    out[1, 0] = x
    out[1, 1] = s
    out[1, 2] = z
    out[1, 3] = -y
    out[2, 0] = y
    out[2, 1] = -z
    out[2, 2] = s
    out[2, 3] = x
    out[3, 0] = z
    out[3, 1] = y
    out[3, 2] = -x
    out[3, 3] = s
    return out


def G(q, out=None):
    # Attitude Jacobian of Eq. 2.9, ``G(q) = L(q) H = [-q_v^T; q_s I + [q_v]x]`` (4x3).
    #
    # No factor 1/2 (as in the thesis). With the right-applied full-angle error
    # ``q (x) exp_rv(dphi)``, the quaternion derivative is ``0.5 * G(q)``;
    # ``G(q)^T q = 0`` and ``G(q)^T G(q) = |q|^2 I``.
    _check_len(q, 4, "q")
    if out is None:
        out = np.zeros((4, 3))
    s = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    _check_finite4(s, x, y, z, "G")
    out[0, 0] = -x
    out[0, 1] = -y
    out[0, 2] = -z
    out[1, 0] = s
    out[1, 1] = -z
    out[1, 2] = y
    out[2, 0] = z
    out[2, 1] = s
    out[2, 2] = -x
    out[3, 0] = -y
    out[3, 1] = x
    out[3, 2] = s
    return out


def from_axis_angle(axis, angle_rad, out=None):
    # ``[cos(a/2), sin(a/2) axis/|axis|]``: rotation by ``angle_rad`` about ``axis``.
    _check_len(axis, 3, "axis")
    x = axis[0]
    y = axis[1]
    z = axis[2]
    n2 = x * x + y * y + z * z
    if not (n2 > 0.0) or n2 == _INF:
        raise ValueError("from_axis_angle: axis is zero or non-finite")
    angle_rad = float(angle_rad)
    if angle_rad != angle_rad or angle_rad == _INF or angle_rad == -_INF:
        raise ValueError("from_axis_angle: angle_rad is non-finite")
    out = _vec(out, 4)
    half = 0.5 * angle_rad
    k = math.sin(half) / math.sqrt(n2)
    out[0] = math.cos(half)
    out[1] = k * x
    out[2] = k * y
    out[3] = k * z
    return out


def to_axis_angle(q, axis_out=None):
    # Inverse of :func:`from_axis_angle`: ``(axis, angle_rad)`` of the shortest rotation ``q``.
    #
    # ``axis`` is a unit 3-vector (written into ``axis_out`` if given), ``0 <= angle_rad <= pi``;
    # for the identity (angle 0) the axis is ``[1, 0, 0]``. ``q`` and ``-q`` give the same result.
    _check_len(q, 4, "q")
    axis_out = _vec(axis_out, 3)
    s = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    _check_q(s, x, y, z, "to_axis_angle")
    if s < 0.0:                        # double cover: the short way round
        s = -s
        x = -x
        y = -y
        z = -z
    vn = math.sqrt(x * x + y * y + z * z)
    if not (vn > 0.0):
        axis_out[0] = 1.0
        axis_out[1] = 0.0
        axis_out[2] = 0.0
        return axis_out, 0.0
    k = 1.0 / vn
    axis_out[0] = k * x
    axis_out[1] = k * y
    axis_out[2] = k * z
    return axis_out, 2.0 * math.atan2(vn, s)


def log_rv(q, out=None):
    # Full-angle rotation vector of ``q`` (rad), the shortest one (|angle| <= pi).
    #
    # Inverse of :func:`exp_rv`; ``q`` and ``-q`` give the same result.
    _check_len(q, 4, "q")
    out = _vec(out, 3)
    s = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    if s < 0.0:                        # double cover: pick the short way round
        s = -s
        x = -x
        y = -y
        z = -z
    vn = math.sqrt(x * x + y * y + z * z)
    if vn != vn or s != s:
        raise ValueError("log_rv: quaternion is non-finite")
    _check_q(s, x, y, z, "log_rv")
    if vn < _SMALL_ANGLE_RAD * s:
        r = vn / s                     # 2 atan(r)/vn = (2/s)(1 - r^2/3 + O(r^4))
        k = (2.0 / s) * (1.0 - r * r / 3.0)
    else:
        k = 2.0 * math.atan2(vn, s) / vn
    out[0] = k * x
    out[1] = k * y
    out[2] = k * z
    return out


def cayley(g, out=None):
    # Cayley map, Rodrigues parameters -> unit quaternion: ``[1, g] / sqrt(1 + |g|^2)``.
    _check_len(g, 3, "g")
    out = _vec(out, 4)
    a = g[0]
    b = g[1]
    c = g[2]
    n2 = 1.0 + a * a + b * b + c * c
    if n2 != n2 or n2 == _INF:
        raise ValueError("cayley: g is non-finite")
    k = 1.0 / math.sqrt(n2)
    out[0] = k
    out[1] = k * a
    out[2] = k * b
    out[3] = k * c
    return out


def inv_cayley(q, out=None):
    # Inverse Cayley map, unit quaternion -> Rodrigues parameters ``g = q_v / q_s``.
    #
    # ``|g| = tan(theta/2)``. ValueError at ``q_s == 0`` (a 180 deg rotation), where
    # ``g`` is unbounded.
    _check_len(q, 4, "q")
    s = q[0]
    if s == 0.0 or s != s:
        raise ValueError("inv_cayley: q_s is zero or NaN (180 deg rotation: g unbounded)")
    out = _vec(out, 3)
    k = 1.0 / s
    out[0] = k * q[1]
    out[1] = k * q[2]
    out[2] = k * q[3]
    return out


def _error_parts(q_est, q_true):
    # q_e = L(q_est)^T q_true = conj(q_est) (x) q_true: q_true = q_est (x) q_e (body-frame error)
    _check_len(q_est, 4, "q_est")
    _check_len(q_true, 4, "q_true")
    a = q_est[0]
    b = -q_est[1]
    c = -q_est[2]
    d = -q_est[3]
    e = q_true[0]
    f = q_true[1]
    g = q_true[2]
    h = q_true[3]
    _check_q(a, b, c, d, "attitude error (q_est)")
    _check_q(e, f, g, h, "attitude error (q_true)")
    s = a * e - b * f - c * g - d * h
    x = b * e + a * f - d * g + c * h
    y = c * e + d * f + a * g - b * h
    z = d * e - c * f + b * g + a * h
    return s, x, y, z


def error_cayley(q_est, q_true, out=None):
    # Rodrigues parameters ``g`` of the error ``q_e = L(q_est)^T q_true`` (``q_true = q_est (x) q_e``).
    #
    # ``|g| = tan(theta/2)`` with ``theta`` the error angle; ValueError at exactly 180 deg.
    s, x, y, z = _error_parts(q_est, q_true)
    if s == 0.0 or s != s:
        raise ValueError("error_cayley: error is 180 deg or NaN (g unbounded)")
    out = _vec(out, 3)
    k = 1.0 / s
    out[0] = k * x
    out[1] = k * y
    out[2] = k * z
    return out


def error_deg(q_est, q_true):
    # Attitude error angle in degrees, ``2 atan|g|`` of :func:`error_cayley` (exact, 0..180).
    #
    # This is the thesis's metric "norm of the Cayley map" converted exactly to an
    # angle (computed as ``2 atan2(|q_e,v|, |q_e,s|)``, defined everywhere).
    s, x, y, z = _error_parts(q_est, q_true)
    return _RAD2DEG * 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(s))


def cayley_norm_deg(q_est, q_true):
    # The thesis code's (HEAD) metric ``rad2deg(2 |g|)``; ~ :func:`error_deg` for small errors.
    #
    # It over-reads large errors (``2 tan(theta/2) > theta``); ``inf`` at 180 deg.
    s, x, y, z = _error_parts(q_est, q_true)
    s = abs(s)
    vn = math.sqrt(x * x + y * y + z * z)
    if s == 0.0:
        return _INF
    return _RAD2DEG * 2.0 * vn / s


def integrate(q, omega_rad_s, dt_s, out=None):
    # Propagate ``qdot = 1/2 L(q) H omega`` exactly for a constant body rate over ``dt_s``.
    #
    # ``q+ = q (x) exp_rv(omega * dt)``, renormalised. ``out`` may alias ``q``.
    _check_len(q, 4, "q")
    _check_len(omega_rad_s, 3, "omega_rad_s")
    out = _vec(out, 4)
    dt_s = float(dt_s)
    # exp of the rotation vector, inline (no temporary array)
    px = omega_rad_s[0] * dt_s
    py = omega_rad_s[1] * dt_s
    pz = omega_rad_s[2] * dt_s
    t2 = px * px + py * py + pz * pz
    if t2 != t2 or t2 == _INF:
        raise ValueError("integrate: omega_rad_s * dt_s is non-finite")
    t = math.sqrt(t2)
    if t < _SMALL_ANGLE_RAD:
        k = 0.5 - t2 / 48.0
    else:
        k = math.sin(0.5 * t) / t
    e = math.cos(0.5 * t)
    f = k * px
    g = k * py
    h = k * pz
    a = q[0]
    b = q[1]
    c = q[2]
    d = q[3]
    out[0] = a * e - b * f - c * g - d * h
    out[1] = b * e + a * f - d * g + c * h
    out[2] = c * e + d * f + a * g - b * h
    out[3] = d * e - c * f + b * g + a * h
    return normalize(out)
