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
# Hence SpinPointing below: a spin (5.7 deg/s) about the pointing axis whose momentum is steered to
# the target direction (the Sun); in the mission simulator (README, "Sun pointing, spin-stabilised")
# it holds ~1 deg mean, ~2 deg p95 in sunlight against residual dipoles up to 2e-3 A m^2 per axis.
#
# Conventions (boards/README.md): q scalar first, body -> inertial (v_N = Q(q) v_B); omega body rad/s;
# B body uT; m body A m^2.  e = 2 sign(dq_s) dq_v with dq = conj(q_t) (x) q (body relative to target,
# ~ rotation vector in rad for small errors).
# Flight code: CircuitPython + ulab only; command() allocates nothing.

import math

from adcs.deadband import Deadband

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
    # Spin-stabilised Sun pointing with magnetorquers only: a hybrid Lyapunov law after Fisch &
    # Manchester (RoboticExplorationLab/Sun_Pointing_Lyapunov; anchors.md).  The body spins about
    # its pointing axis a (unit, body) at w_s, and the angular momentum h = J omega is turned so
    # that a goes to the Sun s.  Two stages with hysteresis (h_s = w_s J a, the momentum of the
    # pure spin about a; V1 = |h - h_s| / |h_s|):
    #
    #   stage 1 (spin-up, entered when V1 > enter (0.5), left when V1 < leave (0.15); no attitude):
    #     tau = -k_spin (h - h_s) + omega x h
    #   stage 2 (Sun, V2 = angle(h, J s)):
    #     tau = k_sun |h| e_s - k_nut J (omega_perp - W_perp) - k_hold ((h - h_s).a) a + omega x h
    #     e_s = u - (u.h^) h^ with u = J s / |J s| (|e_s| = sin V2; unit length beyond 90 deg) turns
    #     h toward the momentum of a spin about a = s at k_sun sin V2 rad/s.
    #     W = k_sun (h^ x e_s) is the rate at which that turns h^; the nutation damping acts on the
    #     body rate across a relative to W, so that a follows the turning h.  (Damping all of
    #     omega_perp opposed the turn itself with k_nut J_t W, a torque across the steering of
    #     k_nut J_t / |h| = 0.56 of it for the 1U: h spiralled round the Sun; measured in the mission
    #     simulator, 2026-12-17.)
    #     The spin-rate hold k_hold = k_sun / 10 is weak on purpose: realised only across B, a torque
    #     along a leaks -(b.a) b across it, which pushes h off the Sun by about
    #     (k_hold / k_sun) (dw / w_s) / 2 rad (b and a are both nearly fixed in inertial space); at
    #     k_hold = k_spin = 0.05 that leak held the error at 8 deg (design sweep) and the stage-1
    #     fall-backs it needed moved h by tens of degrees in the mission simulator.  k_hold only
    #     keeps the slow drift of the spin (the steering's own leak along a) away from ``enter``.
    # omega x h cancels the gyroscopic torque (J omega' = tau - omega x J omega), so that a spin
    # about an axis that is not quite principal (the 1U's products of inertia tilt its minor axis
    # ~6 deg from +Z) stays about a; the full inertia (products too) comes from the config.
    # Stage 1 fixes the sign of the spin before the Sun stage turns h (the single linear law
    # h -> |h_s| s has a second equilibrium, spinning backwards with a away from the Sun).
    # Without attitude (sun_B None: eclipse with a large attitude sigma) the stage runs without
    # its Sun term; the momentum then stays where it is in inertial space.  The spin averages
    # body-fixed disturbances (a residual dipole's component across a); what is left,
    # m_res,a (a x B), is held off by k_sun.
    #
    # Dipole: m = (B x tau) / |B|^2 (tau = m x B = tau perpendicular to B), scaled so every axis
    # is within its limit (direction kept), then through the dead-band modulator (adcs.deadband:
    # with deadband_Am2 > 0 a vector sigma-delta carried in inertial space, so the dipole averaged
    # over a few cycles is the commanded one instead of nothing below the DRV8830's VSET 6).
    #
    # SpinPointing(inertia_diag, m_max_Am2, spin_axis, spin_rate_rad_s, ..., products=(Jxy, Jxz, Jyz),
    #              cycle_s=1.0)
    # command(omega, B_uT, sun_B, out) -> bool (sun_B None: spin only).  Records: error_rad
    # (angle(a, s), NaN without sun_B), nutation_rad (angle(a, omega)), stage (1, 2), saturated.
    # Allocation-free (floats and preallocated lists).

    def __init__(self, inertia_diag, m_max_Am2, spin_axis=None, spin_rate_rad_s=0.1, k_sun=0.05,
                 k_nut=0.05, k_spin=0.05, deadband_Am2=0.0, leak=0.95, min_field_uT=1.0, enter=0.5,
                 leave=0.15, products=None, cycle_s=1.0, k_hold=None):
        J = [float(inertia_diag[i]) for i in range(3)]
        for v in J:
            if not (v > 0.0) or not math.isfinite(v):
                raise ValueError("SpinPointing: inertia_diag must be 3 positive values (kg m^2)")
        P = [0.0, 0.0, 0.0] if products is None else [float(products[i]) for i in range(3)]
        for v in P:
            if not math.isfinite(v) or abs(v) * 2.0 > min(J):
                raise ValueError("SpinPointing: products of inertia must be finite and below half the smallest "
                                 "principal value (kg m^2)")
        try:
            mm = [float(m_max_Am2[i]) for i in range(3)]
        except TypeError:
            mm = [float(m_max_Am2)] * 3
        for v in mm:
            if not (v > 0.0) or not math.isfinite(v):
                raise ValueError("SpinPointing: m_max_Am2 must be positive (A m^2)")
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
            if not (an > 0.0) or not math.isfinite(an):
                raise ValueError("SpinPointing: spin_axis must be a non-zero 3-vector")
            a = [a[0] / an, a[1] / an, a[2] / an]
        if not (spin_rate_rad_s > 0.0 and k_sun > 0.0 and k_nut >= 0.0 and k_spin > 0.0):
            raise ValueError("SpinPointing: spin_rate_rad_s, k_sun, k_spin must be positive and k_nut >= 0")
        if not (0.0 <= deadband_Am2 < min(mm)) or not (0.0 <= leak <= 1.0) or not (0.0 < leave < enter):
            raise ValueError("SpinPointing: need 0 <= deadband_Am2 < m_max, 0 <= leak <= 1, 0 < leave < enter")
        if not (0.0 < cycle_s <= 60.0):
            raise ValueError("SpinPointing: cycle_s must be in (0, 60] s")
        k_hold = 0.1 * float(k_sun) if k_hold is None else float(k_hold)
        if not (k_hold >= 0.0) or not math.isfinite(k_hold):
            raise ValueError("SpinPointing: k_hold must be >= 0")
        self.J = J
        self.P = P
        self.axis = a
        self.m_max = mm
        self.w_s = float(spin_rate_rad_s)
        ja = self._Jv(a[0], a[1], a[2])
        self.Ja = ja                                            # J a (kg m^2)
        self.h0 = self.w_s * math.sqrt(ja[0] * ja[0] + ja[1] * ja[1] + ja[2] * ja[2])
        self.k_sun = float(k_sun)
        self.k_nut = float(k_nut)
        self.k_spin = float(k_spin)
        self.k_hold = k_hold
        self.dt = float(cycle_s)
        self._mod = Deadband(deadband_Am2, mm, leak, cycle_s)     # the dead band (adcs.deadband)
        self.min_b2 = min_field_uT * min_field_uT
        self.enter = float(enter)
        self.leave = float(leave)
        self.stage = 1
        self.error_rad = float("nan")
        self.nutation_rad = 0.0
        self.saturated = False
        self.n_invalid = 0
        self._m = [0.0, 0.0, 0.0]         # the continuous dipole of this cycle

    def _Jv(self, x, y, z):
        # J v with J = [[Jxx, Jxy, Jxz], [Jxy, Jyy, Jyz], [Jxz, Jyz, Jzz]]
        J, P = self.J, self.P
        return (J[0] * x + P[0] * y + P[1] * z, P[0] * x + J[1] * y + P[2] * z, P[1] * x + P[2] * y + J[2] * z)

    def reset(self):
        # A fresh start (POINTING entry): stage 1, empty modulators.
        self.stage = 1
        self.error_rad = float("nan")
        self._mod.reset()

    def _zero(self, out):
        for i in range(3):
            out[i] = 0.0
        self.saturated = False
        self.n_invalid += 1
        return False

    def command(self, omega_rad_s, B_uT, sun_B, out):
        w0, w1, w2 = omega_rad_s[0], omega_rad_s[1], omega_rad_s[2]
        bx, by, bz = B_uT[0], B_uT[1], B_uT[2]
        b2 = bx * bx + by * by + bz * bz
        if not (math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2) and math.isfinite(b2)) \
                or b2 < self.min_b2:
            return self._zero(out)
        a, ja, ws = self.axis, self.Ja, self.w_s
        hx, hy, hz = self._Jv(w0, w1, w2)
        wa = w0 * a[0] + w1 * a[1] + w2 * a[2]
        px, py, pz = w0 - wa * a[0], w1 - wa * a[1], w2 - wa * a[2]     # omega across a
        self.nutation_rad = math.atan2(math.sqrt(px * px + py * py + pz * pz), wa)
        ex, ey, ez = hx - ws * ja[0], hy - ws * ja[1], hz - ws * ja[2]    # h - h_s
        v1 = math.sqrt(ex * ex + ey * ey + ez * ez) / self.h0
        if self.stage == 2 and v1 > self.enter:
            self.stage = 1
        elif self.stage == 1 and v1 < self.leave:
            self.stage = 2
        ks = self.k_spin
        sx = None
        if sun_B is not None:
            sx, sy, sz = sun_B[0], sun_B[1], sun_B[2]
            sn = math.sqrt(sx * sx + sy * sy + sz * sz)
            if not (sn > 0.0) or not math.isfinite(sn):
                return self._zero(out)
            sx, sy, sz = sx / sn, sy / sn, sz / sn
            c = a[0] * sx + a[1] * sy + a[2] * sz
            self.error_rad = math.acos(max(-1.0, min(1.0, c)))
        else:
            self.error_rad = float("nan")
        # gyroscopic feed-forward omega x h; its part across a is constant in the body while B turns
        # round a, so only (1 - sin^2(b, a) / 2) of it survives the projection on average over a
        # spin: that part is divided by it (2 / (1 + (b.a)^2), 1..2)
        gx, gy, gz = w1 * hz - w2 * hy, w2 * hx - w0 * hz, w0 * hy - w1 * hx
        ba2 = (bx * a[0] + by * a[1] + bz * a[2]) ** 2 / b2
        ga = (gx * a[0] + gy * a[1] + gz * a[2]) * (1.0 - 2.0 / (1.0 + ba2))
        gx, gy, gz = 2.0 / (1.0 + ba2) * gx + ga * a[0], 2.0 / (1.0 + ba2) * gy + ga * a[1], \
            2.0 / (1.0 + ba2) * gz + ga * a[2]
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        if self.stage == 1 or not hn > 0.0:
            tx, ty, tz = gx - ks * ex, gy - ks * ey, gz - ks * ez
        else:
            # spin-rate hold along a (weak: its leak across a pushes h off the Sun)
            kh = self.k_hold * (ex * a[0] + ey * a[1] + ez * a[2])
            tx, ty, tz = gx - kh * a[0], gy - kh * a[1], gz - kh * a[2]
            rx = ry = rz = 0.0
            if sx is not None:
                # turn h toward J s, the momentum of the pure spin about a = s
                ux, uy, uz = self._Jv(sx, sy, sz)
                un = math.sqrt(ux * ux + uy * uy + uz * uz)
                ux, uy, uz = ux / un, uy / un, uz / un
                vx, vy, vz = hx / hn, hy / hn, hz / hn
                c2 = ux * vx + uy * vy + uz * vz
                qx, qy, qz = ux - c2 * vx, uy - c2 * vy, uz - c2 * vz
                if c2 < 0.0:
                    qn = math.sqrt(qx * qx + qy * qy + qz * qz)
                    if qn > 0.0:
                        qx, qy, qz = qx / qn, qy / qn, qz / qn
                g = self.k_sun * hn
                tx += g * qx
                ty += g * qy
                tz += g * qz
                # the rate W = k_sun (h^ x e_s) at which that turns h^, across a
                k = self.k_sun
                rx, ry, rz = k * (vy * qz - vz * qy), k * (vz * qx - vx * qz), k * (vx * qy - vy * qx)
                ra = rx * a[0] + ry * a[1] + rz * a[2]
                rx, ry, rz = rx - ra * a[0], ry - ra * a[1], rz - ra * a[2]
            # nutation damping of the rate across a relative to W: a follows h
            nx, ny, nz = self._Jv(px - rx, py - ry, pz - rz)
            kn = self.k_nut
            tx -= kn * nx
            ty -= kn * ny
            tz -= kn * nz
        # m = (B x tau) / |B|^2, uT -> T
        f = 1.0 / (b2 * _UT_TO_T)
        m = self._m
        m[0] = f * (by * tz - bz * ty)
        m[1] = f * (bz * tx - bx * tz)
        m[2] = f * (bx * ty - by * tx)
        s = 1.0
        mm = self.m_max
        for i in range(3):
            v = abs(m[i])
            if v * s > mm[i]:
                s = mm[i] / v
        self.saturated = s < 1.0
        self._mod.apply(m, s, (w0, w1, w2), out)
        return True
