"""Attitude integrator: conservation of energy and inertial angular momentum of
torque-free motion over 10 orbits, agreement
with scipy's DOP853 on Euler's equation, the gravity-gradient and m x B torques
against their closed forms, and the quaternion convention (body -> inertial)."""
import math
import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from sim import Simulator, load_scenario
from sim import _kernel as K
from sim.simulator import quat_to_dcm

TORQUE_FREE = {"attitude.torques.gravity_gradient": False, "attitude.torques.residual_dipole": False,
               "attitude.torques.aero": False, "attitude.torques.srp": False,
               "orbit.forces.gravity_degree": 2, "orbit.forces.gravity_order": 0,
               "orbit.forces.max_step_s": 30.0, "sim.chunk_s": 600.0, "sim.knot_s": 2.0,
               "sensors.sun.albedo": False}


def _momentum(sim):
    tr = sim.truth()
    Jw = sim.J @ tr.omega_rad_s
    return 0.5 * tr.omega_rad_s @ Jw, quat_to_dcm(tr.q) @ Jw


def test_torque_free_conservation_10_orbits():
    sim = Simulator(load_scenario("pycubed_1u", dict(TORQUE_FREE, **{"attitude.initial": "tumbling"})), seed=4)
    orbits = 10                      # ~4 s: the numba kernel does ~150k RK4 steps/s here
    E0, H0 = _momentum(sim)
    n = int(round(orbits * sim.orbit_period_s / 100.0))
    for _ in range(n):
        sim.step(100.0)
    E1, H1 = _momentum(sim)
    print("10-orbit drift: energy %.2e, |dH|/|H| %.2e" % (E1 / E0 - 1.0, np.linalg.norm(H1 - H0) / np.linalg.norm(H0)))
    # RK4 at 0.1 s, tumbling |w| ~ 0.6 rad/s: measured drift ~3e-9 relative per orbit (H), less for E
    assert abs(E1 / E0 - 1.0) < 1e-8 * orbits
    assert np.linalg.norm(H1 - H0) / np.linalg.norm(H0) < 1e-8 * orbits
    assert abs(np.linalg.norm(sim.truth().q) - 1.0) < 1e-12


def test_rk4_matches_scipy_dop853():
    sim = Simulator(load_scenario("pycubed_1u", dict(TORQUE_FREE, **{"attitude.initial": "tumbling"})), seed=2)
    tr = sim.truth()
    J, Ji = sim.J, sim.Jinv

    def f(t, y):
        q, w = y[:4], y[4:]
        s, x, yy, z = q
        dq = 0.5 * np.array([-(x * w[0] + yy * w[1] + z * w[2]), s * w[0] + yy * w[2] - z * w[1],
                             s * w[1] + z * w[0] - x * w[2], s * w[2] + x * w[1] - yy * w[0]])
        return np.concatenate([dq, Ji @ (-np.cross(w, J @ w))])

    sol = solve_ivp(f, (0, 600.0), np.concatenate([tr.q, tr.omega_rad_s]), method="DOP853", rtol=1e-12, atol=1e-13)
    sim.step(600.0)
    q_ref = sol.y[:4, -1] / np.linalg.norm(sol.y[:4, -1])
    got = sim.truth()
    dq = abs(abs(got.q @ q_ref) - 1.0)
    assert dq < 1e-10
    assert np.max(np.abs(got.omega_rad_s - sol.y[4:, -1])) < 1e-9


def test_quaternion_convention_is_body_to_inertial():
    q = np.array([math.cos(0.3), 0.0, 0.0, math.sin(0.3)])   # +0.6 rad about z
    R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    assert np.allclose(quat_to_dcm(q), R)
    # omega along body z integrates into a positive z rotation
    sc = load_scenario("pycubed_1u", dict(TORQUE_FREE, **{"attitude.initial": "fixed",
                                                           "attitude.q0": [1.0, 0.0, 0.0, 0.0],
                                                           "attitude.omega0_rad_s": [0.0, 0.0, 0.01],
                                                           "spacecraft.inertia_kg_m2": [[2e-3, 0, 0], [0, 2e-3, 0], [0, 0, 3e-3]]}))
    sim = Simulator(sc, seed=0)
    sim.step(10.0)
    rv = Rotation.from_quat(np.roll(sim.truth().q, -1)).as_rotvec()
    assert np.allclose(rv, [0.0, 0.0, 0.1], atol=1e-9)


def test_gravity_gradient_and_dipole_torque_closed_forms():
    J = np.array([[2.5e-3, 1e-5, 0], [1e-5, 2.4e-3, 2e-5], [0, 2e-5, 2.1e-3]])
    env = np.zeros(K.N_KNOT_COLS)
    r = np.array([3e6, -4e6, 4.5e6])
    B = np.array([20.0, -5.0, 30.0])       # uT
    env[0:3] = r
    env[6:9] = B
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    m = np.array([0.01, -0.02, 0.03])
    tau = np.empty(3)
    faces = np.zeros((0, 7))
    K.torque(q, np.zeros(3), env, m, J, faces, 2.2, 0.1, K.TQ_GG, tau)
    Q = quat_to_dcm(q)
    rb = Q.T @ r
    want = 3 * K.GM_EARTH / np.linalg.norm(rb) ** 5 * np.cross(rb, J @ rb)
    assert np.allclose(tau, want, rtol=1e-12, atol=0)
    K.torque(q, np.zeros(3), env, m, J, faces, 2.2, 0.1, K.TQ_DIPOLE, tau)
    assert np.allclose(tau, np.cross(m, Q.T @ B * 1e-6), rtol=1e-12, atol=0)


def test_disturbance_torques_are_of_plausible_size():
    """1U at ~420 km: aero ~1e-8..1e-7 N m with a few mm CoP offset, SRP ~1e-9, GG ~1e-9..1e-8."""
    sim = Simulator(load_scenario("pycubed_1u", {"sensors.sun.albedo": False}), seed=5)
    rec = sim._advance(600, sim._dipole_total(np.zeros(3)), record=True)
    tau = np.abs(rec[0][4]).max()
    assert 1e-10 < tau < 1e-6
