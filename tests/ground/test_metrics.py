"""ground/metrics.py on synthetic records whose Table 5.4 figures are known in closed form."""
import math

import numpy as np
import pytest

from ground import metrics as M


def _axis_angle_q(axis, ang):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * axis])


def _qmul(p, q):
    """Hamilton product, scalar first (hand-written, for the test only)."""
    ps, pv = p[0], p[1:]
    qs, qv = q[0], q[1:]
    return np.concatenate([[ps * qs - pv @ qv], ps * qv + qs * pv + np.cross(pv, qv)])


def _rz(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rx(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def synthetic(n_mag=300, n_dc=200, n_mekf=500, field_rot_deg=5.0, diode_rot_deg=6.0, att0_deg=10.0,
              att_dc_deg=2.0, att_mekf_deg=1.0, seed=0):
    rng = np.random.default_rng(seed)
    n = n_mag + n_dc + n_mekf
    t = np.arange(n, dtype=float)
    mode = np.array(["MAG_CAL"] * n_mag + ["DIODE_CAL"] * n_dc + ["MEKF"] * n_mekf)
    B = rng.standard_normal((n, 3))
    B[:, 2] = 0.0                                # perpendicular to the z rotation axis: exact angles
    B *= 40.0 / np.linalg.norm(B, axis=1)[:, None]
    Tm = _rz(field_rot_deg)                     # the "distortion": a pure 5 deg rotation
    bias = np.array([1.0, -2.0, 0.5])
    raw = B @ Tm.T + bias
    # true diode normals: nominal normals rotated about x by diode_rot_deg
    Nn = M.diode_normals(M.NOMINAL_ALPHA, M.NOMINAL_EPS)
    Nt = Nn @ _rx(diode_rot_deg).T
    a_t = np.arctan2(Nt[:, 1], Nt[:, 0])
    e_t = np.arcsin(Nt[:, 2])
    s = rng.standard_normal((n, 3))
    s[:, 0] = 0.0                                # perpendicular to the x rotation axis: exact angles
    s /= np.linalg.norm(s, axis=1)[:, None]
    lit = np.ones(n)
    lit[::7] = 0.0                               # some eclipse cycles
    I = np.maximum(0.0, s @ Nt.T) * lit[:, None]
    I[lit == 0] = 0.005 * rng.standard_normal((int((lit == 0).sum()), 6))
    q_true = rng.standard_normal((n, 4))
    q_true /= np.linalg.norm(q_true, axis=1)[:, None]
    q_est = np.empty_like(q_true)
    ready = np.zeros(n, bool)
    ready[n_mag + 3:] = True
    for k in range(n):
        if k < n_mag + 3:
            ang = 90.0
        elif k == n_mag + 3:
            ang = att0_deg
        elif k < n_mag + n_dc:
            ang = att_dc_deg
        else:
            ang = att_mekf_deg
        q_est[k] = _qmul(q_true[k], _axis_angle_q(rng.standard_normal(3), math.radians(ang)))
    rec = dict(t_s=t, mode=mode, mag_raw_uT=raw, B_body_true_uT=B, mag_T_final=Tm, mag_bias_final_uT=bias,
               sun_meas=I, sun_body_true=s, lit_fraction=lit, diode_C0=np.ones(6), diode_alpha0=M.NOMINAL_ALPHA,
               diode_eps0=M.NOMINAL_EPS, diode_C_final=np.ones(6) * 1.0, diode_alpha_final=a_t,
               diode_eps_final=e_t, q_est=q_est, q_true=q_true, est_ready=ready, orbit_period_s=400.0,
               mag_body_uT=B @ _rz(0.5).T)
    return rec


def test_primitives_against_closed_forms():
    assert M.angle_deg([[1, 0, 0]], [[0, 1, 0]])[0] == pytest.approx(90.0)
    assert M.angle_deg([[1, 0, 0]], [[1, 1e-9, 0]])[0] == pytest.approx(math.degrees(1e-9), rel=1e-6)
    q1 = _axis_angle_q([0.3, -1, 2], 0.7)
    q2 = _qmul(q1, _axis_angle_q([1, 2, 3], math.radians(3.0)))
    ang, g = M.attitude_error(q2[None], q1[None])
    assert ang[0] == pytest.approx(3.0, rel=1e-9)
    assert g[0] == pytest.approx(math.tan(math.radians(1.5)), rel=1e-9)
    # -q is the same attitude
    ang, g = M.attitude_error(-q2[None], q1[None])
    assert ang[0] == pytest.approx(3.0, rel=1e-9)
    # Eq. 3.11 with s = 1, zeta = 0 is the identity; a, b, c on the diagonal otherwise
    assert np.allclose(M.mag_T([1, 1, 1], [0, 0, 0]), np.eye(3))
    T = M.mag_T([1.1, 0.9, 1.2], [0.1, -0.05, 0.2])
    assert np.linalg.norm(T[1]) == pytest.approx(0.9) and np.linalg.norm(T[2]) == pytest.approx(1.2)


def test_ls_sun_vector_exact_and_fallback():
    s = np.array([[0.3, -0.5, 0.8]])
    s /= np.linalg.norm(s)
    N = M.diode_normals(M.NOMINAL_ALPHA, M.NOMINAL_EPS)
    I = np.maximum(0.0, s @ N.T) * 1.3
    out = M.ls_sun_vector(I, np.ones(6), M.NOMINAL_ALPHA, M.NOMINAL_EPS)
    assert M.angle_deg(out, s)[0] < 1e-9           # scale cancels in the normalisation
    # only two lit diodes: singular lit set -> all six diodes used, still a unit vector
    sd = N[0] + N[2]
    sd /= np.linalg.norm(sd)
    I = np.maximum(0.0, sd @ N.T)[None]
    out = M.ls_sun_vector(I, np.ones(6), M.NOMINAL_ALPHA, M.NOMINAL_EPS)
    assert np.linalg.norm(out) == pytest.approx(1.0)
    assert M.angle_deg(out, sd[None])[0] < 1e-9


def test_thesis_metrics_known_answers():
    rec = synthetic()
    d = M.thesis_metrics(rec)
    assert d["field_phase"] == "MAG_CAL" and d["field_n"] == 300
    # raw = R_z(5) B + b: the mean raw error is not exactly 5 deg (bias), the calibrated one is 0
    rec0 = synthetic()
    rec0["mag_raw_uT"] = rec0["B_body_true_uT"] @ _rz(5.0).T
    assert M.thesis_metrics(rec0)["field_initial_deg"] == pytest.approx(5.0, abs=1e-9)
    assert d["field_final_deg"] == pytest.approx(0.0, abs=1e-9)
    # sun: every true normal is the nominal one rotated 6 deg about x -> the nominal LS
    # vector is R_x(6)^T s (exact when three orthogonal diodes are lit), the final one is exact
    assert d["sun_initial_deg"] == pytest.approx(6.0, abs=1e-6)
    assert d["sun_final_deg"] == pytest.approx(0.0, abs=1e-6)
    assert d["sun_n"] == int((rec["lit_fraction"] > 0).sum())   # eclipse noise has ||I|| < 0.1
    assert np.isnan(d["sun_truecal_deg"])                          # no truth in the record
    rec["diode_C_true"], rec["diode_alpha_true"], rec["diode_eps_true"] = (
        np.ones(6), M.NOMINAL_ALPHA, M.NOMINAL_EPS)                 # "truth" = nominal: floor = 6 deg
    assert M.thesis_metrics(rec)["sun_truecal_deg"] == pytest.approx(6.0, abs=1e-6)
    # attitude: TRIAD error 10 deg; last 10 DIODE_CAL cycles 2 deg
    assert d["att_initial_exact_deg"] == pytest.approx(10.0, rel=1e-9)
    assert d["att_initial_deg"] == pytest.approx(math.degrees(2 * math.tan(math.radians(5.0))), rel=1e-9)
    assert d["att_final_exact_deg"] == pytest.approx(2.0, rel=1e-9)
    assert d["att_final_deg"] == pytest.approx(math.degrees(2 * math.tan(math.radians(1.0))), rel=1e-9)
    assert d["att_final_cayley"] == pytest.approx(math.tan(math.radians(1.0)), rel=1e-9)
    assert d["att_final_t_s"] == 499.0


def test_field_without_magcal_uses_whole_run():
    rec = synthetic()
    rec["mode"] = np.where(rec["mode"] == "MAG_CAL", "DETUMBLE", rec["mode"])
    d = M.thesis_metrics(rec)
    assert d["field_phase"] == "all" and d["field_n"] == len(rec["t_s"])


def test_honest_metrics_final_orbit():
    rec = synthetic()
    h = M.honest_metrics(rec)
    # last 400 s: all MEKF at 1 deg; flight field error 0.5 deg; sun from the final LS params: 0
    assert h["att_rms_sun_deg"] == pytest.approx(1.0, rel=1e-9)
    assert h["att_rms_ecl_deg"] == pytest.approx(1.0, rel=1e-9)
    assert h["field_rms_sun_deg"] == pytest.approx(0.5, rel=1e-9)
    assert h["sun_rms_sun_deg"] == pytest.approx(0.0, abs=1e-6)
    assert h["n_sun"] + h["n_ecl"] == 401
    d = M.summarize([{"a": 1.0}, {"a": 3.0}, {"a": float("nan")}])
    assert d["a"] == (2.0, pytest.approx(math.sqrt(2.0)), 2)


def test_bad_record_named():
    rec = synthetic()
    del rec["q_true"]
    with pytest.raises(M.RecordError, match="q_true"):
        M.thesis_metrics(rec)
    rec = synthetic()
    rec["sun_meas"] = rec["sun_meas"][:, :5]
    with pytest.raises(M.RecordError, match="sun_meas"):
        M.honest_metrics(rec)


def test_plots_from_synthetic_record(tmp_path):
    """Every figure (incl. Figs. 5.7-5.9 of the simultaneous filter) renders from a record."""
    from ground import plots

    rec = synthetic(n_mag=50, n_dc=60, n_mekf=40)
    n = len(rec["t_s"])
    rng = np.random.default_rng(1)
    rec["C_est"] = 1.0 + 0.01 * rng.standard_normal((n, 6))
    rec["alpha_est"] = M.NOMINAL_ALPHA + 0.01 * rng.standard_normal((n, 6))
    rec["eps_est"] = M.NOMINAL_EPS + 0.01 * rng.standard_normal((n, 6))
    rec["sigma"] = np.full((n, 33), 0.01)
    rec["bias_est_rad_s"] = 1e-3 * rng.standard_normal((n, 3))
    rec["bias_true_rad_s"] = np.zeros((n, 3))
    rec["mag_s_est"] = 1.0 + 0.05 * rng.standard_normal((n, 3))
    rec["mag_zeta_est"] = 0.01 * rng.standard_normal((n, 3))
    rec["mag_bias_est_uT"] = rng.standard_normal((n, 3))
    truth = {"diode_C": np.ones(6), "diode_alpha": M.NOMINAL_ALPHA, "diode_eps": M.NOMINAL_EPS,
             "mag_params": np.array([1.1, 0.9, 1.0, 0.01, 0.02, -0.01]), "mag_bias_uT": np.array([1.0, 0, -1])}
    paths = plots.all_plots(rec, truth, str(tmp_path), "(synthetic)")
    assert [p.rsplit("/", 1)[1] for p in paths] == ["fig5_3_field_error_hist.png", "fig5_4_diode_params.png",
                                                    "fig5_5_attitude_bias.png", "fig5_7-9_mag_params.png"]
    for p in paths:
        with open(p, "rb") as f:
            assert f.read(4) == b"\x89PNG"
    # as in a mission record: the magnetometer states are NaN outside the 33-state span (before
    # the first TRIAD and after the calibration is adopted); the figure plots the span
    for k in ("mag_s_est", "mag_zeta_est", "mag_bias_est_uT"):
        rec[k][: n // 5] = np.nan
        rec[k][-n // 5:] = np.nan
    assert plots.mag_parameters(rec, truth, str(tmp_path / "c" / "f.png")) is not None
    rec["mag_s_est"][:] = np.nan              # never ran: no figure
    assert plots.mag_parameters(rec, truth, str(tmp_path / "d" / "f.png")) is None
    del rec["mag_s_est"]                      # not the simultaneous filter: no Figs. 5.7-5.9
    assert len(plots.all_plots(rec, truth, str(tmp_path / "b"))) == 3


def test_thesis_lit_rule_artifact_and_threshold_fix():
    """With clipped diodes, the thesis's I > 0 rule lets a dark diode whose noise is positive
    into the fit as "n^T s = 0": the vector is dragged even with exact parameters. The
    flight's lit threshold (0.05, well above the noise) removes that; the albedo, when given,
    is subtracted after the division by C."""
    rng = np.random.default_rng(3)
    N = M.diode_normals(M.NOMINAL_ALPHA, M.NOMINAL_EPS)
    s = rng.standard_normal((2000, 3))
    s /= np.linalg.norm(s, axis=1)[:, None]
    alb = np.abs(0.03 * rng.standard_normal((2000, 6)))
    C = np.array([1.1, 0.9, 1.0, 1.05, 0.95, 1.0])
    I = C * (np.maximum(0.0, s @ N.T) + alb) + 0.01 * rng.standard_normal((2000, 6))
    e_thesis = M.angle_deg(M.ls_sun_vector(I, C, M.NOMINAL_ALPHA, M.NOMINAL_EPS, alb), s)
    e_flight = M.angle_deg(M.ls_sun_vector(I, C, M.NOMINAL_ALPHA, M.NOMINAL_EPS, alb, threshold=0.05), s)
    e_noalb = M.angle_deg(M.ls_sun_vector(I, C, M.NOMINAL_ALPHA, M.NOMINAL_EPS, None, threshold=0.05), s)
    assert np.mean(e_thesis) > 5.0                 # the artifact: several degrees at sigma 0.01
    assert np.mean(e_flight) < 1.5                 # noise-limited
    assert np.mean(e_noalb) > np.mean(e_flight) + 0.5   # albedo left in biases the vector


def test_albedo_removed_row_and_attitude_sun():
    rec = synthetic()
    n = len(rec["t_s"])
    d = M.thesis_metrics(rec)
    assert np.isnan(d["sun_albrm_final_deg"]) and d["sun_albrm_n"] == 0   # no albedo_est: no row
    A = np.full((n, 6), np.nan)
    A[300:] = 0.0                                  # the flight removed a (zero) albedo after MAG_CAL
    rec["albedo_est"] = A
    d = M.thesis_metrics(rec)
    lit = rec["lit_fraction"] > 0
    assert d["sun_albrm_n"] == int(lit[300:].sum())
    assert d["sun_albrm_initial_deg"] == pytest.approx(6.0, abs=1e-6)   # nominal vs rotated normals
    assert d["sun_albrm_final_deg"] == pytest.approx(0.0, abs=1e-6)
    # Sun from the attitude estimate: q_est is 1 deg off in MEKF; s_N chosen along the body x axis
    # of the truth rotated to inertial, perpendicular to the error axis -> exactly 1 deg
    from scipy.spatial.transform import Rotation as R

    qt = rec["q_true"]
    rt = R.from_quat(qt[:, [1, 2, 3, 0]])
    ev = M.attitude_error_vector(rec["q_est"], qt)
    # a body direction perpendicular to each row's error axis
    perp = np.cross(ev, [0.0, 0.0, 1.0])
    bad = np.linalg.norm(perp, axis=1) < 1e-9
    perp[bad] = np.cross(ev[bad], [1.0, 0.0, 0.0])
    perp /= np.linalg.norm(perp, axis=1)[:, None]
    rec["sun_body_true"] = perp
    rec["sun_eci_model"] = rt.apply(perp)
    h = M.honest_metrics(rec)
    assert h["sun_att_rms_sun_deg"] == pytest.approx(1.0, rel=1e-6)
    assert h["sun_att_rms_ecl_deg"] == pytest.approx(1.0, rel=1e-6)
