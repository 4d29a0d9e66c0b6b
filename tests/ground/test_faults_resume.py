"""`adcs faults --resume`: an interrupted fault campaign keeps the runs it stored and flies only the
missing ones (the runs themselves are faked here; tests/firmware/test_resume.py flies a real one)."""
import json

import pytest

from ground import cli
import ground.cmd_faults as F


def _fake_run(flown):
    def one_run(job):
        flown.append(job["run"])
        return {"run": job["run"], "seed": job["seed"], "fault": job["fault"], "start": job["start"], "ok": True,
                "error": "", "injected": True, "detected": True, "survived": True, "state_lost": 0, "counts_lost": 0,
                "recover_s": 1.0 + job["run"], "att_err_final_deg": 0.5, "duration_s": 300.0, "ended": "duration",
                "finite": True}
    return one_run


def _argv(out, *extra):
    return ["faults", "--classes", "brownout,nack_mag", "--runs", "4", "--duration-s", "300", "--workers", "1",
            "--seed", "5", "--out", str(out)] + list(extra)


def test_resume_flies_only_the_missing_and_keeps_the_store_whole(tmp_path, monkeypatch, capsys):
    flown = []
    monkeypatch.setattr(F, "one_run", _fake_run(flown))
    out = tmp_path / "f"
    assert cli.main(_argv(out)) == 0 and flown == [0, 1, 2, 3]
    full = json.loads((out / "table.json").read_text())["rows"]
    lines = (out / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(x)["key"]["fault"] in ("brownout", "nack_mag") for x in lines)
    (out / "runs.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:20])   # run 2 cut off mid-write
    flown.clear()
    assert cli.main(_argv(out, "--resume")) == 0
    assert flown == [2, 3]
    assert "not a complete run record" in capsys.readouterr().err
    assert json.loads((out / "table.json").read_text())["rows"] == full
    # the store is whole again: four records, each a line of its own, so a second resume flies nothing
    stored = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    assert [r["run"] for r in stored] == [0, 1, 2, 3]
    flown.clear()
    assert cli.main(_argv(out, "--resume")) == 0 and flown == []
    assert "resumed 4 runs" in capsys.readouterr().err


@pytest.mark.parametrize("change", [["--seed", "6"], ["--start", "pointing"], ["--duration-s", "400"]])
def test_resume_refuses_runs_of_other_settings_and_loses_nothing(tmp_path, monkeypatch, capsys, change):
    flown = []
    monkeypatch.setattr(F, "one_run", _fake_run(flown))
    out = tmp_path / "f"
    argv = _argv(out)
    assert cli.main(argv) == 0
    before = (out / "runs.jsonl").read_text()
    flown.clear()
    i = argv.index(change[0]) if change[0] in argv else None
    if i is not None:
        argv[i + 1] = change[1]
    else:
        argv += change
    rc = cli.main(argv + ["--resume"])
    err = capsys.readouterr().err
    assert rc == 2 and "other settings" in err and flown == [], err
    assert (out / "runs.jsonl").read_text() == before


def test_orbit_long_campaign_header_gives_the_length_range(tmp_path, monkeypatch, capsys):
    # one-orbit runs each last their own orbit: the header gives the range, not every length
    flown = []
    base = _fake_run(flown)

    def one_run(job):
        r = base(job)
        r["duration_s"] = 5530.0 + 7.0 * job["run"]
        return r

    monkeypatch.setattr(F, "one_run", one_run)
    out = tmp_path / "f"
    argv = ["faults", "--classes", "brownout,nack_mag", "--runs", "5", "--orbits", "1", "--workers", "1",
            "--seed", "5", "--out", str(out)]
    assert cli.main(argv) == 0 and flown == [0, 1, 2, 3, 4]
    header = json.loads((out / "table.json").read_text())["header"]
    assert "5 runs of 5530-5558 s (1 orbit(s))" in header
    assert "5537" not in header
