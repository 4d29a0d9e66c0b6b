"""Numba kernels of the truth simulator: attitude RK4 with disturbance torques,
interpolation of the cached environment knots, and the conical Earth shadow.

Conventions (boards/README.md): q = [q_s, q_x, q_y, q_z] maps BODY -> INERTIAL
(GCRF), v_N = Q(q) v_B; kinematics q_dot = 1/2 L(q) H omega (thesis Eq. 3.7);
Euler's equation omega_dot = J^-1 (tau - omega x J omega) (thesis Eq. 3.6).

Knot table columns (SI, GCRF): see KNOT_* below. Knots are equally spaced
(spacing kh seconds, first knot at time kt0 seconds since the scenario epoch);
values between knots come from 4-point cubic Lagrange interpolation.
"""
import math

import numpy as np
from numba import njit

# knot columns
K_R = 0        # 0:3  position, m
K_V = 3        # 3:6  velocity, m/s
K_B = 6        # 6:9  geomagnetic field, microtesla (GCRF)
K_S = 9        # 9:12 Earth->Sun vector, m (GCRF, apparent)
K_RHO = 12     # 12   air density, kg/m^3 (Harris-Priester)
N_KNOT_COLS = 13

GM_EARTH = 3.986004415e14      # m^3/s^2 (EGM2008)
R_EARTH_SHADOW = 6378137.0     # m, Earth radius for the shadow cone
R_SUN = 6.957e8                # m, IAU 2015 nominal solar radius
AU = 1.495978707e11            # m
P_SUN_1AU = 4.56e-6            # N/m^2 (thesis Eq. 3.3, Montenbruck & Gill)
OMEGA_EARTH = 7.292115146706979e-5  # rad/s

# flags for torques
TQ_GG = 1
TQ_DIPOLE = 2
TQ_AERO = 4
TQ_SRP = 8


@njit(cache=True, fastmath=False)
def lagrange_weights(u):
    """Cubic Lagrange weights for nodes -1, 0, 1, 2 at fractional position u."""
    w0 = -u * (u - 1.0) * (u - 2.0) / 6.0
    w1 = (u + 1.0) * (u - 1.0) * (u - 2.0) / 2.0
    w2 = -(u + 1.0) * u * (u - 2.0) / 2.0
    w3 = (u + 1.0) * u * (u - 1.0) / 6.0
    return w0, w1, w2, w3


@njit(cache=True)
def interp_knots(knots, kt0, kh, t, out):
    """out[:] = knots interpolated at time t (seconds since epoch)."""
    tau = (t - kt0) / kh
    j = int(math.floor(tau))
    if j < 1:
        j = 1
    nk = knots.shape[0]
    if j > nk - 3:
        j = nk - 3
    u = tau - j
    w0, w1, w2, w3 = lagrange_weights(u)
    nc = knots.shape[1]
    for c in range(nc):
        out[c] = (w0 * knots[j - 1, c] + w1 * knots[j, c]
                  + w2 * knots[j + 1, c] + w3 * knots[j + 2, c])


@njit(cache=True)
def lit_fraction(r, rs):
    """Fraction of the solar disc visible from r (conical umbra/penumbra model,
    Montenbruck & Gill 2000 §3.4.2). r: satellite, rs: Earth->Sun, both m, same frame."""
    dx = rs[0] - r[0]
    dy = rs[1] - r[1]
    dz = rs[2] - r[2]
    dn = math.sqrt(dx * dx + dy * dy + dz * dz)
    rn = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    a = math.asin(min(1.0, R_SUN / dn))               # apparent solar radius
    b = math.asin(min(1.0, R_EARTH_SHADOW / rn))      # apparent Earth radius
    cc = -(r[0] * dx + r[1] * dy + r[2] * dz) / (rn * dn)
    cc = max(-1.0, min(1.0, cc))
    c = math.acos(cc)                                 # separation of the two centres
    if c >= a + b:
        return 1.0
    if c <= b - a:
        return 0.0
    if c <= a - b:                                    # annular (not reachable from LEO)
        return 1.0 - (b * b) / (a * a)
    x = (c * c + a * a - b * b) / (2.0 * c)
    y2 = a * a - x * x
    y = math.sqrt(y2) if y2 > 0.0 else 0.0
    area = (a * a * math.acos(max(-1.0, min(1.0, x / a)))
            + b * b * math.acos(max(-1.0, min(1.0, (c - x) / b))) - c * y)
    nu = 1.0 - area / (math.pi * a * a)
    return min(1.0, max(0.0, nu))


@njit(cache=True)
def rot_n2b(q, v, out):
    """out = Q(q)^T v  (inertial -> body)."""
    s, x, y, z = q[0], q[1], q[2], q[3]
    # columns of Q are body axes in N; Q^T v = [c1.v, c2.v, c3.v]
    out[0] = (1 - 2 * (y * y + z * z)) * v[0] + 2 * (x * y + s * z) * v[1] + 2 * (x * z - s * y) * v[2]
    out[1] = 2 * (x * y - s * z) * v[0] + (1 - 2 * (x * x + z * z)) * v[1] + 2 * (y * z + s * x) * v[2]
    out[2] = 2 * (x * z + s * y) * v[0] + 2 * (y * z - s * x) * v[1] + (1 - 2 * (x * x + y * y)) * v[2]


@njit(cache=True)
def torque(q, w, env, m_dip, J, faces, cd, spec, flags, tau):
    """Total external torque (N m) in the body frame.

    env: interpolated knot row; m_dip: commanded + residual dipole (A m^2, body);
    faces: (nf, 7) rows [area m^2, normal(3), centre of pressure(3) m] in body.
    """
    tmp = np.empty(3)
    tau[0] = 0.0
    tau[1] = 0.0
    tau[2] = 0.0
    if flags & TQ_DIPOLE:
        bN = env[K_B:K_B + 3] * 1e-6
        rot_n2b(q, bN, tmp)
        tau[0] += m_dip[1] * tmp[2] - m_dip[2] * tmp[1]
        tau[1] += m_dip[2] * tmp[0] - m_dip[0] * tmp[2]
        tau[2] += m_dip[0] * tmp[1] - m_dip[1] * tmp[0]
    if flags & TQ_GG:
        rN = env[K_R:K_R + 3]
        rb = np.empty(3)
        rot_n2b(q, rN, rb)
        rn2 = rb[0] * rb[0] + rb[1] * rb[1] + rb[2] * rb[2]
        k = 3.0 * GM_EARTH / (rn2 * rn2 * math.sqrt(rn2))
        jr0 = J[0, 0] * rb[0] + J[0, 1] * rb[1] + J[0, 2] * rb[2]
        jr1 = J[1, 0] * rb[0] + J[1, 1] * rb[1] + J[1, 2] * rb[2]
        jr2 = J[2, 0] * rb[0] + J[2, 1] * rb[1] + J[2, 2] * rb[2]
        tau[0] += k * (rb[1] * jr2 - rb[2] * jr1)
        tau[1] += k * (rb[2] * jr0 - rb[0] * jr2)
        tau[2] += k * (rb[0] * jr1 - rb[1] * jr0)
    nf = faces.shape[0]
    if flags & TQ_AERO:
        rho = env[K_RHO]
        if rho > 0.0:
            r = env[K_R:K_R + 3]
            vr = np.empty(3)   # velocity relative to the co-rotating atmosphere
            vr[0] = env[K_V] + OMEGA_EARTH * r[1]
            vr[1] = env[K_V + 1] - OMEGA_EARTH * r[0]
            vr[2] = env[K_V + 2]
            rot_n2b(q, vr, tmp)
            vn = math.sqrt(tmp[0] ** 2 + tmp[1] ** 2 + tmp[2] ** 2)
            if vn > 0.0:
                for f in range(nf):
                    c = (faces[f, 1] * tmp[0] + faces[f, 2] * tmp[1] + faces[f, 3] * tmp[2]) / vn
                    if c > 0.0:
                        g = -0.5 * rho * cd * vn * faces[f, 0] * c   # F = g * v_rel (N)
                        fx, fy, fz = g * tmp[0], g * tmp[1], g * tmp[2]
                        px, py, pz = faces[f, 4], faces[f, 5], faces[f, 6]
                        tau[0] += py * fz - pz * fy
                        tau[1] += pz * fx - px * fz
                        tau[2] += px * fy - py * fx
    if flags & TQ_SRP:
        r = env[K_R:K_R + 3]
        rs = env[K_S:K_S + 3]
        nu = lit_fraction(r, rs)
        if nu > 0.0:
            d = rs - r
            dn = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
            p = P_SUN_1AU * (AU / dn) ** 2 * nu
            d = d / dn
            rot_n2b(q, d, tmp)    # unit sat->Sun, body
            for f in range(nf):
                c = faces[f, 1] * tmp[0] + faces[f, 2] * tmp[1] + faces[f, 3] * tmp[2]
                if c > 0.0:
                    a = -p * faces[f, 0] * c
                    fx = a * ((1.0 - spec) * tmp[0] + 2.0 * spec * c * faces[f, 1])
                    fy = a * ((1.0 - spec) * tmp[1] + 2.0 * spec * c * faces[f, 2])
                    fz = a * ((1.0 - spec) * tmp[2] + 2.0 * spec * c * faces[f, 3])
                    px, py, pz = faces[f, 4], faces[f, 5], faces[f, 6]
                    tau[0] += py * fz - pz * fy
                    tau[1] += pz * fx - px * fz
                    tau[2] += px * fy - py * fx


@njit(cache=True)
def deriv(q, w, tau, J, Jinv, dq, dw):
    """Thesis Eqs. 3.6-3.7."""
    s, x, y, z = q[0], q[1], q[2], q[3]
    dq[0] = -0.5 * (x * w[0] + y * w[1] + z * w[2])
    dq[1] = 0.5 * (s * w[0] + y * w[2] - z * w[1])
    dq[2] = 0.5 * (s * w[1] + z * w[0] - x * w[2])
    dq[3] = 0.5 * (s * w[2] + x * w[1] - y * w[0])
    h0 = J[0, 0] * w[0] + J[0, 1] * w[1] + J[0, 2] * w[2]
    h1 = J[1, 0] * w[0] + J[1, 1] * w[1] + J[1, 2] * w[2]
    h2 = J[2, 0] * w[0] + J[2, 1] * w[1] + J[2, 2] * w[2]
    g0 = tau[0] - (w[1] * h2 - w[2] * h1)
    g1 = tau[1] - (w[2] * h0 - w[0] * h2)
    g2 = tau[2] - (w[0] * h1 - w[1] * h0)
    dw[0] = Jinv[0, 0] * g0 + Jinv[0, 1] * g1 + Jinv[0, 2] * g2
    dw[1] = Jinv[1, 0] * g0 + Jinv[1, 1] * g1 + Jinv[1, 2] * g2
    dw[2] = Jinv[2, 0] * g0 + Jinv[2, 1] * g1 + Jinv[2, 2] * g2


@njit(cache=True)
def propagate_attitude(t0, h, nsteps, q, w, beta, J, Jinv, knots, kt0, kh,
                       m_dip, faces, cd, spec, flags, walk_normals, walk_sigma,
                       rec_q, rec_w, rec_beta, rec_tau):
    """Advance attitude nsteps fixed RK4 steps of h seconds from time t0.

    q, w, beta are updated in place. The commanded dipole m_dip is held over
    the whole call. The gyro bias random walk gets one increment
    walk_sigma*sqrt(h)*N(0,1) per step (walk_normals[k]), never per RK stage.
    rec_* (nsteps rows, or 0 rows to skip) receive the state after each step.
    """
    env = np.empty(N_KNOT_COLS)
    k1q = np.empty(4)
    k2q = np.empty(4)
    k3q = np.empty(4)
    k4q = np.empty(4)
    k1w = np.empty(3)
    k2w = np.empty(3)
    k3w = np.empty(3)
    k4w = np.empty(3)
    qs = np.empty(4)
    ws = np.empty(3)
    tau = np.empty(3)
    rec = rec_q.shape[0] > 0
    sq = walk_sigma * math.sqrt(h)
    for k in range(nsteps):
        t = t0 + k * h
        interp_knots(knots, kt0, kh, t, env)
        torque(q, w, env, m_dip, J, faces, cd, spec, flags, tau)
        if rec:
            rec_tau[k, 0] = tau[0]
            rec_tau[k, 1] = tau[1]
            rec_tau[k, 2] = tau[2]
        deriv(q, w, tau, J, Jinv, k1q, k1w)
        for i in range(4):
            qs[i] = q[i] + 0.5 * h * k1q[i]
        for i in range(3):
            ws[i] = w[i] + 0.5 * h * k1w[i]
        interp_knots(knots, kt0, kh, t + 0.5 * h, env)
        torque(qs, ws, env, m_dip, J, faces, cd, spec, flags, tau)
        deriv(qs, ws, tau, J, Jinv, k2q, k2w)
        for i in range(4):
            qs[i] = q[i] + 0.5 * h * k2q[i]
        for i in range(3):
            ws[i] = w[i] + 0.5 * h * k2w[i]
        torque(qs, ws, env, m_dip, J, faces, cd, spec, flags, tau)
        deriv(qs, ws, tau, J, Jinv, k3q, k3w)
        for i in range(4):
            qs[i] = q[i] + h * k3q[i]
        for i in range(3):
            ws[i] = w[i] + h * k3w[i]
        interp_knots(knots, kt0, kh, t + h, env)
        torque(qs, ws, env, m_dip, J, faces, cd, spec, flags, tau)
        deriv(qs, ws, tau, J, Jinv, k4q, k4w)
        for i in range(4):
            q[i] += h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i])
        for i in range(3):
            w[i] += h / 6.0 * (k1w[i] + 2.0 * k2w[i] + 2.0 * k3w[i] + k4w[i])
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        for i in range(4):
            q[i] /= n
        for i in range(3):
            beta[i] += sq * walk_normals[k, i]
        if rec:
            for i in range(4):
                rec_q[k, i] = q[i]
            for i in range(3):
                rec_w[k, i] = w[i]
                rec_beta[k, i] = beta[i]


@njit(cache=True)
def interp_many(knots, kt0, kh, ts, out):
    """Interpolate knots at each time in ts -> out (len(ts), ncols)."""
    row = np.empty(knots.shape[1])
    for i in range(ts.shape[0]):
        interp_knots(knots, kt0, kh, ts[i], row)
        for c in range(knots.shape[1]):
            out[i, c] = row[c]


@njit(cache=True)
def lit_many(r, rs, out):
    for i in range(r.shape[0]):
        out[i] = lit_fraction(r[i], rs[i])


@njit(cache=True)
def rot_n2b_many(q, v, out):
    """out[i] = Q(q[i])^T v[i] for rows."""
    for i in range(q.shape[0]):
        rot_n2b(q[i], v[i], out[i])
