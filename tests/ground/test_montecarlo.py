"""`adcs montecarlo` end to end through the CLI on a tiny Monte Carlo (short runs, 1 worker)."""
import csv
import json
import os

import pytest

from ground import cli
from ground import cmd_montecarlo as MC

# a few hundred seconds starting in DIODE_CAL: enough for TRIAD, filter steps and every output
TINY = ["--duration-s", "60", "--workers", "1", "--set", "start_mode=DIODE_CAL"]


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc")
    rc = cli.main(["montecarlo", "--runs", "2", "--seed", "7", "--out", str(out)] + TINY)
    return rc, out


def test_seeds_derived_and_distinct():
    s = [MC.run_seed(7, i) for i in range(5)]
    assert len(set(s)) == 5 and s == [MC.run_seed(7, i) for i in range(5)]
    assert MC.run_seed(8, 0) != MC.run_seed(7, 0)


def test_end_to_end_outputs(tiny_run):
    rc, out = tiny_run
    assert rc == 0
    for f in ("table.txt", "table.json", "runs.json", "runs.csv"):
        assert os.path.getsize(os.path.join(out, f)) > 0, f
    rows = _read_csv(os.path.join(out, "runs.csv"))
    assert [r["run"] for r in rows] == ["0", "1"]
    assert set(MC.RUN_INFO_KEYS) | set(MC.PER_RUN_KEYS) <= set(rows[0])
    assert all(r["ok"] == "True" for r in rows), [r["error"] for r in rows]
    runs = json.load(open(os.path.join(out, "runs.json")))
    assert runs[0]["seed"] == MC.run_seed(7, 0)
    for r in runs:
        # the estimator started in DIODE_CAL: a TRIAD error and a final error exist and are angles
        assert 0.0 <= r["att_initial_exact_deg"] <= 180.0
        assert 0.0 <= r["att_final_exact_deg"] <= 180.0
        assert r["field_phase"] == "all" and r["cycles"] >= 59
    tab = json.load(open(os.path.join(out, "table.json")))
    names = [r["row"] for r in tab["table"]["thesis"]]
    assert names[0] == "Magnetic field vector" and tab["table"]["thesis"][0]["thesis_final"] == [0.26, 0.09]
    assert tab["meta"]["n_ok"] == 2 and tab["meta"]["n_failed"] == 0
    assert tab["table"]["thesis"][2]["initial"]["n"] == 2
    txt = open(os.path.join(out, "table.txt")).read()
    assert "8.04 (3.24) -> 0.26 (0.09)" in txt and "Honest version" in txt
    pngs = sorted(os.listdir(os.path.join(out, "plots")))
    for f in ("fig5_3_field_error_hist.png", "fig5_4_diode_params.png", "fig5_5_attitude_bias.png"):
        assert f in pngs
        with open(os.path.join(out, "plots", f), "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_only_run_reflies_one_run_of_the_set(tiny_run, tmp_path):
    """--only-run K flies run K alone, with the seed and the result it has in the full set, and its plots."""
    _, out = tiny_run
    full = json.load(open(os.path.join(out, "runs.json")))
    assert cli.main(["montecarlo", "--runs", "2", "--seed", "7", "--only-run", "1", "--out", str(tmp_path)] + TINY) == 0
    one = json.load(open(os.path.join(tmp_path, "runs.json")))
    assert [r["run"] for r in one] == [1] and one[0]["seed"] == full[1]["seed"]
    for k in MC.PER_RUN_KEYS:
        assert one[0][k] == full[1][k], k
    assert "fig5_5_attitude_bias.png" in os.listdir(os.path.join(tmp_path, "plots"))
    assert os.path.exists(os.path.join(tmp_path, "plots", "run1_record.npz"))
    assert json.load(open(os.path.join(tmp_path, "table.json")))["meta"]["only_run"] == 1


@pytest.mark.parametrize("extra", [["--only-run", "2"], ["--only-run", "-1"], ["--only-run", "0", "--resume"]])
def test_only_run_outside_the_set_refused(tmp_path, extra, capsys):
    assert cli.main(["montecarlo", "--runs", "2", "--out", str(tmp_path)] + extra + TINY) == 2
    assert "--only-run" in capsys.readouterr().err


def test_simultaneous_run_writes_the_magnetometer_figure(tmp_path):
    """The simultaneous filter's run 0 gets Figs. 5.7-5.9 (magnetometer parameters vs truth)."""
    rc = cli.main(["montecarlo", "--runs", "1", "--seed", "7", "--filter", "simultaneous",
                   "--out", str(tmp_path)] + TINY)
    assert rc == 0
    pngs = os.listdir(os.path.join(tmp_path, "plots"))
    assert "fig5_7-9_mag_params.png" in pngs, pngs
    with open(os.path.join(tmp_path, "plots", "fig5_7-9_mag_params.png"), "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_results(tiny_run, tmp_path):
    _, out = tiny_run
    rc = cli.main(["montecarlo", "--runs", "1", "--seed", "7", "--out", str(tmp_path), "--no-plots"] + TINY)
    assert rc == 0
    a = json.load(open(os.path.join(out, "runs.json")))[0]
    b = json.load(open(os.path.join(tmp_path, "runs.json")))[0]
    for k in MC.PER_RUN_KEYS:
        assert a[k] == b[k], k


def test_bad_config_refused_before_flying(tmp_path, capsys):
    # issue 15: it used to fly every run with the bad key, fail them all and write a table of misses
    out = tmp_path / "mc"
    rc = cli.main(["montecarlo", "--runs", "1", "--seed", "1", "--out", str(out), "--no-plots",
                   "--duration-s", "5", "--workers", "1", "--set", "no_such_key=1"])
    assert rc == 2 and "no_such_key" in capsys.readouterr().err and not out.exists()


def test_failed_run_is_listed_in_the_table():
    args = cli.build_parser().parse_args(["montecarlo", "--out", "x", "--runs", "2"])
    ok = {"run": 0, "seed": 1, "ok": True, "error": "", "wall_s": 1.0}
    bad = {"run": 1, "seed": 2, "ok": False, "error": "RuntimeError: boom", "wall_s": 2.0}
    _tab, lines = MC.tables([ok, bad], args)
    text = "\n".join(lines)
    assert "failed runs: 1" in text and "run 1 (seed 2) failed: RuntimeError: boom" in text


def test_bad_arguments():
    with pytest.raises(SystemExit):
        cli.main(["montecarlo", "--runs", "1", "--out", "x", "--filter", "bogus"])
    assert cli.main(["montecarlo", "--runs", "0", "--out", "/tmp/unused_mc"]) == 2


def test_summarize_partial_reproduces_table(tiny_run, tmp_path):
    """--summarize rebuilds the same table from runs_partial.jsonl (an interrupted Monte Carlo)."""
    import shutil

    _, out = tiny_run
    shutil.copy(os.path.join(out, "runs_partial.jsonl"), tmp_path)
    assert cli.main(["montecarlo", "--out", str(tmp_path), "--summarize", "--seed", "7"] + TINY[:2]) == 0
    a = json.load(open(os.path.join(out, "table.json")))["table"]
    b = json.load(open(os.path.join(tmp_path, "table.json")))["table"]
    assert a["thesis"] == b["thesis"] and a["honest"] == b["honest"]
    assert cli.main(["montecarlo", "--out", str(tmp_path / "empty"), "--summarize"]) == 2


def test_resume_flies_only_missing_runs(tmp_path, monkeypatch):
    """--resume keeps the finished runs of an interrupted Monte Carlo and flies the rest; a
    different set-up or code commit is refused, naming what differs."""
    monkeypatch.setattr(MC, "_git_state", lambda: {"head": "abc123", "dirty_files": []})
    out = str(tmp_path)
    assert cli.main(["montecarlo", "--runs", "2", "--seed", "7", "--out", out, "--no-plots"] + TINY) == 0
    part = os.path.join(out, "runs_partial.jsonl")
    lines = open(part).read().splitlines()
    first = json.loads(lines[0])
    with open(part, "w") as f:                     # "interrupted": one run finished, one line cut short
        f.write(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])
    assert cli.main(["montecarlo", "--runs", "3", "--seed", "7", "--out", out, "--no-plots", "--resume"] + TINY) == 0
    runs = json.load(open(os.path.join(out, "runs.json")))
    assert [r["run"] for r in runs] == [0, 1, 2] and all(r["ok"] for r in runs)
    kept = [r for r in runs if r["run"] == first["run"]][0]
    assert kept["wall_s"] == first["wall_s"]      # the finished run was kept, not flown again
    assert len(open(part).read().splitlines()) == 3
    # another seed, or another commit: refused
    assert cli.main(["montecarlo", "--runs", "3", "--seed", "8", "--out", out, "--no-plots", "--resume"] + TINY) == 2
    monkeypatch.setattr(MC, "_git_state", lambda: {"head": "def456", "dirty_files": []})
    assert cli.main(["montecarlo", "--runs", "3", "--seed", "7", "--out", out, "--no-plots", "--resume"] + TINY) == 2
    assert cli.main(["montecarlo", "--runs", "3", "--seed", "7", "--out", str(tmp_path / "none"), "--resume"]
                    + TINY) == 2


def test_sim_reaches_the_simulator_and_the_identity(tmp_path):
    # --sim overrides the truth scenario (here a higher orbit: a longer period in the run's record) and
    # is part of the run identity only when given (older run_identity.json files stay comparable)
    rc = cli.main(["montecarlo", "--runs", "1", "--seed", "1", "--out", str(tmp_path), "--no-plots",
                   "--duration-s", "5", "--workers", "1", "--set", "start_mode=DIODE_CAL",
                   "--sim", "orbit.alt_km_mean=800"])
    assert rc == 0
    rows = _read_csv(os.path.join(tmp_path, "runs.csv"))
    assert rows[0]["ok"] == "True" and float(rows[0]["orbit_period_s"]) > 5900      # 421 km: ~5580 s
    ident = json.load(open(os.path.join(tmp_path, "run_identity.json")))
    assert ident["sim_extra"] == {"orbit.alt_km_mean": 800}
    assert json.load(open(os.path.join(tmp_path, "table.json")))["meta"]["sim_set"] == ["orbit.alt_km_mean=800"]
    assert cli.main(["montecarlo", "--runs", "1", "--out", str(tmp_path), "--sim", "novalue"]) == 2
    args = type("A", (), {k: None for k in MC._IDENTITY_ARGS})()
    assert "sim_extra" not in MC._run_identity(args, {}, None)
