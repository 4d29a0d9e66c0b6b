"""adcs.quat on the strict twin, against scipy's Rotation (an independent implementation)
and against the thesis's own definitions (Eqs. 2.2-2.9).

float32 arrays: identities are checked to 2e-6 (a few float32 ulps on unit-size numbers).
"""
import math

import numpy as onp
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ulab import numpy as np

from adcs import quat

TOL = 2e-6
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)   # seeded


def u(x):
    """float64 numpy / list -> shim ulab array (float32)."""
    return np.array([float(v) for v in onp.ravel(x)]) if onp.ndim(x) == 1 else np.array(
        [[float(v) for v in row] for row in x])


def f64(a):
    return onp.array(a.tolist(), dtype=float)


def scipy_rot(q):
    """scipy takes scalar-last [x, y, z, w]; its matrix is the active rotation."""
    q = f64(q) if not isinstance(q, onp.ndarray) else q
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


comp = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
quats = st.tuples(comp, comp, comp, comp).filter(lambda t: sum(c * c for c in t) > 0.04).map(
    lambda t: onp.array(t) / math.sqrt(sum(c * c for c in t)))
vec3 = st.tuples(*(st.floats(-10.0, 10.0, allow_nan=False),) * 3).map(onp.array)
rotvec = st.tuples(*(st.floats(-1.7, 1.7, allow_nan=False),) * 3).map(onp.array)   # |phi| < pi


def test_known_value_z90_is_active_rotation():
    h = math.sqrt(2.0) / 2.0
    Qm = f64(quat.Q(u([h, 0.0, 0.0, h])))
    Rz90 = onp.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert onp.allclose(Qm, Rz90, atol=TOL)
    # body x axis seen in the inertial frame is inertial +y
    assert onp.allclose(f64(quat.rotate(u([h, 0.0, 0.0, h]), u([1.0, 0.0, 0.0]))), [0.0, 1.0, 0.0], atol=TOL)


@SETTINGS
@given(quats)
def test_Q_matches_scipy_and_eq_2_7(q):
    Qm = f64(quat.Q(u(q)))
    assert onp.allclose(Qm, scipy_rot(q).as_matrix(), atol=TOL)
    Hm = f64(quat.H)
    Lm = f64(quat.L(u(q)))
    Rm = f64(quat.R(u(q)))
    assert onp.allclose(Qm, Hm.T @ Lm @ Rm.T @ Hm, atol=TOL)          # Eq. 2.7
    assert onp.allclose(Qm.T @ Qm, onp.eye(3), atol=4 * TOL)
    assert abs(onp.linalg.det(Qm) - 1.0) < 4 * TOL


@SETTINGS
@given(quats, quats)
def test_composition(p, q):
    pq = f64(quat.qmul(u(p), u(q)))
    assert onp.allclose(pq, f64(quat.L(u(p))) @ q, atol=TOL)             # Eq. 2.2, L form
    assert onp.allclose(pq, f64(quat.R(u(q))) @ p, atol=TOL)             # Eq. 2.2, R form
    assert onp.allclose(f64(quat.Q(u(pq))), f64(quat.Q(u(p))) @ f64(quat.Q(u(q))), atol=4 * TOL)
    # Hamilton product as scipy composes it: (P * Q) applies Q first
    ref = (scipy_rot(p) * scipy_rot(q)).as_quat()
    ref = onp.array([ref[3], ref[0], ref[1], ref[2]])
    assert min(onp.max(abs(pq - ref)), onp.max(abs(pq + ref))) < TOL


@SETTINGS
@given(quats, quats)
def test_L_R_commute(p, q):
    Lp = f64(quat.L(u(p)))
    Rq = f64(quat.R(u(q)))
    assert onp.allclose(Lp @ Rq, Rq @ Lp, atol=4 * TOL)


@SETTINGS
@given(quats, vec3)
def test_rotate_and_inverse(q, v):
    vn = f64(quat.rotate(u(q), u(v)))
    assert onp.allclose(vn, scipy_rot(q).apply(v), atol=10 * TOL * (1 + onp.max(abs(v))))
    back = f64(quat.rotate_inv(u(q), u(vn)))
    assert onp.allclose(back, v, atol=10 * TOL * (1 + onp.max(abs(v))))
    assert onp.allclose(f64(quat.rotate_inv(u(q), u(v))), f64(quat.Q(u(q))).T @ v,
                        atol=10 * TOL * (1 + onp.max(abs(v))))


@SETTINGS
@given(quats)
def test_conj_is_inverse(q):
    e = f64(quat.qmul(u(q), quat.conj(u(q))))
    assert onp.allclose(e, [1.0, 0.0, 0.0, 0.0], atol=TOL)


@SETTINGS
@given(rotvec)
def test_exp_log_round_trip_and_scipy(phi):
    qe = f64(quat.exp_rv(u(phi)))
    ref = Rotation.from_rotvec(phi).as_quat()
    ref = onp.array([ref[3], ref[0], ref[1], ref[2]])
    assert onp.allclose(qe, ref if ref[0] >= 0 else -ref, atol=TOL)
    assert onp.allclose(f64(quat.log_rv(u(qe))), phi, atol=5 * TOL)
    assert onp.allclose(f64(quat.log_rv(u(-qe))), phi, atol=5 * TOL)    # double cover


@SETTINGS
@given(quats)
def test_log_exp_round_trip(q):
    back = f64(quat.exp_rv(quat.log_rv(u(q))))
    assert min(onp.max(abs(back - q)), onp.max(abs(back + q))) < 4 * TOL
    assert onp.linalg.norm(f64(quat.log_rv(u(q)))) <= math.pi + 1e-5


def test_small_angles():
    assert onp.allclose(f64(quat.log_rv(u([1.0, 0.0, 0.0, 0.0]))), 0.0)
    phi = onp.array([1e-8, -2e-8, 3e-9])
    assert onp.allclose(f64(quat.log_rv(quat.exp_rv(u(phi)))), phi, rtol=1e-5, atol=1e-14)
    phi = onp.array([4e-4, 0.0, -9e-4])                   # on both sides of the series switch
    assert onp.allclose(f64(quat.exp_rv(u(phi)))[1:], 0.5 * phi, rtol=1e-6)


@SETTINGS
@given(quats)
def test_cayley_round_trip(q):
    if abs(q[0]) < 1e-2:
        return
    g = quat.inv_cayley(u(q))
    assert onp.allclose(f64(g), q[1:] / q[0], rtol=1e-5, atol=TOL)
    back = f64(quat.cayley(g))
    assert onp.allclose(back, q if q[0] > 0 else -q, atol=4 * TOL)
    gg = f64(quat.inv_cayley(quat.cayley(g)))
    assert onp.allclose(gg, f64(g), rtol=1e-5, atol=TOL)


@SETTINGS
@given(quats, rotvec)
def test_G_jacobian(q, d):
    Gm = f64(quat.G(u(q)))
    assert onp.allclose(Gm.T @ q, 0.0, atol=TOL)
    assert onp.allclose(Gm, f64(quat.L(u(q))) @ f64(quat.H), atol=TOL)
    assert onp.allclose(Gm.T @ Gm, onp.eye(3), atol=4 * TOL)
    # d(q (x) exp(dphi))/d dphi at 0 = 1/2 G(q): central difference in float64
    eps = 1e-4
    d = d / (onp.linalg.norm(d) + 1e-12)
    qq = scipy_rot(q)
    plus = (qq * Rotation.from_rotvec(eps * d)).as_quat()
    minus = (qq * Rotation.from_rotvec(-eps * d)).as_quat()
    plus = onp.array([plus[3], *plus[:3]])
    minus = onp.array([minus[3], *minus[:3]])
    s = 1.0 if onp.dot(plus, q) > 0 else -1.0
    fd = s * (plus - minus) / (2 * eps)
    assert onp.allclose(fd, 0.5 * Gm @ d, atol=1e-5)


@SETTINGS
@given(quats, rotvec)
def test_error_metrics(q_est, phi):
    theta = onp.linalg.norm(phi)
    q_true = f64(quat.qmul(u(q_est), quat.exp_rv(u(phi))))      # body-frame (right) error
    g = f64(quat.error_cayley(u(q_est), u(q_true)))
    if theta > 1e-3:
        assert onp.allclose(g, math.tan(theta / 2) * phi / theta, rtol=1e-4, atol=1e-5)
    assert abs(quat.error_deg(u(q_est), u(q_true)) - math.degrees(theta)) < 2e-3
    assert abs(quat.cayley_norm_deg(u(q_est), u(q_true)) - math.degrees(2 * math.tan(theta / 2))) < \
        2e-3 * (1 + math.tan(theta / 2) ** 2)
    # the metric is symmetric in angle and blind to the double cover
    assert abs(quat.error_deg(u(q_true), u(-q_est)) - math.degrees(theta)) < 2e-3


def test_error_deg_180_and_cayley_norm_overreads():
    q = u([1.0, 0.0, 0.0, 0.0])
    flip = u([0.0, 1.0, 0.0, 0.0])
    assert abs(quat.error_deg(q, flip) - 180.0) < 1e-4
    assert quat.cayley_norm_deg(q, flip) == float("inf")
    with pytest.raises(ValueError, match="180"):
        quat.error_cayley(q, flip)
    q30 = quat.from_axis_angle(u([0.0, 0.0, 1.0]), math.radians(30.0))
    assert abs(quat.error_deg(q, q30) - 30.0) < 1e-4
    assert abs(quat.cayley_norm_deg(q, q30) - math.degrees(2 * math.tan(math.radians(15.0)))) < 1e-4


@SETTINGS
@given(vec3, st.floats(-7.0, 7.0, allow_nan=False))
def test_from_axis_angle(axis, angle):
    if onp.linalg.norm(axis) < 1e-3:
        return
    q = f64(quat.from_axis_angle(u(axis), angle))
    ref = Rotation.from_rotvec(axis / onp.linalg.norm(axis) * angle).as_matrix()
    assert onp.allclose(f64(quat.Q(u(q))), ref, atol=4 * TOL)


def test_integrate_matches_kinematics_ode():
    """q-dot = 1/2 L(q) H omega solved by scipy's RK45 in float64 vs the exact exponential."""
    q0 = onp.array([0.3, -0.5, 0.7, 0.4])
    q0 /= onp.linalg.norm(q0)
    w = onp.array([0.02, -0.15, 0.31])          # rad/s, body frame
    dt = 2.5

    def rhs(_, q):
        s, x, y, z = q
        Lm = onp.array([[s, -x, -y, -z], [x, s, -z, y], [y, z, s, -x], [z, -y, x, s]])
        return 0.5 * Lm @ onp.concatenate(([0.0], w))

    ref = solve_ivp(rhs, (0.0, dt), q0, rtol=1e-11, atol=1e-12).y[:, -1]
    q = u(q0)
    quat.integrate(q, u(w), dt, out=q)               # in place
    assert onp.allclose(f64(q), ref, atol=TOL)
    assert abs(onp.linalg.norm(f64(q)) - 1.0) < TOL


def test_hot_functions_do_not_allocate_with_out():
    from boards.twin import heap

    p = u([0.5, 0.5, 0.5, 0.5])
    q = u([0.0, 0.6, 0.0, 0.8])
    v = u([1.0, 2.0, 3.0])
    o4 = np.zeros(4)
    o3 = np.zeros(3)
    with heap.measure() as m:
        for _ in range(3):
            quat.qmul(p, q, out=o4)
            quat.conj(q, out=o4)
            quat.rotate(q, v, out=o3)
            quat.rotate_inv(q, v, out=o3)
            quat.integrate(p, v, 0.1, out=o4)
            quat.exp_rv(v, out=o4)
            quat.log_rv(q, out=o3)
            quat.normalize(o4)
            quat.error_deg(p, q)
    assert m.array_peak_bytes == 0, m  # scalar a[i] reads make 48-B transient views (heap.py)


def test_out_may_alias_input():
    p = u([0.5, 0.5, 0.5, 0.5])
    q = u([0.0, 0.6, 0.0, 0.8])
    ref = f64(quat.qmul(p, q))
    quat.qmul(p, q, out=p)
    assert onp.allclose(f64(p), ref, atol=TOL)
    v = u([1.0, 2.0, 3.0])
    ref = f64(quat.rotate(q, v))
    quat.rotate(q, v, out=v)
    assert onp.allclose(f64(v), ref, atol=TOL)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="zero or non-finite"):
        quat.normalize(np.zeros(4))
    with pytest.raises(ValueError, match="zero or non-finite"):
        quat.normalize(u([float("nan"), 0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="q must have 4"):
        quat.Q(np.zeros(3))
    with pytest.raises(ValueError, match="v must have 3"):
        quat.rotate(u([1.0, 0.0, 0.0, 0.0]), np.zeros(4))
    with pytest.raises(ValueError, match="axis"):
        quat.from_axis_angle(np.zeros(3), 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        quat.from_axis_angle(u([1.0, 0.0, 0.0]), float("inf"))
    with pytest.raises(ValueError, match="non-finite"):
        quat.exp_rv(u([float("nan"), 0.0, 0.0]))
    with pytest.raises(ValueError, match="180"):
        quat.inv_cayley(u([0.0, 1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="non-finite"):
        quat.integrate(u([1.0, 0.0, 0.0, 0.0]), u([float("inf"), 0.0, 0.0]), 0.1)


def test_non_finite_or_zero_quaternions_raise():
    """Nothing fails silently: a NaN/inf quaternion raises everywhere; a zero quaternion raises
    where a rotation is needed (Q, rotate, log, the error metrics) but is valid algebra (L, R, G,
    qmul, conj: e.g. a pure quaternion [0, omega] with omega = 0)."""
    nan, inf = float("nan"), float("inf")
    one = u([1.0, 0.0, 0.0, 0.0])
    v = u([1.0, 2.0, 3.0])
    for bad in (u([nan, 0.0, 0.0, 0.0]), u([1.0, 0.0, inf, 0.0])):
        for f in (quat.L, quat.R, quat.G, quat.Q, quat.conj, quat.log_rv):
            with pytest.raises(ValueError, match="non-finite"):
                f(bad)
        with pytest.raises(ValueError, match="non-finite"):
            quat.qmul(one, bad)
        with pytest.raises(ValueError, match="non-finite"):
            quat.qmul(bad, one)
        for f in (quat.rotate, quat.rotate_inv):
            with pytest.raises(ValueError, match="non-finite"):
                f(bad, v)
        for f in (quat.error_deg, quat.cayley_norm_deg, quat.error_cayley):
            with pytest.raises(ValueError, match="q_true"):
                f(one, bad)
            with pytest.raises(ValueError, match="q_est"):
                f(bad, one)
    zero = np.zeros(4)
    for f in (quat.Q, quat.log_rv):
        with pytest.raises(ValueError, match="zero"):
            f(zero)
    with pytest.raises(ValueError, match="zero"):
        quat.rotate(zero, v)
    with pytest.raises(ValueError, match="zero"):
        quat.error_deg(zero, one)
    assert f64(quat.qmul(one, zero)).tolist() == [0.0] * 4          # zero is fine in the algebra
    assert onp.abs(f64(quat.L(zero))).max() == 0.0
    assert onp.abs(f64(quat.G(zero))).max() == 0.0


@SETTINGS
@given(quats)
def test_to_axis_angle_matches_scipy_and_inverts_from_axis_angle(q):
    axis, angle = quat.to_axis_angle(u(q))
    rv = scipy_rot(q).as_rotvec()                     # shortest rotation vector, |rv| <= pi
    half_turn = onp.linalg.norm(rv) > math.pi - 1e-4  # at 180 deg, +axis and -axis are the same rotation
    assert 0.0 <= angle <= math.pi + 1e-6
    assert abs(angle - onp.linalg.norm(rv)) < 5 * TOL
    if onp.linalg.norm(rv) > 1e-3:
        ok = onp.allclose(f64(axis) * angle, rv, atol=5 * TOL)
        assert ok or (half_turn and onp.allclose(-f64(axis) * angle, rv, atol=5 * TOL))
    back = f64(quat.from_axis_angle(axis, angle))
    assert min(onp.max(abs(back - q)), onp.max(abs(back + q))) < 4 * TOL
    axis2, angle2 = quat.to_axis_angle(u(-q))         # double cover
    assert abs(angle2 - angle) < 1e-6
    assert onp.allclose(f64(axis2), f64(axis), atol=1e-6) or (half_turn and onp.allclose(
        f64(axis2), -f64(axis), atol=1e-6))


def test_to_axis_angle_identity_and_bad_input():
    out = np.zeros(3)
    axis, angle = quat.to_axis_angle(u([1.0, 0.0, 0.0, 0.0]), out)
    assert axis is out and angle == 0.0 and f64(axis).tolist() == [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="zero or non-finite"):
        quat.to_axis_angle(np.zeros(4))
    with pytest.raises(ValueError, match="q must have 4"):
        quat.to_axis_angle(np.zeros(3))
