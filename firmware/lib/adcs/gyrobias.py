# Attitude-free gyro-bias estimate from the calibrated magnetometer, for the start of the MEKF.
#
# In the body frame the field direction b^ turns as db^/dt = b^ x w (the inertial field turns
# ~0.1 deg/s along the orbit; neglected), and the gyro reads g = w + beta, so
#     b^ x beta = b^ x g - db^/dt = y.
# Least squares over consecutive samples (b^ and g at the midpoint of each pair):
#     (sum [b^]x^T [b^]x) beta = sum [b^]x^T y,   [b^]x^T [b^]x = I - b^ b^T,  [b^]x^T y = y x b^.
# The component of beta along b^ is seen only as b^ turns in the body frame; solve() refuses
# until the normal matrix is well conditioned.  Plain floats: no heap beyond the object.
import math


class GyroBias:
    def __init__(self):
        self.reset()

    def reset(self):
        self.a = [0.0] * 9          # A (xx, xy, xz, yy, yz, zz), r (x, y, z)
        self.n = 0
        self.prev = None

    def add(self, bx, by, bz, gx, gy, gz, t_ns):
        # One sample: unit field direction b^ (body), gyro g (rad/s), time (int ns).
        p = self.prev
        self.prev = (bx, by, bz, gx, gy, gz, t_ns)
        if p is None or t_ns <= p[6]:
            return
        dt = (t_ns - p[6]) / 1e9
        cx, cy, cz = bx + p[0], by + p[1], bz + p[2]
        cn = math.sqrt(cx * cx + cy * cy + cz * cz)
        if not (cn > 1.0):
            return
        cx, cy, cz = cx / cn, cy / cn, cz / cn
        mx, my, mz = 0.5 * (gx + p[3]), 0.5 * (gy + p[4]), 0.5 * (gz + p[5])
        yx = cy * mz - cz * my - (bx - p[0]) / dt
        yy = cz * mx - cx * mz - (by - p[1]) / dt
        yz = cx * my - cy * mx - (bz - p[2]) / dt
        a = self.a
        a[0] += 1.0 - cx * cx
        a[1] -= cx * cy
        a[2] -= cx * cz
        a[3] += 1.0 - cy * cy
        a[4] -= cy * cz
        a[5] += 1.0 - cz * cz
        a[6] += yy * cz - yz * cy
        a[7] += yz * cx - yx * cz
        a[8] += yx * cy - yy * cx
        self.n += 1

    def solve(self, min_n=10, min_det=1e-3):
        # beta (rad/s, tuple) or None: fewer than min_n pairs, or det(A) < min_det n^3
        # (the field has not turned enough in the body frame).  3x3 by cofactors.
        a = self.a
        n = float(self.n)
        c00 = a[3] * a[5] - a[4] * a[4]
        c01 = a[2] * a[4] - a[1] * a[5]
        c02 = a[1] * a[4] - a[2] * a[3]
        det = a[0] * c00 + a[1] * c01 + a[2] * c02
        if n < min_n or not (det > min_det * n * n * n):
            return None
        c11 = a[0] * a[5] - a[2] * a[2]
        c12 = a[1] * a[2] - a[0] * a[4]
        c22 = a[0] * a[3] - a[1] * a[1]
        r0, r1, r2 = a[6], a[7], a[8]
        return ((c00 * r0 + c01 * r1 + c02 * r2) / det,
                (c01 * r0 + c11 * r1 + c12 * r2) / det,
                (c02 * r0 + c12 * r1 + c22 * r2) / det)
