"""adcs.sunsensor on the strict twin: diode normals (boards/README.md), the diode model and
the least-squares Sun vector, against independent references (scipy Rotation for the
45-deg frame, float64 finite differences, a float64 model of the currents)."""
import math

import numpy as onp
import pytest
from scipy.spatial.transform import Rotation

from ulab import numpy as np

from adcs import sunsensor as ss


def u(x):
    return np.array([float(v) for v in onp.ravel(x)])


def f64(a):
    return onp.array(a.tolist(), dtype=float)


def currents64(s, C, Nrm, albedo=None, lit=1.0):
    I = C * (lit * onp.maximum(0.0, Nrm @ s) + (0.0 if albedo is None else albedo))
    return I


def test_nominal_normals_are_Ry45_of_the_axes():
    # boards/README.md: +X, -X, +Y, -Y, +Z, -Z of the frame rotated +45 deg about body Y
    R = Rotation.from_euler("y", 45.0, degrees=True).as_matrix()
    axes = onp.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    expect = (R @ axes.T).T
    N = f64(ss.normals(ss.nominal_alpha(), ss.nominal_eps()))
    assert N.shape == (6, 3)
    assert onp.allclose(N, expect, atol=1e-6)
    assert onp.allclose(onp.linalg.norm(N, axis=1), 1.0, atol=1e-6)


def test_normals_out_and_length_check():
    out = np.zeros((6, 3))
    r = ss.normals(ss.nominal_alpha(), ss.nominal_eps(), out)
    assert r is out
    with pytest.raises(ValueError, match="alpha and eps"):
        ss.normals(np.zeros(6), np.zeros(5))


@pytest.mark.parametrize("a,e", [(0.3, -0.7), (2.0, 0.4), (-1.2, 1.1)])
def test_normal_derivatives_vs_finite_differences(a, e):
    def n64(a, e):
        return onp.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    h = 1e-6
    fa = (n64(a + h, e) - n64(a - h, e)) / (2 * h)
    fe = (n64(a, e + h) - n64(a, e - h)) / (2 * h)
    assert onp.allclose(ss.dnormal_dalpha(a, e), fa, atol=1e-6)
    assert onp.allclose(ss.dnormal_deps(a, e), fe, atol=1e-6)


def test_predict_currents_clipped_with_albedo():
    rng = onp.random.default_rng(3)
    Nrm = f64(ss.normals(ss.nominal_alpha(), ss.nominal_eps()))
    C = 1.0 + 0.1 * rng.normal(size=6)
    alb = 0.05 + 0.1 * rng.random(6)
    s = rng.normal(size=3)
    s /= onp.linalg.norm(s)
    got = f64(ss.predict_currents(u(s), u(C), u(Nrm.ravel()).reshape((6, 3)), 0.7, u(alb)))
    assert onp.allclose(got, currents64(s, C, Nrm, alb, 0.7), atol=1e-6)
    # back faces carry only their albedo (defect #6 of the reference code)
    back = Nrm @ s < 0
    assert onp.allclose(got[back], C[back] * alb[back], atol=1e-6)


def _angle_deg(a, b):
    a = onp.asarray(a, float)
    b = onp.asarray(b, float)
    c = a @ b / (onp.linalg.norm(a) * onp.linalg.norm(b))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def test_sun_vector_exact_with_three_lit_and_calibration():
    rng = onp.random.default_rng(7)
    alpha = f64(ss.nominal_alpha()) + onp.radians(4.0) * rng.normal(size=6)
    eps = f64(ss.nominal_eps()) + onp.radians(4.0) * rng.normal(size=6)
    Nrm = onp.stack([onp.cos(eps) * onp.cos(alpha), onp.cos(eps) * onp.sin(alpha), onp.sin(eps)], 1)
    C = 1.0 + 0.15 * rng.normal(size=6)
    nrm = ss.normals(u(alpha), u(eps))
    worst = 0.0
    n3 = 0
    for _ in range(200):
        s = rng.normal(size=3)
        s /= onp.linalg.norm(s)
        I = currents64(s, C, Nrm)
        if onp.sum(I / C > 0.05) < 3:
            continue
        n3 += 1
        got = ss.sun_vector(u(I), u(C), nrm)
        assert got is not None
        worst = max(worst, _angle_deg(f64(got), s))
    assert n3 > 50
    assert worst < 0.01                     # degrees: float32 level, no model error


def test_sun_vector_fallback_one_or_two_lit():
    nrm = ss.normals(ss.nominal_alpha(), ss.nominal_eps())
    Nrm = f64(nrm)
    C = onp.ones(6)
    # the Sun along diode 0's normal: only diode 0 lit
    for s in (Nrm[0], (Nrm[0] + Nrm[2]) / math.sqrt(2.0), (0.8 * Nrm[3] + 0.6 * Nrm[5])):
        s = s / onp.linalg.norm(s)
        I = currents64(s, C, Nrm)
        assert onp.sum(I > 0.05) <= 2
        got = ss.sun_vector(u(I), u(C), nrm)
        assert got is not None
        assert _angle_deg(f64(got), s) < 0.01


def test_sun_vector_albedo_subtracted():
    rng = onp.random.default_rng(11)
    nrm = ss.normals(ss.nominal_alpha(), ss.nominal_eps())
    Nrm = f64(nrm)
    C = onp.ones(6)
    s = onp.array([0.5, 0.6, -0.62])
    s /= onp.linalg.norm(s)
    alb = 0.1 + 0.15 * rng.random(6)
    I = currents64(s, C, Nrm, alb)
    raw = ss.sun_vector(u(I), u(C), nrm)
    fixed = ss.sun_vector(u(I), u(C), nrm, albedo=u(alb))
    assert _angle_deg(f64(raw), s) > 1.0          # albedo biases the uncorrected fit
    assert _angle_deg(f64(fixed), s) < 0.01


def test_sun_vector_none_in_eclipse_and_on_garbage():
    nrm = ss.normals(ss.nominal_alpha(), ss.nominal_eps())
    C = np.ones(6)
    assert ss.sun_vector(np.zeros(6), C, nrm) is None
    assert ss.sun_vector(u([0.01, -0.01, 0.02, 0.0, 0.0, 0.03]), C, nrm) is None
    assert ss.sun_vector(u([0.5, float("nan"), 0.5, 0, 0.5, 0]), C, nrm) is None
    assert ss.sun_vector(u([0.5, float("inf"), 0.5, 0, 0.5, 0]), C, nrm) is None
    with pytest.raises(ValueError, match="differ in length"):
        ss.sun_vector(np.zeros(5), C, nrm)


def test_sun_vector_noisy_accuracy():
    # 0.01 noise (thesis Table 5.3), perfect calibration: a degree-level vector
    rng = onp.random.default_rng(5)
    nrm = ss.normals(ss.nominal_alpha(), ss.nominal_eps())
    Nrm = f64(nrm)
    C = onp.ones(6)
    errs = []
    for _ in range(300):
        s = rng.normal(size=3)
        s /= onp.linalg.norm(s)
        I = currents64(s, C, Nrm) + 0.01 * rng.normal(size=6)
        got = ss.sun_vector(u(I), u(C), nrm)
        if got is not None:
            errs.append(_angle_deg(f64(got), s))
    assert len(errs) > 280
    assert onp.mean(errs) < 1.5


@pytest.mark.parametrize("STUCK", [2.5, 4.0])
def test_sun_vector_survives_one_stuck_diode(STUCK):
    # diode +Y stuck high (saturated, shorted): whenever it is not really lit, its pair partner
    # -Y is lit too, and the brighter-of-the-pair choice would use the stuck one; its fit is
    # implausibly long (|x| > NORM_MAX), so the other choice is taken.  (A diode stuck at a
    # physically plausible level, below ~1 + C error + albedo, cannot be told from sunlight by
    # one reading; see sunsensor._sun_vector_pairs.)
    rng = onp.random.default_rng(13)
    nrm = ss.normals(ss.nominal_alpha(), ss.nominal_eps())
    Nrm = f64(nrm)
    C = onp.ones(6)
    good = bad = 0
    for _ in range(300):
        s = rng.normal(size=3)
        s /= onp.linalg.norm(s)
        I = currents64(s, C, Nrm) + 0.005 * rng.normal(size=6)
        I = onp.maximum(I, 0.0)
        if Nrm[2] @ s > 0.0 or onp.sum(I > 0.05) < 3:
            continue                         # stuck diode really lit, or too few others
        I[2] = STUCK
        got = ss.sun_vector(u(I), u(C), nrm)
        if got is not None and _angle_deg(f64(got), s) < 2.0:
            good += 1
        else:
            bad += 1
    assert good + bad > 80
    assert good >= 0.9 * (good + bad), (good, bad)


def test_sun_vector_albedo_on_dark_faces_not_taken_for_sunlight():
    """Uncalibrated diodes (C +-15 %, normals +-3 deg) with Earth albedo 0.05-0.15 AM0 on
    every face and no albedo model (the first TRIAD): a dark face reading albedo must not
    join the fit as sunlight. Such fits were 40-80 deg off (Monte Carlo TRIAD failures)."""
    rng = onp.random.default_rng(21)
    nrm_nom = ss.normals(ss.nominal_alpha(), ss.nominal_eps())
    alpha = f64(ss.nominal_alpha()) + onp.radians(3.0) * rng.normal(size=6)
    eps = f64(ss.nominal_eps()) + onp.radians(3.0) * rng.normal(size=6)
    Nrm = onp.stack([onp.cos(eps) * onp.cos(alpha), onp.cos(eps) * onp.sin(alpha), onp.sin(eps)], 1)
    C = 1.0 + 0.15 * rng.normal(size=6)
    errs = []
    for _ in range(300):
        s = rng.normal(size=3)
        s /= onp.linalg.norm(s)
        alb = 0.05 + 0.10 * rng.random(6)
        I = currents64(s, C, Nrm, alb) + 0.01 * rng.normal(size=6)
        got = ss.sun_vector(u(I), np.ones(6), nrm_nom)
        assert got is not None
        errs.append(_angle_deg(f64(got), s))
    errs = onp.array(errs)
    assert onp.max(errs) < 25.0, onp.max(errs)
    assert onp.mean(errs) < 12.5, onp.mean(errs)   # what is left: albedo on the lit faces, C errors
