# Magnetorquer-only attitude pointing (the thesis has no pointing controller: thesis-reference-code.md
# §4.4, defect #8).  A PD law on the attitude error, realised by the coils through the projection of
# the desired torque onto the plane perpendicular to B (Lovera & Astolfi 2004 style):
#
#   tau_des = -J (kp e + kd (omega - omega_t))          (PD, gains as natural frequency / damping)
#   m       = (B x tau_des) / |B|^2   ->   tau = m x B = (I - b b^T) tau_des
#
# Magnetic control is underactuated at every instant (no torque along B); the attitude becomes
# controllable only through the rotation of B over the orbit, so the bandwidth must stay of the order
# of the orbital rate.  Measured on a 1U (J ~ 2e-3 kg m^2, 0.1 A m^2, tilted-dipole field, gravity
# gradient, perfect knowledge; tests/firmware/test_pointing.py): from a random attitude, median
# error per orbit 123, 57, 8.7, 2.4, 0.2 deg; but an uncompensated residual dipole of 3e-5 A m^2
# leaves 15-20 deg and 1e-4 A m^2 prevents convergence (the PD torque is only ~2e-9 N m per rad).
# Hence SpinPointing below: a major-axis spin (5.7 deg/s) whose momentum is steered to the target
# direction (e.g. the Sun) holds ~3 deg (median) against a 2e-3 A m^2 residual dipole.
#
# Conventions (boards/README.md): q scalar first, body -> inertial (v_N = Q(q) v_B); omega body rad/s;
# B body uT; m body A m^2.  e = 2 sign(dq_s) dq_v with dq = conj(q_t) (x) q (body relative to target,
# ~ rotation vector in rad for small errors).
# Flight code: CircuitPython + ulab only; command() allocates nothing.

import math

_UT_TO_T = 1.0e-6


def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    # Hamilton product a (x) b, scalar first (thesis Eq. 2.2, L(a) b).
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2,
            a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3,
            a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1)


def _rot_t(s, x, y, z, v0, v1, v2):
    # Q(q)^T v for unit q = [s, x, y, z] (rotation by the conjugate).
    x, y, z = -x, -y, -z
    # t = 2 u x v; v' = v + s t + u x t
    t0 = 2.0 * (y * v2 - z * v1)
    t1 = 2.0 * (z * v0 - x * v2)
    t2 = 2.0 * (x * v1 - y * v0)
    return (v0 + s * t0 + (y * t2 - z * t1),
            v1 + s * t1 + (z * t0 - x * t2),
            v2 + s * t2 + (x * t1 - y * t0))


def nadir_target(r_N_km, v_N_km_s, q_out, omega_out):
    # Nadir-pointing target (thesis-free helper): body +Z to nadir (-r), body -Y along the orbit
    # normal h = r x v, body +X ~ along velocity.  q_out[0:4] = target quaternion (body -> inertial),
    # omega_out[0:3] = target angular velocity in the target frame, [0, -|h|/|r|^2, 0] rad/s.
    # Returns False for a degenerate state (r = 0 or r parallel to v).
    rx, ry, rz = r_N_km[0], r_N_km[1], r_N_km[2]
    vx, vy, vz = v_N_km_s[0], v_N_km_s[1], v_N_km_s[2]
    rn = math.sqrt(rx * rx + ry * ry + rz * rz)
    hx, hy, hz = ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    if not (rn > 0.0 and hn > 0.0) or not (math.isfinite(rn) and math.isfinite(hn)):
        return False
    z0, z1, z2 = -rx / rn, -ry / rn, -rz / rn
    y0, y1, y2 = -hx / hn, -hy / hn, -hz / hn
    x0, x1, x2 = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0
    # DCM columns = body axes in N; quaternion from the DCM (Shepperd's method)
    _dcm_to_q(x0, y0, z0, x1, y1, z1, x2, y2, z2, q_out)
    omega_out[0] = 0.0
    omega_out[1] = -hn / (rn * rn)
    omega_out[2] = 0.0
    return True


def _dcm_to_q(m00, m01, m02, m10, m11, m12, m20, m21, m22, q_out):
    tr = m00 + m11 + m22
    if tr > m00 and tr > m11 and tr > m22:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    sign = 1.0 if q[0] >= 0.0 else -1.0
    for i in range(4):
        q_out[i] = sign * q[i]


class MagPointing:
    # MagPointing(inertia_diag, m_max_Am2, omega_n_rad_s=1e-3, zeta=2.0, min_field_uT=1.0)
    #
    # inertia_diag: 3 principal inertias (kg m^2; the PD is scaled by them).  m_max_Am2: scalar or 3
    # per-axis coil limits; saturation scales the whole dipole (direction kept).
    # command(q, omega, B_uT, q_target, omega_target, out) -> bool   (3-axis, target quaternion)
    # command_direction(omega, B_uT, axis_B, dir_B, out) -> bool      (point a body axis, e.g. at the Sun;
    #     rotation about the axis is left free and only damped)
    # Attributes after a call: error_rad (angle to target), saturated.
    # Defaults (omega_n ~ 0.9 n at 400 km, zeta 2) come from a sweep on a 1U: higher bandwidths
    # (omega_n >= 2e-3 or zeta >= 5) did not converge; the law tolerates very little disturbance.

    def __init__(self, inertia_diag, m_max_Am2, omega_n_rad_s=1.0e-3, zeta=2.0, min_field_uT=1.0,
                 residual_dipole_Am2=None):
        J = [float(inertia_diag[i]) for i in range(3)]
        for v in J:
            if not (v > 0.0) or not math.isfinite(v):
                raise ValueError("MagPointing: inertia_diag must be 3 positive values (kg m^2)")
        try:
            mm = [float(m_max_Am2[i]) for i in range(3)]
        except TypeError:
            mm = [float(m_max_Am2)] * 3
        for v in mm:
            if not (v > 0.0) or not math.isfinite(v):
                raise ValueError("MagPointing: m_max_Am2 must be positive (A m^2)")
        if not (omega_n_rad_s > 0.0 and zeta > 0.0):
            raise ValueError("MagPointing: omega_n_rad_s and zeta must be positive")
        self.J = J
        self.m_max = mm
        self.kp = omega_n_rad_s * omega_n_rad_s
        self.kd = 2.0 * zeta * omega_n_rad_s
        self.min_field_uT = min_field_uT
        self.m_res = (0.0, 0.0, 0.0)
        if residual_dipole_Am2 is not None:
            self.set_residual_dipole(residual_dipole_Am2)
        self.error_rad = 0.0
        self.saturated = False
        self.n_invalid = 0

    def set_residual_dipole(self, m_res_Am2):
        # Feed-forward compensation of a known (estimated) body-fixed residual dipole: the coils
        # are commanded m_PD - m_res.  This law tolerates very little uncompensated dipole.
        v = (float(m_res_Am2[0]), float(m_res_Am2[1]), float(m_res_Am2[2]))
        for x in v:
            if not math.isfinite(x):
                raise ValueError("MagPointing: residual dipole must be finite (A m^2)")
        self.m_res = v

    def _zero(self, out):
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        self.saturated = False
        self.n_invalid += 1
        return False

    def _dipole(self, tx, ty, tz, B_uT, out):
        # m = (B x tau) / |B|^2 (tau N m, B uT -> m A m^2), scaled to the coil limits.
        bx, by, bz = B_uT[0], B_uT[1], B_uT[2]
        b2 = bx * bx + by * by + bz * bz
        if not math.isfinite(b2) or b2 < self.min_field_uT * self.min_field_uT:
            return self._zero(out)
        f = 1.0 / (b2 * _UT_TO_T)
        mr = self.m_res
        mx = f * (by * tz - bz * ty) - mr[0]
        my = f * (bz * tx - bx * tz) - mr[1]
        mz = f * (bx * ty - by * tx) - mr[2]
        if not (math.isfinite(mx) and math.isfinite(my) and math.isfinite(mz)):
            return self._zero(out)
        s = 1.0
        mm = self.m_max
        for v, lim in ((mx, mm[0]), (my, mm[1]), (mz, mm[2])):
            a = abs(v)
            if a * s > lim:
                s = lim / a
        self.saturated = s < 1.0
        out[0] = mx * s
        out[1] = my * s
        out[2] = mz * s
        return True

    def command(self, q, omega_rad_s, B_uT, q_target, omega_target_rad_s, out):
        # 3-axis PD to q_target (body -> inertial) with target rate omega_target (target frame).
        ts, tx, ty, tz = q_target[0], q_target[1], q_target[2], q_target[3]
        ds, dx, dy, dz = _qmul(ts, -tx, -ty, -tz, q[0], q[1], q[2], q[3])
        dn = math.sqrt(ds * ds + dx * dx + dy * dy + dz * dz)
        if not (dn > 0.0) or not math.isfinite(dn):
            return self._zero(out)
        ds, dx, dy, dz = ds / dn, dx / dn, dy / dn, dz / dn
        if ds < 0.0:  # shortest rotation
            ds, dx, dy, dz = -ds, -dx, -dy, -dz
        self.error_rad = 2.0 * math.atan2(math.sqrt(dx * dx + dy * dy + dz * dz), ds)
        ex, ey, ez = 2.0 * dx, 2.0 * dy, 2.0 * dz
        # target rate in the body frame: Q(dq)^T omega_t
        wtx, wty, wtz = _rot_t(ds, dx, dy, dz, omega_target_rad_s[0], omega_target_rad_s[1],
                               omega_target_rad_s[2])
        wx, wy, wz = omega_rad_s[0] - wtx, omega_rad_s[1] - wty, omega_rad_s[2] - wtz
        if not (math.isfinite(wx) and math.isfinite(wy) and math.isfinite(wz)):
            return self._zero(out)
        J, kp, kd = self.J, self.kp, self.kd
        return self._dipole(-J[0] * (kp * ex + kd * wx), -J[1] * (kp * ey + kd * wy),
                            -J[2] * (kp * ez + kd * wz), B_uT, out)

    def command_direction(self, omega_rad_s, B_uT, axis_B, dir_B, out):
        # Point the unit body axis axis_B at the body-frame direction dir_B (e.g. the Sun vector):
        # tau_des = J (kp (a x d) - kd omega).
        a0, a1, a2 = axis_B[0], axis_B[1], axis_B[2]
        d0, d1, d2 = dir_B[0], dir_B[1], dir_B[2]
        dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        an = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if not (dn > 0.0 and an > 0.0) or not (math.isfinite(dn) and math.isfinite(an)):
            return self._zero(out)
        a0, a1, a2 = a0 / an, a1 / an, a2 / an
        d0, d1, d2 = d0 / dn, d1 / dn, d2 / dn
        cx, cy, cz = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0
        c = a0 * d0 + a1 * d1 + a2 * d2
        sn = math.sqrt(cx * cx + cy * cy + cz * cz)
        self.error_rad = math.atan2(sn, c)
        if c < 0.0 and sn > 0.0:  # beyond 90 deg: full-strength rotation about the same axis
            cx, cy, cz = cx / sn, cy / sn, cz / sn
        w0, w1, w2 = omega_rad_s[0], omega_rad_s[1], omega_rad_s[2]
        if not (math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2)):
            return self._zero(out)
        if sn == 0.0 and c < 0.0:  # exactly opposite: any perpendicular axis
            cx, cy, cz = (a2, 0.0, -a0) if abs(a1) > 0.9 else (-a1, a0, 0.0)
        J, kp, kd = self.J, self.kp, self.kd
        return self._dipole(J[0] * (kp * cx - kd * w0), J[1] * (kp * cy - kd * w1),
                            J[2] * (kp * cz - kd * w2), B_uT, out)


class SpinPointing:
    # Spin-stabilised direction pointing (e.g. a Sun-pointing, power-positive safe attitude) with
    # magnetorquers only.  The body spins about the axis `spin_axis` (default: the major principal
    # axis, which is passively stable) at `spin_rate_rad_s`, and the angular momentum is steered to the
    # target direction (inertially fixed, given in the body frame each call, e.g. the estimated Sun
    # vector):
    #
    #     h = J omega,  h_d = J_a w_s d_B  (body),
    #     tau_des = -k_h (h - h_d) - k_nut J (omega - (omega . a) a)     (momentum error + nutation damping)
    #     m = (B x tau_des) / |B|^2,  scaled to the coil limits.
    #
    # The momentum loop is an integrator in the inertial frame whose torque is only lost along B (which
    # rotates over the orbit); the spin gives gyroscopic stiffness and averages body-fixed disturbances
    # such as a residual dipole.  command(omega, B_uT, dir_B, out) -> bool; error_rad = angle(a, d).

    def __init__(self, inertia_diag, m_max_Am2, spin_axis=None, spin_rate_rad_s=0.1, k_h=0.01,
                 k_nut=0.01, min_field_uT=1.0, residual_dipole_Am2=None):
        J = [float(inertia_diag[i]) for i in range(3)]
        for v in J:
            if not (v > 0.0) or not math.isfinite(v):
                raise ValueError("SpinPointing: inertia_diag must be 3 positive values (kg m^2)")
        if spin_axis is None:
            i = 0
            for k in (1, 2):
                if J[k] > J[i]:
                    i = k
            a = [0.0, 0.0, 0.0]
            a[i] = 1.0
        else:
            a = [float(spin_axis[i]) for i in range(3)]
            an = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
            if not an > 0.0:
                raise ValueError("SpinPointing: spin_axis must be a non-zero 3-vector")
            a = [a[0] / an, a[1] / an, a[2] / an]
        if not (k_h > 0.0 and k_nut >= 0.0 and spin_rate_rad_s > 0.0):
            raise ValueError("SpinPointing: k_h, spin_rate_rad_s must be positive and k_nut >= 0")
        self.J = J
        self.axis = a
        self.h0 = (J[0] * a[0] * a[0] + J[1] * a[1] * a[1] + J[2] * a[2] * a[2]) * spin_rate_rad_s
        self.k_h = k_h
        self.k_nut = k_nut
        self._pd = MagPointing(J, m_max_Am2, min_field_uT=min_field_uT,
                               residual_dipole_Am2=residual_dipole_Am2)
        self.error_rad = 0.0
        self.saturated = False
        self.n_invalid = 0

    def command(self, omega_rad_s, B_uT, dir_B, out):
        d0, d1, d2 = dir_B[0], dir_B[1], dir_B[2]
        dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        w0, w1, w2 = omega_rad_s[0], omega_rad_s[1], omega_rad_s[2]
        if not (dn > 0.0) or not (math.isfinite(dn) and math.isfinite(w0) and math.isfinite(w1)
                                  and math.isfinite(w2)):
            self.n_invalid += 1
            return self._pd._zero(out)
        d0, d1, d2 = d0 / dn, d1 / dn, d2 / dn
        a, J, h0 = self.axis, self.J, self.h0
        c = a[0] * d0 + a[1] * d1 + a[2] * d2
        self.error_rad = math.acos(max(-1.0, min(1.0, c)))
        wa = w0 * a[0] + w1 * a[1] + w2 * a[2]
        kh, kn = self.k_h, self.k_nut
        tx = -kh * (J[0] * w0 - h0 * d0) - kn * J[0] * (w0 - wa * a[0])
        ty = -kh * (J[1] * w1 - h0 * d1) - kn * J[1] * (w1 - wa * a[1])
        tz = -kh * (J[2] * w2 - h0 * d2) - kn * J[2] * (w2 - wa * a[2])
        ok = self._pd._dipole(tx, ty, tz, B_uT, out)
        self.saturated = self._pd.saturated
        return ok
