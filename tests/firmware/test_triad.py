"""adcs.triad on the strict twin, against scipy's Rotation (an independent implementation)."""
import math

import numpy as onp
import pytest
from scipy.spatial.transform import Rotation

from ulab import numpy as np

from adcs import quat, triad


def u(x):
    return np.array([float(v) for v in onp.ravel(x)])


def f64(a):
    return onp.array(a.tolist(), dtype=float)


def rot_of(q):
    q = f64(q)
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def angle_deg(Ra, Rb):
    return math.degrees((Ra.inv() * Rb).magnitude())


RNG = onp.random.default_rng(20221)


@pytest.mark.parametrize("k", range(25))
def test_triad_recovers_random_rotation(k):
    Rt = Rotation.random(random_state=RNG)          # body -> inertial
    M = Rt.as_matrix()
    r1 = RNG.normal(size=3)
    r2 = RNG.normal(size=3) * 40.0                    # magnitudes do not matter
    b1 = M.T @ r1
    b2 = M.T @ r2
    q = triad.triad(u(b1), u(b2), u(r1), u(r2))
    assert q is not None
    assert abs(float(onp.linalg.norm(f64(q))) - 1.0) < 1e-6
    assert f64(q)[0] >= 0.0
    assert angle_deg(rot_of(q), Rt) < 2e-4           # float32 level
    # and the convention: v_N = Q(q) v_B
    vb = u(b1)
    vn = f64(quat.rotate(q, vb))
    assert onp.allclose(vn, r1, atol=1e-5 * onp.linalg.norm(r1))


def test_primary_matched_exactly_secondary_only_in_plane():
    Rt = Rotation.from_euler("zyx", [30.0, -20.0, 75.0], degrees=True)
    M = Rt.as_matrix()
    r1 = onp.array([0.3, -0.8, 0.5])
    r2 = onp.array([-20.0, 10.0, 35.0])
    b1 = M.T @ r1
    # secondary corrupted by a 5 deg rotation about b1: only affects the roll about b1
    b2 = Rotation.from_rotvec(math.radians(5.0) * b1 / onp.linalg.norm(b1)).apply(M.T @ r2)
    q = triad.triad(u(b1), u(b2), u(r1), u(r2))
    Rq = rot_of(q)
    # primary direction exact
    assert onp.allclose(Rq.apply(b1 / onp.linalg.norm(b1)), r1 / onp.linalg.norm(r1), atol=2e-6)
    # total error is the 5 deg roll
    assert abs(angle_deg(Rq, Rt) - 5.0) < 1e-3


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_dcm_to_quat_all_branches_near_180(axis):
    # rotations of ~179 deg about each axis exercise the x/y/z branches of Shepperd's method
    rv = onp.zeros(3)
    rv[axis] = math.radians(179.0)
    R = Rotation.from_rotvec(rv) * Rotation.from_rotvec([0.01, -0.02, 0.015])
    q = triad.dcm_to_quat(R.as_matrix().tolist())
    assert angle_deg(rot_of(q), R) < 1e-4


def test_degenerate_inputs_return_none():
    a = u([1.0, 2.0, 3.0])
    b = u([2.0, 4.0, 6.0])          # parallel
    c = u([0.0, 1.0, 0.0])
    assert triad.triad(a, b, a, c) is None
    assert triad.triad(a, c, a, b) is None
    assert triad.triad(u([0.0, 0.0, 0.0]), c, a, c) is None
    assert triad.triad(u([float("nan"), 0.0, 1.0]), c, a, c) is None
    assert triad.triad(a, -1.0 * b, a, c) is None   # anti-parallel
