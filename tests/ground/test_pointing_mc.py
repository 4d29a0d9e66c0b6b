"""`adcs pointing-mc` (ground/cmd_pointing_mc.py) and the Sun-pointing score of a mission
(boards/twin/mission.py sun_pointing_metrics) on synthetic records with known answers; bad input.
The campaign itself is the README's command (a full mission per run)."""
import math
import types

import numpy as np
import pytest

from boards.twin.mission import sun_pointing_metrics
from ground import cli
from ground import cmd_pointing_mc as PM


def _record(n, orbit, err_deg, lit, mode=None, dip=None):
    t = np.arange(float(n))
    e = np.radians(err_deg)
    sun = np.stack([np.sin(e), np.zeros(n), np.cos(e)], axis=1)      # axis +Z -> error = err_deg
    return {"t_s": t, "mode": np.full(n, 6.0) if mode is None else mode, "sun_body_true": sun,
            "lit_true": lit.astype(float), "dipole_true": np.zeros((n, 3)) if dip is None else dip}


def test_sun_pointing_metrics_known_record():
    orbit = 1000.0
    n = 3000
    t = np.arange(float(n))
    err = np.where(t < 300, 40.0, 1.0)                    # acquired at 300 s (held 600 s after)
    lit = ~((t % orbit) > 800)                            # eclipse 800-999 of each orbit
    err = np.where((t >= 2000) & (t < 2050), 10.0, err)   # out for 50 s after the eclipse exit at 2000 s
    err = np.where((t > 2900) & (t <= 2999), 7.0, err)
    dip = np.zeros((n, 3))
    dip[::2, 0] = 0.0142 * 2.0                            # 2 V on coil x every other cycle
    coils = types.SimpleNamespace(m_per_volt=np.array([0.0142] * 3), r=np.array([45.0] * 3))
    cfg = types.SimpleNamespace(cycle_ms=1000, settle_ms=100)
    sp = sun_pointing_metrics(_record(n, orbit, err, lit, dip=dip), np.array([0, 0, 1.0]), orbit, coils, cfg)
    assert sp["entry_s"] == 0.0 and sp["acquire_s"] == 300.0
    w = sp["lit_after_1orbit"]
    sel = (t >= orbit) & lit
    assert w["n"] == int(sel.sum())
    assert w["mean"] == pytest.approx(float(np.mean(err[sel])), rel=1e-9)
    assert w["max"] == pytest.approx(10.0, abs=1e-9)
    assert sp["reacquire_s"] == [0.0, 50.0]               # eclipse exits at 1000 s (on target) and 2000 s
    # energy: (2 V)^2 / 45 ohm x 0.9 s on every other cycle, over 3 orbits
    assert sp["coil_Wh_per_orbit"] == pytest.approx(4.0 / 45.0 * 0.9 * 1500 / 3600.0 / 3.0, rel=1e-6)
    assert sp["duty"] == pytest.approx(0.5)


def test_sun_pointing_metrics_never_acquired_and_short():
    n = 500
    t = np.arange(float(n))
    mode = np.where(t < 100, 5.0, 6.0)
    coils = types.SimpleNamespace(m_per_volt=np.array([0.0142] * 3), r=np.array([45.0] * 3))
    cfg = types.SimpleNamespace(cycle_ms=1000, settle_ms=100)
    sp = sun_pointing_metrics(_record(n, 1000.0, np.full(n, 30.0), np.ones(n, bool), mode=mode),
                              np.array([0, 0, 1.0]), 1000.0, coils, cfg)
    assert sp["entry_s"] == 100.0 and sp["acquire_s"] is None and sp["lit_after_1orbit"] == {"n": 0}
    assert sun_pointing_metrics(_record(n, 1000.0, np.full(n, 30.0), np.ones(n, bool), mode=np.full(n, 5.0)),
                                np.array([0, 0, 1.0]), 1000.0, coils, cfg) is None


def test_residual_draw_is_seeded_uniform_within_bounds():
    a = PM.residual_for(123, 2e-3)
    assert a == PM.residual_for(123, 2e-3) and a != PM.residual_for(124, 2e-3)
    draws = np.array([PM.residual_for(s, 2e-3) for s in range(300)])
    assert np.all(np.abs(draws) <= 2e-3) and np.abs(draws).max() > 1.8e-3
    assert abs(draws.mean()) < 2e-4 and draws.std() == pytest.approx(2e-3 / math.sqrt(3), rel=0.15)


@pytest.mark.parametrize("argv, word", [
    (["--runs", "0"], "--runs"), (["--orbits", "-1"], "--orbits"), (["--residual", "2"], "--residual"),
    (["--set", "pointing_k_sun=5"], "pointing_k_sun"), (["--set", "pointing_law=wobble"], "pointing_law")])
def test_bad_input_exits_2_naming_it(argv, word, tmp_path, capsys):
    rc = cli.main(["pointing-mc", "--out", str(tmp_path / "o")] + argv)
    err = capsys.readouterr().err
    assert rc == 2 and word in err, err
    assert not (tmp_path / "o").exists()


def test_start_pointing_closed_loop_meets_the_sunlit_target(tmp_path):
    """Closed loop on the twin (the unchanged flight code; thesis-stated noise; a residual dipole drawn
    U(+-2e-3) A m^2 per axis; gravity-gradient, aero and SRP torques; the DRV8830 chain): booted into
    MEKF with the true calibrations in the store and at rest (``--start pointing``), the flight is
    in POINTING within 15 minutes, stays there, and from entry + 1 orbit holds the Sun axis within
    the issue's sunlit targets (mean <= 2 deg, p95 <= 5 deg) with the estimate (not truth) in the loop."""
    import json

    out = tmp_path / "mc"
    rc = cli.main(["pointing-mc", "--start", "pointing", "--runs", "1", "--orbits", "1.45", "--seed", "1",
                   "--workers", "1", "--no-plots", "--out", str(out)])
    assert rc == 0
    r = json.loads((out / "pointing_mc.json").read_text())["runs"][0]
    assert r["ok"] and r["final_mode"] == "POINTING", r
    assert r["pointing_entry_s"] < 900.0
    assert r["n_lit"] > 300, r                                # sunlit cycles scored after entry + 1 orbit
    assert r["err_mean_deg"] <= 2.0 and r["err_p95_deg"] <= 5.0, r
    assert r["acquire_s"] is not None and r["acquire_s"] < 5400.0, r


def _fake_run(flown):
    def one_run(job):
        flown.append(job["run"])
        return {"run": job["run"], "seed": job["seed"], "ok": True, "n_lit": 10, "err_mean_deg": 1.0 + job["run"],
                "err_p95_deg": 2.0, "err_max_deg": 3.0, "residual_Am2": job["residual"], "reacquire_s": [10.0]}
    return one_run


def test_runs_stored_one_by_one_and_resume_flies_only_the_missing(tmp_path, monkeypatch, capsys):
    """OUT/runs.jsonl holds a line per finished run; --resume keeps them (even after a line cut off
    mid-write) and flies only the rest; the same rows as one uninterrupted campaign."""
    flown = []
    monkeypatch.setattr(PM, "one_run", _fake_run(flown))
    out = tmp_path / "o"
    argv = ["pointing-mc", "--runs", "4", "--workers", "1", "--no-plots", "--seed", "3", "--out", str(out)]
    assert cli.main(argv) == 0 and flown == [0, 1, 2, 3]
    full = (out / "pointing_mc.json").read_text()
    lines = (out / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 4
    (out / "runs.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:17])   # run 2 cut off mid-write
    flown.clear()
    assert cli.main(argv + ["--resume"]) == 0
    assert flown == [2, 3]
    assert "not a complete run record" in capsys.readouterr().err
    import json
    a, b = json.loads(full), json.loads((out / "pointing_mc.json").read_text())
    assert a["runs"] == b["runs"]
    # the store is whole again (the cut line dropped, each record a line of its own): a second
    # resume flies nothing
    assert [json.loads(x)["run"] for x in (out / "runs.jsonl").read_text().splitlines()] == [0, 1, 2, 3]
    flown.clear()
    assert cli.main(argv + ["--resume"]) == 0 and flown == []


def test_resume_refuses_runs_of_other_settings(tmp_path, monkeypatch, capsys):
    flown = []
    monkeypatch.setattr(PM, "one_run", _fake_run(flown))
    out = tmp_path / "o"
    base = ["pointing-mc", "--runs", "2", "--workers", "1", "--no-plots", "--out", str(out)]
    assert cli.main(base) == 0
    before = (out / "runs.jsonl").read_text()
    flown.clear()
    rc = cli.main(base + ["--resume", "--filter", "simultaneous"])
    err = capsys.readouterr().err
    assert rc == 2 and "other settings" in err and "filter" in err and flown == []
    assert (out / "runs.jsonl").read_text() == before          # nothing lost
