# Unit quaternions after Jackson, Tracy & Manchester (thesis section 2.1).
#
# Convention (one statement, as in boards/README.md)
# --------------------------------------------------
# * Scalar first: ``q = [q_s, q_x, q_y, q_z]``, ``|q| = 1``.
# * ``q`` maps **body -> inertial**: ``v_N = Q(q) v_B`` (``Q(q)`` is the active
#   rotation matrix of Eq. 2.7; ``Q([cos 45deg, 0, 0, sin 45deg])`` is the +90 deg
#   rotation about z). Measurement models use ``v_B = Q(q)^T v_N``
#   (:func:`rotate_inv`).
# * Composition (Eq. 2.2): ``qmul(p, q) = L(p) q = R(q) p`` (Hamilton product).
#   ``Q(qmul(p, q)) = Q(p) Q(q)``.
# * Kinematics: ``qdot = 1/2 L(q) H omega_B`` (body rate), whose exact solution
#   for a constant rate is ``q(t) = q0 (x) exp_rv(omega_B t)`` (:func:`integrate`).
# * MEKF error state: a **full-angle** rotation vector ``dphi`` applied on the
#   **right** (body-frame error): ``q+ = q (x) exp_rv(dphi)``.
# * Attitude Jacobian :func:`G` is Eq. 2.9 **without** a factor 1/2:
#   ``G(q) = L(q) H``. For the right-multiplied full-angle error above,
#   ``d(q (x) exp_rv(dphi))/d dphi |_0 = 1/2 G(q)``. Callers who want the
#   derivative of the quaternion with respect to ``dphi`` must multiply by 0.5.
# * Cayley map (Rodrigues parameters): ``g = q_v / q_s``, ``|g| = tan(theta/2)``;
#   ``cayley(g) = [1, g] / sqrt(1 + |g|^2)``.
#
# Implementation notes (flight code): scalar ``math`` is used where a few scalar
# operations are cheaper than tiny ulab arrays; every hot function takes an
# ``out=`` array and does not allocate when it is given (``out`` may alias an
# input). Element reads of a ulab array give Python floats (30-bit on the
# SAMD51; about 6 significant digits, ample for unit quaternions).
#
# This module holds what the flight path calls (Q, qmul, conj, normalize, rotate, rotate_inv,
# exp_rv); the thesis's other quaternion maps (L, R, G, the Cayley and log maps, the error
# metrics) are not flight code here (the MEKF writes its Jacobians out, adcs/mekf_models.py).
import math

from ulab import numpy as np

_INF = float("inf")      # math.inf is not guaranteed on CircuitPython
_SMALL_ANGLE_RAD = 1e-3     # below this, series for sin(x/2)/x and atan(x)/x


def _check_len(a, n, name):
    if len(a) != n:
        raise ValueError("%s must have %d elements, got %d" % (name, n, len(a)))


def _check_q(s, x, y, z, fn):
    # ValueError unless [s, x, y, z] can be a rotation: not zero, no NaN/inf (cheap scalar test).
    n2 = s * s + x * x + y * y + z * z
    if not (n2 > 0.0) or n2 == _INF:      # also catches NaN
        raise ValueError("%s: quaternion is zero or non-finite" % fn)


def _check_finite4(s, x, y, z, fn):
    # ValueError if the quaternion [s, x, y, z] holds a NaN/inf (zero is a valid quaternion here).
    n2 = s * s + x * x + y * y + z * z
    if n2 != n2 or n2 == _INF:
        raise ValueError("%s: quaternion is non-finite" % fn)


def _vec(out, n):
    if out is None:
        return np.zeros(n)
    return out


def Q(q, out=None):
    # Rotation matrix of Eq. 2.7, ``Q(q) = H^T L(q) R(q)^T H`` (3x3), body -> inertial.
    #
    # Closed form ``(q_s^2 - |q_v|^2) I + 2 q_v q_v^T + 2 q_s [q_v]x``, identical to
    # Eq. 2.7 for any ``q`` (orthonormal only for a unit ``q``).
    _check_len(q, 4, "q")
    if out is None:
        out = np.zeros((3, 3))
    s = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    _check_q(s, x, y, z, "Q")
    ss = s * s
    xx = x * x
    yy = y * y
    zz = z * z
    xy = x * y
    xz = x * z
    yz = y * z
    sx = s * x
    sy = s * y
    sz = s * z
    out[0, 0] = ss + xx - yy - zz
    out[0, 1] = 2.0 * (xy - sz)
    out[0, 2] = 2.0 * (xz + sy)
    out[1, 0] = 2.0 * (xy + sz)
    out[1, 1] = ss - xx + yy - zz
    out[1, 2] = 2.0 * (yz - sx)
    out[2, 0] = 2.0 * (xz - sy)
    out[2, 1] = 2.0 * (yz + sx)
    out[2, 2] = ss - xx - yy + zz
    return out


def qmul(p, q, out=None):
    # Composition ``p (x) q = L(p) q`` (Eq. 2.2). ``out`` may alias ``p`` or ``q``.
    _check_len(p, 4, "p")
    _check_len(q, 4, "q")
    out = _vec(out, 4)
    a, b, c, d = p
    e, f, g, h = q
    _check_finite4(a, b, c, d, "qmul (p)")
    _check_finite4(e, f, g, h, "qmul (q)")
    out[0:4] = (a * e - b * f - c * g - d * h,
                b * e + a * f - d * g + c * h,
                c * e + d * f + a * g - b * h,
                d * e - c * f + b * g + a * h)
    return out


def conj(q, out=None):
    # Conjugate ``[q_s, -q_v]`` (the inverse of a unit quaternion).
    _check_len(q, 4, "q")
    _check_finite4(q[0], q[1], q[2], q[3], "conj")
    out = _vec(out, 4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


def normalize(q):
    # Scale ``q`` to unit norm **in place** and return it; ValueError if zero or non-finite.
    _check_len(q, 4, "q")
    s, x, y, z = q
    n2 = s * s + x * x + y * y + z * z
    if not (n2 > 0.0) or n2 == _INF:      # also catches NaN
        raise ValueError("normalize: quaternion norm is zero or non-finite")
    k = 1.0 / math.sqrt(n2)
    q[0:4] = (s * k, x * k, y * k, z * k)
    return q


def rotate(q, v, out=None):
    # ``v_N = Q(q) v_B`` (body -> inertial). ``out`` may alias ``v``.
    _check_len(q, 4, "q")
    _check_len(v, 3, "v")
    out = _vec(out, 3)
    s, x, y, z = q
    _check_q(s, x, y, z, "rotate")
    a, b, c = v
    ss = s * s
    xx = x * x
    yy = y * y
    zz = z * z
    xy = x * y
    xz = x * z
    yz = y * z
    sx = s * x
    sy = s * y
    sz = s * z
    out[0:3] = ((ss + xx - yy - zz) * a + 2.0 * ((xy - sz) * b + (xz + sy) * c),
                2.0 * ((xy + sz) * a + (yz - sx) * c) + (ss - xx + yy - zz) * b,
                2.0 * ((xz - sy) * a + (yz + sx) * b) + (ss - xx - yy + zz) * c)
    return out


def rotate_inv(q, v, out=None):
    # ``v_B = Q(q)^T v_N`` (inertial -> body). ``out`` may alias ``v``.
    _check_len(q, 4, "q")
    _check_len(v, 3, "v")
    out = _vec(out, 3)
    s, x, y, z = q
    _check_q(s, x, y, z, "rotate_inv")
    a, b, c = v
    ss = s * s
    xx = x * x
    yy = y * y
    zz = z * z
    xy = x * y
    xz = x * z
    yz = y * z
    sx = s * x
    sy = s * y
    sz = s * z
    out[0:3] = ((ss + xx - yy - zz) * a + 2.0 * ((xy + sz) * b + (xz - sy) * c),
                2.0 * ((xy - sz) * a + (yz + sx) * c) + (ss - xx + yy - zz) * b,
                2.0 * ((xz + sy) * a + (yz - sx) * b) + (ss - xx - yy + zz) * c)
    return out


def _exp_into(px, py, pz, out):
    # exp of a full-angle rotation vector: [cos(t/2), sin(t/2)/t * phi]
    t2 = px * px + py * py + pz * pz
    if t2 != t2 or t2 == _INF:
        raise ValueError("exp_rv: rotation vector is non-finite")
    t = math.sqrt(t2)
    if t < _SMALL_ANGLE_RAD:
        k = 0.5 - t2 / 48.0            # sin(t/2)/t = 1/2 - t^2/48 + O(t^4)
    else:
        k = math.sin(0.5 * t) / t
    out[0:4] = (math.cos(0.5 * t), k * px, k * py, k * pz)
    return out


def exp_rv(phi, out=None):
    # Quaternion of the full-angle rotation vector ``phi`` (rad): ``[cos(|phi|/2), sin(|phi|/2) phi/|phi|]``.
    _check_len(phi, 3, "phi")
    out = _vec(out, 4)
    px, py, pz = phi
    return _exp_into(px, py, pz, out)
