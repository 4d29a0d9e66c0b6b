"""adcs calibrate-diodes: malformed recordings are refused (exit 2, the row named, nothing
written); a synthetic recording made from known parameters, with a reading lag, dropouts,
saturated and dark readings, is recovered; the real CubeSatBox recording meets the held-out
target; the written store is accepted by the flight's own loader (adcs.calibration Calibration.load)."""
import csv
import io
import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground import cli
from ground import diodecal as D

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HITL_CSV = "cubesatbox_day2_runs4-5.csv"


def _shared_hitl():
    base = os.environ.get("ADCS_SHARED_DIR") or os.path.join(os.path.dirname(REPO), "shared")
    return os.path.join(base, "data", "hitl", HITL_CSV)


# ---------------------------------------------------------------------------- synthetic data
TRUE_C = np.array([15500.0, 17200.0, 19500.0, 16800.0, 10100.0, 19100.0])
TRUE_DA = np.radians([1.5, -2.0, 1.0, -1.2, 2.5, -0.8])
TRUE_DE = np.radians([-1.0, 1.8, -2.2, 0.7, -1.5, 2.0])


def synth_rows(seed=3, n_runs=2, n=500, lag=2, drop_frac=0.35, sat_lux=18500.0):
    """Rows of a recording made with the module's model from TRUE_* parameters: a rigid-body
    tumble of the Sun vector (body frame B), readings lagging by ``lag`` rows, 0.3 % reading
    noise, 0-3 lux of stray light on dark faces, readings above ``sat_lux`` printed as 0
    (the script's None), and ``drop_frac`` of the rows all-zero dropouts (Sun vector zeroed)."""
    rng = np.random.default_rng(seed)
    alpha = D.ALPHA_NOMINAL + TRUE_DA
    eps = D.EPS_NOMINAL + TRUE_DE
    rows = []
    for run in range(n_runs):
        s = rng.normal(size=3)
        s /= np.linalg.norm(s)
        w = rng.normal(size=3)
        w *= math.radians(8.0) / np.linalg.norm(w)          # about 8 deg/s
        traj = []
        for k in range(n + lag):
            traj.append(s.copy())
            w = w + rng.normal(scale=math.radians(0.2), size=3)
            th = np.linalg.norm(w) * 0.2
            ax = w / np.linalg.norm(w)
            s = s * math.cos(th) + np.cross(ax, s) * math.sin(th) + ax * np.dot(ax, s) * (1 - math.cos(th))
            s /= np.linalg.norm(s)
        traj = np.array(traj)                                  # index k + lag <-> row k
        for k in range(n):
            sB_now = traj[k + lag]
            sB_read = traj[k]
            lux = D.predict(TRUE_C, alpha, eps, sB_read[None, :])[0]
            lux = lux * (1 + 0.003 * rng.normal(size=6)) + rng.uniform(0, 3, size=6)
            lux[lux > sat_lux] = 0.0
            sP = D.DCM_BP.T @ sB_now
            if rng.random() < drop_frac:
                lux[:] = 0.0
                sP = np.zeros(3)
            rows.append([run + 1, k, round(0.2 * k, 3)] + ["%.9f" % x for x in sP] + ["%.3f" % x for x in lux])
    return rows


def write_csv(path, rows, header=D.COLUMNS):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return str(path)


def test_synthetic_recording_is_recovered(tmp_path):
    rows = synth_rows(lag=2)
    rec = D.load_recording(write_csv(tmp_path / "syn.csv", rows))
    R = D.calibrate(rec, [], max_lag=5)
    assert R.lag == 2
    C = R.params.C
    # the scale is recovered to 1 % and the normals to 0.3 deg
    np.testing.assert_allclose(C, TRUE_C, rtol=0.01)
    np.testing.assert_allclose(np.degrees(R.params.alpha - D.ALPHA_NOMINAL), np.degrees(TRUE_DA), atol=0.3)
    np.testing.assert_allclose(np.degrees(R.params.eps - D.EPS_NOMINAL), np.degrees(TRUE_DE), atol=0.3)
    f = R.figures
    assert f["after"]["in_sample"]["mean_deg"] < 0.5 < f["before"]["in_sample"]["mean_deg"]
    assert R.n_invalid > 0                              # saturated readings were found and held


def test_synthetic_held_out_via_test_file(tmp_path):
    a = write_csv(tmp_path / "a.csv", synth_rows(seed=4, n_runs=1, lag=3))
    b = write_csv(tmp_path / "b.csv", synth_rows(seed=5, n_runs=1, lag=3))
    js = tmp_path / "f.json"
    out = tmp_path / "cal.json"
    png = tmp_path / "err.png"
    assert cli.main(["calibrate-diodes", a, "--test", b, "--json", str(js), "--out", str(out), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(js.read_text())
    assert d["lag_samples"] == 3
    for when in ("before", "after"):
        for where in ("in_sample", "held_out"):
            for k in ("mean_deg", "p95_deg", "max_deg"):
                assert isinstance(d[when][where][k], float)
    assert d["after"]["held_out"]["mean_deg"] < 0.5
    assert d["after"]["held_out"]["mean_deg"] < d["before"]["held_out"]["mean_deg"]


# ---------------------------------------------------------------------------- malformed input
VALID = synth_rows(seed=1, n_runs=1, n=60, lag=1, drop_frac=0.2)


def _corrupt(kind, i, value):
    """(header, rows, expected line number or None, text the message must contain)."""
    header = list(D.COLUMNS)
    rows = [list(map(str, r)) for r in VALID]
    line = i + 2
    if kind == "missing_column":
        c = value % len(header)
        name = header[c]
        header.pop(c)
        for r in rows:
            r.pop(c)
        return header, rows, 1, name
    if kind == "non_numeric":
        rows[i][3 + value % 9] = "abc"
        return header, rows, line, "not a number"
    if kind == "nan":
        rows[i][value % 12] = ["nan", "NaN", "inf", "-inf"][value % 4]
        return header, rows, line, "must be finite"
    if kind == "cell_count":
        if value % 2:
            rows[i].append("1")
        else:
            rows[i].pop()
        return header, rows, line, "cells"
    if kind == "non_unit":
        for j in range(3):
            rows[i][3 + j] = "%.6f" % (0.5 + 0.1 * j)
        rows[i][6] = "100"                                # not a dropout
        return header, rows, line, "norm"
    if kind == "negative_lux":
        rows[i][6 + value % 6] = "-5"
        return header, rows, line, "negative"
    if kind == "k_order":
        rows[i][1] = rows[i - 1][1] if i > 0 else rows[1][1]
        return header, rows, (line if i > 0 else 3), "must increase"
    raise AssertionError(kind)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["missing_column", "non_numeric", "nan", "cell_count", "non_unit",
                             "negative_lux", "k_order"]),
       i=st.integers(0, len(VALID) - 1), value=st.integers(0, 1000))
def test_malformed_recording_is_refused_naming_the_row(tmp_path, capsys, kind, i, value):
    header, rows, line, text = _corrupt(kind, i, value)
    p = tmp_path / ("bad_%s.csv" % kind)
    write_csv(p, rows, header)
    out = tmp_path / "never" / "cal.json"
    js = tmp_path / "never" / "f.json"
    assert cli.main(["calibrate-diodes", str(p), "--out", str(out), "--json", str(js)]) == 2
    msg = capsys.readouterr().out
    assert text in msg, msg
    assert ("line %d:" % line) in msg, msg
    assert "nothing written" in msg
    assert not out.exists() and not js.exists() and not (tmp_path / "never").exists()


@pytest.mark.parametrize("content,text", [
    ("", "empty file"),
    ("\n\n", "empty file"),
    (",".join(D.COLUMNS) + "\n", "no data rows"),
    ("a,b,c\n1,2,3\n", "lacks the column"),
    (",".join(D.COLUMNS) + "\n" + "\n".join("1,%d,%.1f,0,0,0,0,0,0,0,0,0" % (k, 0.2 * k) for k in range(50)),
     "only 0 rows with readings"),
])
def test_unusable_files_are_refused(tmp_path, capsys, content, text):
    p = tmp_path / "x.csv"
    p.write_text(content)
    out = tmp_path / "cal.json"
    assert cli.main(["calibrate-diodes", str(p), "--out", str(out)]) == 2
    assert text in capsys.readouterr().out
    assert not out.exists()


def test_missing_file_and_bad_options(tmp_path, capsys):
    assert cli.main(["calibrate-diodes", str(tmp_path / "nope.csv")]) == 2
    assert "cannot open" in capsys.readouterr().out
    p = write_csv(tmp_path / "ok.csv", VALID)
    assert cli.main(["calibrate-diodes", p, "--holdout", "1.5"]) == 2
    assert "--holdout" in capsys.readouterr().out


def test_dropout_row_may_have_zero_sun_vector_but_lit_row_may_not(tmp_path):
    rows = [list(r) for r in VALID]
    rec = D.load_recording(write_csv(tmp_path / "a.csv", rows))
    assert rec.dropout.sum() > 0
    assert np.all(np.linalg.norm(rec.s_panel[rec.dropout], axis=1) == 0.0)


# ---------------------------------------------------------------------------- data handling
def test_blocked_split_is_contiguous_per_run(tmp_path):
    rec = D.load_recording(write_csv(tmp_path / "a.csv", synth_rows(seed=2, n=100)))
    cal, test = D.blocked_split(rec, 0.3)
    assert len(set(cal) & set(test)) == 0 and len(cal) + len(test) == len(rec)
    for r in np.unique(rec.run):
        kc = rec.k[cal][rec.run[cal] == r]
        kt = rec.k[test][rec.run[test] == r]
        assert kc.max() < kt.min()                            # held-out block after the calibration block
        assert np.all(np.diff(kt) == 1) and np.all(np.diff(kc) == 1)
        assert len(kt) == 30
    with pytest.raises(ValueError):
        D.blocked_split(rec, 1.0)


def test_saturated_zero_after_bright_is_held_not_dark(tmp_path):
    rows = synth_rows(seed=1, n_runs=1, n=80, lag=1, drop_frac=0.2, sat_lux=1e9)   # no saturation
    rec = D.load_recording(write_csv(tmp_path / "a.csv", rows))
    assert not D.mark_invalid(rec)[1].any()
    valid = np.nonzero(~rec.dropout)[0]
    # make the brightest diode of a row read 0 (a None) on the next valid row
    i, h = valid[11], valid[10]
    j = int(np.argmax(rec.lux[h]))
    rec.lux[i, j] = 0.0
    held, bad = D.mark_invalid(rec)
    assert bad[i, j] and held[i, j] == rec.lux[h, j]
    assert bad.sum() >= 1
    # a genuinely dark face (0 after dark) stays a dark reading
    dark = (rec.lux[valid[:-1]] < 5.0) & (rec.lux[valid[1:]] == 0.0)
    assert not np.any(bad[valid[1:]][dark])


# ---------------------------------------------------------------------------- the flight store
def _flight_load(path):
    """The flight's own ADCS start-up (adcs.app -> Calibration.load) on the twin shim, with this store."""
    from boards.twin import shimpath
    shimpath.activate()
    from adcs import app as A
    from adcs import config

    class Board:
        name = "store-test"

        def time_ns(self):
            return 820497600 * 10 ** 9

    c = config.Config({"status_every": 0, "cal_path": str(path)})
    assert c.errors == []
    return A.ADCS(Board(), c, log=None)


def test_store_round_trip_through_the_flight_loader(tmp_path):
    path = str(tmp_path / "adcs_cal")
    p = D.Params(TRUE_C, D.ALPHA_NOMINAL + TRUE_DA, D.EPS_NOMINAL + TRUE_DE)
    d = D.write_cal_store(path, p, t_ns=123456789)
    assert set(d) == {"version", "t_ns", "diode_C", "diode_alpha", "diode_eps"}
    assert d["version"] == 1 and d["t_ns"] == 123456789
    assert abs(np.mean(d["diode_C"]) - 1.0) < 1e-12
    assert sorted(os.listdir(tmp_path)) == ["adcs_cal.a", "adcs_cal.b"]   # the record, mirrored
    a = _flight_load(path)
    assert a.cal.diodecal_done and not a.cal.magcal_done
    for j in range(6):
        assert float(a.C_est[j]) == pytest.approx(TRUE_C[j] / TRUE_C.mean(), rel=1e-6)
        assert float(a.alpha_est[j]) == pytest.approx(p.alpha[j], abs=1e-6)
        assert float(a.eps_est[j]) == pytest.approx(p.eps[j], abs=1e-6)
    # the flight recomputed its normals from the stored angles (Eq. 5.16)
    n = D.normals(p.alpha, p.eps)
    for j in range(6):
        for i in range(3):
            assert float(a.cal.normals[j, i]) == pytest.approx(n[j, i], abs=1e-6)
    assert not any("invalid" in e[2] or "unreadable" in e[2] for e in a.events)


def test_store_keeps_an_existing_magnetometer_calibration(tmp_path):
    path = tmp_path / "adcs_cal"
    mag = [1.1, 0.9, 1.05, 0.02, -0.01, 0.03, 1.5, -2.0, 0.5]
    cs = D._calstore()
    cs.save(str(path), {"version": 1, "t_ns": 5, "mag_params": mag})     # what the flight saved
    p = D.Params(TRUE_C, D.ALPHA_NOMINAL, D.EPS_NOMINAL)
    D.write_cal_store(str(path), p, t_ns=7, unit_lux=20000.0)
    d, note = cs.load(str(path))
    assert note is None and d["mag_params"] == mag and d["t_ns"] == 7
    assert d["diode_C"][0] == pytest.approx(15500.0 / 20000.0)
    a = _flight_load(path)
    assert a.cal.magcal_done and a.cal.diodecal_done


# ---------------------------------------------------------------------------- the real recording
@pytest.mark.shared
def test_real_recording_meets_the_held_out_target(tmp_path, capsys):
    src = _shared_hitl()
    if not os.path.exists(src):
        pytest.skip("HITL recording %s not found (../shared/data/hitl beside the repo, or set ADCS_SHARED_DIR)" % src)
    js = tmp_path / "f.json"
    out = tmp_path / "adcs_cal"
    assert cli.main(["calibrate-diodes", src, "--json", str(js), "--out", str(out)]) == 0
    d = json.loads(js.read_text())
    assert d["lag_samples"] == 3                          # 0.6 s: 0.3 s loop + 402 ms integration
    assert d["after"]["held_out"]["mean_deg"] <= 4.0      # the target, on rows not fitted
    assert d["after"]["held_out"]["mean_deg"] < d["before"]["held_out"]["mean_deg"]
    assert d["after"]["in_sample"]["mean_deg"] < d["before"]["in_sample"]["mean_deg"]
    assert d["after"]["held_out"]["n_none"] == 0
    # run 4 calibrates, run 5 scores (and the other way round): another tumble, unseen
    rows = list(csv.reader(io.StringIO(open(src).read())))
    header, body = rows[0], rows[1:]
    runs = sorted({r[0] for r in body})
    files = []
    for r in runs:
        files.append(write_csv(tmp_path / ("run%s.csv" % r), [x for x in body if x[0] == r], header))
    for a, b in ((files[0], files[1]), (files[1], files[0])):
        assert cli.main(["calibrate-diodes", a, "--test", b, "--json", str(js), "--out", str(out)]) == 0
        d = json.loads(js.read_text())
        assert d["after"]["held_out"]["mean_deg"] <= 4.0
    a = _flight_load(out)
    assert a.cal.diodecal_done


def test_frame_mapping_matches_the_flight_and_the_board():
    # testbed column j (faces +X, -X, +Y, -Y, +Z, -Z of the cube = PyCubed panel frame P) is
    # flight diode j; B = R_y(+45 deg) P, so the face normals in B are the flight's nominal ones
    import importlib.util
    spec = importlib.util.spec_from_file_location("pycubed_def", os.path.join(REPO, "boards", "pycubed", "pycubed_def.py"))
    pd = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pd)
    np.testing.assert_allclose(D.DCM_BP, np.array(pd.DCM_BP), atol=1e-15)
    faces = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    np.testing.assert_allclose(D.normals(D.ALPHA_NOMINAL, D.EPS_NOMINAL), faces @ D.DCM_BP.T, atol=1e-15)
    from boards.twin import shimpath
    shimpath.activate()
    from adcs import sunsensor
    np.testing.assert_allclose(D.ALPHA_NOMINAL, sunsensor.ALPHA_NOMINAL, atol=1e-15)
    np.testing.assert_allclose(D.EPS_NOMINAL, sunsensor.EPS_NOMINAL, atol=1e-15)
