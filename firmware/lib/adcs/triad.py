# TRIAD attitude from two vector pairs (Black 1964; Shuster & Oh 1981).
#
# Flight code (CircuitPython + ulab). Used by the MEKF for its (re)initialisation
# (thesis section 5 / reference code: primary = diode Sun vector, secondary =
# magnetometer; references = on-board Sun direction and IGRF field).
#
# Convention (boards/README.md): the returned quaternion is scalar first and maps
# **body -> inertial**, ``v_N = Q(q) v_B``.
import math

from ulab import numpy as np

_MIN_SIN = 1e-3      # |b1 x b2| / (|b1||b2|) below this: vectors (anti)parallel, no attitude


def _triad_frame(v1, v2):
    # orthonormal triad t1 = v1/|v1|, t2 = (v1 x v2)/|v1 x v2|, t3 = t1 x t2 (tuples)
    x1 = v1[0]
    y1 = v1[1]
    z1 = v1[2]
    x2 = v2[0]
    y2 = v2[1]
    z2 = v2[2]
    n1 = math.sqrt(x1 * x1 + y1 * y1 + z1 * z1)
    n2 = math.sqrt(x2 * x2 + y2 * y2 + z2 * z2)
    if not (n1 > 0.0) or not (n2 > 0.0) or n1 > 1e30 or n2 > 1e30:
        return None
    x1 /= n1
    y1 /= n1
    z1 /= n1
    x2 /= n2
    y2 /= n2
    z2 /= n2
    cx = y1 * z2 - z1 * y2
    cy = z1 * x2 - x1 * z2
    cz = x1 * y2 - y1 * x2
    nc = math.sqrt(cx * cx + cy * cy + cz * cz)
    if not (nc > _MIN_SIN):
        return None
    cx /= nc
    cy /= nc
    cz /= nc
    dx = y1 * cz - z1 * cy
    dy = z1 * cx - x1 * cz
    dz = x1 * cy - y1 * cx
    return ((x1, y1, z1), (cx, cy, cz), (dx, dy, dz))


def dcm_to_quat(M, out=None):
    # Unit quaternion (scalar first) of the rotation matrix ``M`` with ``v' = M v`` (Shepperd).
    if out is None:
        out = np.zeros(4)
    m00 = M[0][0]
    m11 = M[1][1]
    m22 = M[2][2]
    tr = m00 + m11 + m22
    # pick the largest of 4 q_s^2, 4 q_x^2, 4 q_y^2, 4 q_z^2 for accuracy
    if tr >= m00 and tr >= m11 and tr >= m22:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w = 0.25 * s
        x = (M[2][1] - M[1][2]) / s
        y = (M[0][2] - M[2][0]) / s
        z = (M[1][0] - M[0][1]) / s
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        w = (M[2][1] - M[1][2]) / s
        x = 0.25 * s
        y = (M[0][1] + M[1][0]) / s
        z = (M[0][2] + M[2][0]) / s
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        w = (M[0][2] - M[2][0]) / s
        x = (M[0][1] + M[1][0]) / s
        y = 0.25 * s
        z = (M[1][2] + M[2][1]) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        w = (M[1][0] - M[0][1]) / s
        x = (M[0][2] + M[2][0]) / s
        y = (M[1][2] + M[2][1]) / s
        z = 0.25 * s
    if w < 0.0:
        w = -w
        x = -x
        y = -y
        z = -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    out[0] = w / n
    out[1] = x / n
    out[2] = y / n
    out[3] = z / n
    return out


def triad(b1_body, b2_body, r1_ref, r2_ref, out=None):
    # Quaternion body -> inertial from two body vectors and their inertial references.
    #
    # ``b1``/``r1`` is the primary pair (matched exactly in direction), ``b2``/``r2``
    # the secondary (only its component normal to the primary is used). The
    # vectors need not be unit. Returns ``out`` (4,) or None when either pair is
    # (anti)parallel, zero or non-finite.
    #
    # ``Q(q) = [r1 r2 r3] [b1 b2 b3]^T`` with the TRIAD frames ``t1 = v1``,
    # ``t2 = v1 x v2 / |.|``, ``t3 = t1 x t2``.
    fb = _triad_frame(b1_body, b2_body)
    fr = _triad_frame(r1_ref, r2_ref)
    if fb is None or fr is None:
        return None
    M = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    for i in range(3):
        for j in range(3):
            M[i][j] = fr[0][i] * fb[0][j] + fr[1][i] * fb[1][j] + fr[2][i] * fb[2][j]
    return dcm_to_quat(M, out)
