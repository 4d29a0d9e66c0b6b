"""Batch magnetometer calibration (firmware/lib/adcs/magcal.py) against synthetic data built in
float64 numpy from the thesis truth model (Eq. 3.11, Table 5.2 draws) along a 51.6 deg LEO orbit with
IGRF-14 from ppigrf (the outside reference) and a random tumble.  See ground/benchmarks/bench_magcal.py
for the generator."""
import math

import numpy as np
import pytest

from ulab import numpy as unp

from adcs import magcal
from adcs.magcal import MagCal
from ground.benchmarks.bench_magcal import field_errors, run_flight, synth_orbit_case, truth_T


@pytest.fixture(scope="module")
def case_noisy():
    return synth_orbit_case(7, noise_uT=0.3)


@pytest.fixture(scope="module")
def case_clean():
    return synth_orbit_case(11, noise_uT=0.0)


def _params(res):
    return np.array(res.params.tolist(), dtype=float)


def _all_finite(res):
    arrs = [res.T, res.T_inv, res.bias, res.params, res.params_sigma]
    ok = all(np.all(np.isfinite(np.array(a.tolist(), dtype=float))) for a in arrs)
    return ok and math.isfinite(res.residual_rms_uT) and math.isfinite(res.initial_rms_uT)


def test_recovers_parameters_at_thesis_noise(case_noisy):
    cal = run_flight(case_noisy)
    assert cal.n == 186
    res = cal.solve()
    assert res.converged and res.reason == magcal.REASON_OK
    assert res.first_guess == "ellipsoid" and res.n_outliers == 0
    est, truth = _params(res), case_noisy["params"]
    err = est - truth
    sig = np.array(res.params_sigma.tolist(), dtype=float)
    # stated tolerances at 0.3 uT noise, 186 samples: scale 0.015, angles 0.5 deg, bias 0.3 uT
    assert np.all(np.abs(err[:3]) < 0.015), err
    assert np.all(np.abs(err[3:6]) < math.radians(0.5)), np.degrees(err[3:6])
    assert np.all(np.abs(err[6:]) < 0.3), err[6:]
    # the reported 1-sigma is honest: errors within 4 sigma, sigma not absurdly large
    assert np.all(np.abs(err) < 4.0 * sig), (err, sig)
    assert np.all(sig[:3] < 0.01) and np.all(sig[6:] < 0.2)
    # residual: the 0.3 uT sensor noise projected on the field direction
    assert 0.22 < res.residual_rms_uT < 0.36
    assert res.initial_rms_uT < 0.6  # the ellipsoid first guess is already close
    assert res.iterations <= 10
    # T per Eq. 3.11 and T_inv its inverse
    T = np.array(res.T.tolist())
    np.testing.assert_allclose(T, truth_T(est), atol=2e-6)
    np.testing.assert_allclose(np.array(res.T_inv.tolist()) @ T, np.eye(3), atol=2e-6)
    assert T[0, 1] == 0.0 and T[0, 2] == 0.0 and T[1, 2] == 0.0


def test_noiseless_data_recovered_to_float32(case_clean):
    res = run_flight(case_clean).solve()
    assert res.converged
    err = _params(res) - case_clean["params"]
    assert np.all(np.abs(err[:6]) < 2e-5), err
    assert np.all(np.abs(err[6:]) < 2e-3), err
    assert res.residual_rms_uT < 1e-3


def test_field_vector_angle_before_after():
    """The thesis metric (angle between T^-1(B~ - beta) and the true B_B; 8.04 -> 0.26 deg with an
    effectively noiseless magnetometer).  At 0.3 uT noise the per-sample angle is noise-dominated
    (about 0.3 uT / |B| = 0.5-0.8 deg), so the calibration-only error is asserted separately."""
    before, after, calib_only = [], [], []
    for seed in (21, 22, 23):
        case = synth_orbit_case(seed, noise_uT=0.3)
        res = run_flight(case).solve()
        assert res.converged
        e0, _ = field_errors(case, np.eye(3), np.zeros(3))
        e1, e1c = field_errors(case, np.array(res.T.tolist()), np.array(res.bias.tolist()))
        before.append(e0.mean())
        after.append(e1.mean())
        calib_only.append(e1c.mean())
    assert np.mean(before) > 3.0
    assert np.mean(after) < 1.0
    assert np.mean(calib_only) < 0.45
    assert np.all(np.array(after) < 0.3 * np.array(before))


def test_large_hard_iron_and_scale():
    p = np.array([1.5, 0.7, 1.2, math.radians(8), math.radians(-6), math.radians(5), 25.0, -40.0, 12.0])
    case = synth_orbit_case(5, noise_uT=0.3, params=p)
    res = run_flight(case).solve()
    assert res.converged, res
    err = _params(res) - p
    assert np.all(np.abs(err[:3]) < 0.02) and np.all(np.abs(err[6:]) < 0.5), err


def test_outliers_are_rejected(case_noisy):
    """Five readings taken with a coil still on (+40 uT on one axis) are found and ignored."""
    meas = case_noisy["meas"].copy()
    bad = [3, 50, 51, 120, 170]
    meas[bad, 1] += 40.0
    case = dict(case_noisy, meas=meas)
    res = run_flight(case).solve()
    assert res.converged and res.n_outliers == 5
    err = _params(res) - case_noisy["params"]
    assert np.all(np.abs(err[:3]) < 0.015) and np.all(np.abs(err[6:]) < 0.3), err
    assert res.residual_rms_uT < 0.36
    # without rejection the same data give a visibly worse fit
    r0 = run_flight(case, outlier_k=0.0).solve()
    assert r0.n_outliers == 0 and r0.residual_rms_uT > 1.0
    # a second solve on the same samples starts again from all of them and repeats the result
    cal = run_flight(case)
    a, b = cal.solve(), cal.solve()
    assert a.params.tolist() == b.params.tolist() and a.n_outliers == b.n_outliers == 5


def test_squared_cost_eq_2_13_also_converges(case_noisy):
    res = run_flight(case_noisy, squared_cost=True).solve()
    assert res.converged
    err = _params(res) - case_noisy["params"]
    assert np.all(np.abs(err[:3]) < 0.015) and np.all(np.abs(err[6:]) < 0.3)


def test_first_guesses(case_clean):
    # identity start (the thesis code's "ideal" estimate) converges to the same answer
    r_id = run_flight(case_clean, first_guess="identity").solve()
    r_el = run_flight(case_clean).solve()
    assert r_id.converged and r_id.first_guess == "identity"
    np.testing.assert_allclose(_params(r_id), _params(r_el), atol=1e-4)
    assert r_el.initial_rms_uT < 0.05 < r_id.initial_rms_uT
    # Eqs. 5.2-5.4 with BODY-frame predictions: exact linear guess
    body = dict(case_clean)
    body["pred_N"] = case_clean["B_B"]
    r_b = run_flight(body, first_guess="body").solve()
    assert r_b.converged and r_b.first_guess == "body" and r_b.initial_rms_uT < 0.01
    # ... with INERTIAL predictions (the thesis code's defect #12) the linear guess is unusable
    r_bi = run_flight(case_clean, first_guess="body").solve()
    assert r_bi.first_guess == "identity" or r_bi.initial_rms_uT > 1.0


def test_analytic_jacobian_matches_finite_differences(case_noisy):
    cal = run_flight(case_noisy)
    s = float(np.mean(np.linalg.norm(case_noisy["pred_N"], axis=1)))
    p = [1.05, 0.95, 1.1, 0.05, -0.04, 0.03, 0.02, -0.03, 0.01]
    for squared in (False, True):
        cal._pass(p, s, True, squared)
        g = np.array(cal._g2.tolist())
        h = 1e-3
        for i in range(9):
            pp, pm = list(p), list(p)
            pp[i] += h
            pm[i] -= h
            fd = (cal._pass(pp, s, False, squared) - cal._pass(pm, s, False, squared)) / (2 * h)
            assert abs(fd - g[i]) < 0.02 * np.max(np.abs(g)) + 1e-4, (squared, i, fd, g[i])


def _filled(meas, pred):
    cal = MagCal()
    for m, p in zip(meas, pred):
        cal.add_sample(unp.array(list(m)), unp.array(list(p)))
    return cal


def test_degenerate_constant_field():
    meas = np.tile([20.0, -5.0, 30.0], (100, 1))
    pred = np.tile([10.0, 30.0, -20.0], (100, 1))
    res = _filled(meas, pred).solve()
    assert not res.converged and res.reason == magcal.REASON_VARIATION
    assert _all_finite(res)


def test_degenerate_planar_field(case_noisy):
    """Field confined to a plane of the sensor frame: the out-of-plane scale is unobservable."""
    meas = case_noisy["meas"].copy()
    meas[:, 2] = 3.0
    res = _filled(meas, case_noisy["pred_N"]).solve()
    assert not res.converged and res.reason == magcal.REASON_VARIATION
    assert _all_finite(res)


def test_samples_that_do_not_observe_the_scale_are_refused():
    """A slow tumble sampled over a short arc: the fit's residual is at the noise (it passes the
    residual gate) but its own normal equations say the scale factors are unknown: refused, and
    its sigmas are honest (the true errors are of their size).  Without the check (max_sigma 0)
    the same samples give a calibration several times worse than the limit."""
    case = synth_orbit_case(5, n=60, dt_s=10.0, noise_uT=0.3, rate_deg_s=1.0)
    cal = _filled(case["meas"], case["pred_N"])
    res = cal.solve()
    assert not res.converged and res.reason == magcal.REASON_UNOBSERVED, (res.reason, res.params_sigma.tolist())
    assert res.residual_rms_uT < 1.0
    cal.max_sigma = 0.0
    res = cal.solve()
    assert res.converged
    sig = np.array(res.params_sigma.tolist(), dtype=float)
    err = _params(res) - case["params"]
    assert sig[:6].max() > 0.05 and np.abs(err[:6]).max() > 0.05, (sig, err)
    # the full 186-sample set of the same kind of orbit is observed and accepted
    res = run_flight(case_noisy_like := synth_orbit_case(5, noise_uT=0.3)).solve()
    assert res.converged and np.array(res.params_sigma.tolist())[:6].max() < 0.01, case_noisy_like["params"]


def test_too_few_samples(case_noisy):
    res = _filled(case_noisy["meas"][:3], case_noisy["pred_N"][:3]).solve()
    assert not res.converged and res.reason == magcal.REASON_FEW and res.n_samples == 3
    assert _all_finite(res)
    assert MagCal().solve().reason == magcal.REASON_FEW


def test_nan_samples_rejected(case_noisy):
    meas = case_noisy["meas"].copy()
    meas[10, 1] = np.nan
    pred = case_noisy["pred_N"].copy()
    pred[20, 0] = np.inf
    cal = _filled(meas, pred)
    assert cal.n == 184 and cal.n_rejected == 2
    res = cal.solve()
    assert res.converged and _all_finite(res)
    # all samples non-finite: nothing stored, a reason, no exception
    cal = _filled(np.full((50, 3), np.nan), pred[:50])
    res = cal.solve()
    assert cal.n == 0 and not res.converged and res.reason == magcal.REASON_FEW and _all_finite(res)


def test_nonfinite_data_in_storage_reports_reason(case_noisy):
    cal = run_flight(case_noisy)
    cal._mx[5] = float("nan")  # storage corrupted behind add_sample's back
    res = cal.solve()
    assert not res.converged and res.reason in (magcal.REASON_NONFINITE, magcal.REASON_VARIATION)
    assert _all_finite(res)


def test_inconsistent_predictions_are_refused(case_noisy):
    """Predictions that do not belong to the measurements (shuffled in time), or in the wrong unit
    (nT instead of uT): the solver must refuse, with a reason, never return a 'calibration'."""
    rng = np.random.default_rng(0)
    pred = case_noisy["pred_N"][rng.permutation(186)]
    res = _filled(case_noisy["meas"], pred).solve()
    assert not res.converged and _all_finite(res)
    assert res.reason in (magcal.REASON_RESIDUAL, magcal.REASON_IMPLAUSIBLE, magcal.REASON_DIVERGED,
                          magcal.REASON_MAXITER, magcal.REASON_FEW), res.reason
    res = _filled(case_noisy["meas"], case_noisy["pred_N"] * 50.0).solve()   # 50x too large
    assert not res.converged and res.reason == magcal.REASON_IMPLAUSIBLE and _all_finite(res)
    cal = _filled(case_noisy["meas"], case_noisy["pred_N"] * 1000.0)          # nT given as uT
    assert cal.n == 0 and cal.n_rejected == 186 and cal.solve().reason == magcal.REASON_FEW


def test_bad_shape_raises():
    with pytest.raises(ValueError, match="3 components"):
        MagCal().add_sample(unp.zeros(2), unp.zeros(3))
    with pytest.raises(ValueError, match="first_guess"):
        MagCal(first_guess="magic")


def test_deterministic(case_noisy):
    r1 = run_flight(case_noisy).solve()
    cal = run_flight(case_noisy)
    r2 = cal.solve()
    r3 = cal.solve()
    for r in (r2, r3):
        assert r.params.tolist() == r1.params.tolist()
        assert r.iterations == r1.iterations and r.residual_rms_uT == r1.residual_rms_uT


def test_correct_applies_inverse(case_clean):
    cal = run_flight(case_clean)
    out = unp.zeros(3)
    # before calibration: identity
    assert cal.correct(unp.array([1.0, 2.0, 3.0]), out) and out.tolist() == [1.0, 2.0, 3.0]
    res = cal.solve()
    assert res.converged and cal.calibrated
    for k in range(0, 186, 37):
        assert cal.correct(unp.array(case_clean["meas"][k].tolist()), out)
        np.testing.assert_allclose(np.array(out.tolist()), case_clean["B_B"][k], atol=2e-3)


def test_failed_solve_keeps_active_calibration(case_clean):
    cal = run_flight(case_clean)
    assert cal.solve().converged
    before = (cal.T_inv.tolist(), cal.bias.tolist())
    cal.reset()
    for _ in range(30):
        cal.add_sample(unp.array([20.0, 1.0, 3.0]), unp.array([0.0, 25.0, 0.0]))
    res = cal.solve()
    assert not res.converged
    assert (cal.T_inv.tolist(), cal.bias.tolist()) == before


def test_heap_per_pass_under_16_kib(case_noisy):
    heap = pytest.importorskip("boards.twin.heap")
    cal = run_flight(case_noisy)
    with heap.measure() as m:
        res = cal.solve()
    assert res.converged
    assert m.peak_bytes <= 16 * 1024, m.peak_bytes
    assert m.live_bytes <= 2048  # only the result object survives


def test_residual_of_a_calibration_found_elsewhere(case_noisy):
    """residual_rms_uT: the attitude-independent |B| check the app applies to the simultaneous
    filter's result. True parameters give the noise level; a wrong scale factor does not."""
    cal = run_flight(case_noisy)
    truth = [float(v) for v in case_noisy["params"]]
    r_true = cal.residual_rms_uT(truth)
    assert 0.2 < r_true < 0.4                      # the 0.3 uT noise on the field direction
    res = cal.solve(apply=False)
    assert r_true == pytest.approx(res.residual_rms_uT, abs=0.05)
    bad = list(truth)
    bad[0] *= 1.3                                  # the kind of solution a diverged filter settles on
    assert cal.residual_rms_uT(bad) > 2.0          # >> 1.5 x the batch fit + 0.3 uT
    bad = list(truth)
    bad[7] += 5.0                                  # 5 uT bias error
    assert cal.residual_rms_uT(bad) > 2.0
    assert not cal.calibrated                      # a check, not a calibration
    assert MagCal().residual_rms_uT(truth) is None                 # no samples
    assert cal.residual_rms_uT(truth[:8]) is None                  # wrong length
    sing = list(truth)
    sing[0] = 0.0
    assert cal.residual_rms_uT(sing) is None                       # singular T
