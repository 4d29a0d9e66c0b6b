"""adcs.quat on the strict twin, against scipy's Rotation (an independent implementation)
and against the thesis's own definitions (Eqs. 2.2, 2.7).

float32 arrays: identities are checked to 2e-6 (a few float32 ulps on unit-size numbers).
"""
import math

import numpy as onp
import pytest
from hypothesis import given, settings, strategies as st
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
    assert onp.allclose(Qm.T @ Qm, onp.eye(3), atol=4 * TOL)
    assert abs(onp.linalg.det(Qm) - 1.0) < 4 * TOL


@SETTINGS
@given(quats, quats)
def test_composition(p, q):
    pq = f64(quat.qmul(u(p), u(q)))
    s, x, y, z = p
    Lp = onp.array([[s, -x, -y, -z], [x, s, -z, y], [y, z, s, -x], [z, -y, x, s]])
    assert onp.allclose(pq, Lp @ q, atol=TOL)                              # Eq. 2.2, L(p) q
    assert onp.allclose(f64(quat.Q(u(pq))), f64(quat.Q(u(p))) @ f64(quat.Q(u(q))), atol=4 * TOL)
    # Hamilton product as scipy composes it: (P * Q) applies Q first
    ref = (scipy_rot(p) * scipy_rot(q)).as_quat()
    ref = onp.array([ref[3], ref[0], ref[1], ref[2]])
    assert min(onp.max(abs(pq - ref)), onp.max(abs(pq + ref))) < TOL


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
def test_exp_matches_scipy(phi):
    qe = f64(quat.exp_rv(u(phi)))
    ref = Rotation.from_rotvec(phi).as_quat()
    ref = onp.array([ref[3], ref[0], ref[1], ref[2]])
    assert onp.allclose(qe, ref if ref[0] >= 0 else -ref, atol=TOL)
    assert abs(onp.linalg.norm(qe) - 1.0) < TOL


def test_small_angles():
    phi = onp.array([1e-8, -2e-8, 3e-9])
    assert onp.allclose(f64(quat.exp_rv(u(phi))), [1.0, 0.5e-8, -1e-8, 1.5e-9], rtol=1e-5, atol=1e-14)
    phi = onp.array([4e-4, 0.0, -9e-4])                   # on both sides of the series switch
    assert onp.allclose(f64(quat.exp_rv(u(phi)))[1:], 0.5 * phi, rtol=1e-6)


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
            quat.exp_rv(v, out=o4)
            quat.normalize(o4)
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
    with pytest.raises(ValueError, match="non-finite"):
        quat.exp_rv(u([float("nan"), 0.0, 0.0]))


def test_non_finite_or_zero_quaternions_raise():
    """Nothing fails silently: a NaN/inf quaternion raises everywhere; a zero quaternion raises
    where a rotation is needed (Q, rotate) but is valid algebra (qmul, conj: e.g. a pure
    quaternion [0, omega] with omega = 0)."""
    nan, inf = float("nan"), float("inf")
    one = u([1.0, 0.0, 0.0, 0.0])
    v = u([1.0, 2.0, 3.0])
    for bad in (u([nan, 0.0, 0.0, 0.0]), u([1.0, 0.0, inf, 0.0])):
        for f in (quat.Q, quat.conj):
            with pytest.raises(ValueError, match="non-finite"):
                f(bad)
        with pytest.raises(ValueError, match="non-finite"):
            quat.qmul(one, bad)
        with pytest.raises(ValueError, match="non-finite"):
            quat.qmul(bad, one)
        for f in (quat.rotate, quat.rotate_inv):
            with pytest.raises(ValueError, match="non-finite"):
                f(bad, v)
    zero = np.zeros(4)
    with pytest.raises(ValueError, match="zero"):
        quat.Q(zero)
    with pytest.raises(ValueError, match="zero"):
        quat.rotate(zero, v)
    assert f64(quat.qmul(one, zero)).tolist() == [0.0] * 4          # zero is fine in the algebra


