"""Every `adcs` subcommand refuses bad input up front (issue 15): one line naming the value,
what is allowed and where it came from, exit 2, and nothing created; one option vocabulary
across the subcommands with the old spellings kept as deprecated aliases (issue 16)."""
import json
import os

import pytest

from ground import cli
from ground import cmd_montecarlo as MC
from ground import validate as V

# (argv, text the one error line must hold)
CASES = [
    # issue 15's list
    (["mission", "--scenario", "typo.toml"], "scenario file typo.toml does not exist"),
    (["mission", "--scenario", "no/such/dir/x.toml"], "does not exist"),
    (["mission", "--scenario", "pycubed_1x"], "did you mean pycubed_1u?"),
    (["mission", "--sim", "orbit.alt_km_maen=400"], "unknown key orbit.alt_km_maen (did you mean orbit.alt_km_mean?)"),
    (["mission", "--duration", "-5"], "--duration-s -5: must be a finite number > 0 s"),
    (["mission", "--duration-s", "-5"], "--duration-s -5: must be a finite number > 0 s"),
    (["mission", "--orbits", "-1"], "--orbits -1: must be a finite number > 0"),
    (["mission", "--duration-s", "0"], "--duration-s 0: must be"),
    (["mission", "--duration-s", "0.5"], "at least one flight cycle (cycle_ms = 1000)"),
    (["mission", "--config", "/no/such.json"], "--config /no/such.json: no such file"),
    (["mission", "--set", "cycle_mss=200"], "unknown key 'cycle_mss' (did you mean cycle_ms?)"),
    (["mission", "--set", "cycle_ms=10"], "below the minimum 50 (allowed int in [50, 60000])"),
    (["mission", "--set", "start_mode=BOGUS"], "start_mode"),
    (["mission", "--set", "settle_ms=3000"], "'settle_ms' (3000) must be below cycle_ms (1000)"),
    (["mission", "--set", "novalue"], "--set 'novalue': expected KEY=VALUE"),
    (["truth", "--log-every", "0.05", "--out", "t.npz"], "--log-every 0.05: must be a positive multiple of attitude.dt_s"),
    (["montecarlo", "--set", "NOSUCHKEY=1", "--out", "mc"], "--set NOSUCHKEY=1: unknown key 'NOSUCHKEY'"),
    (["montecarlo", "--orbits", "1", "--out", "mc"], "--orbits 1 (5579 s) is too short for the magnetometer calibration"),
    # IGRF table (2020-2030) of the flight
    (["mission", "--sim", "epoch.utc=2015-01-01T00:00:00"], "outside the on-board IGRF table 2020.0-2030.0"),
    (["mission", "--sim", "epoch.utc=2029-12-31T23:00:00"], "ends after 2030.0"),
    (["mission", "--sim", "epoch.utc=2018-01-01T00:00:00"], "pass --igrf-extrapolate to fly it"),
    (["montecarlo", "--epoch", "2015-01-01T00:00:00", "--out", "mc"], "5.00 years before the first epoch 2020.0"),
    # more holes
    (["mission", "--orbits", "nan"], "--orbits nan"),
    (["mission", "--seed", "-1"], "--seed -1: must be an integer in [0, "),
    (["mission", "--sim", "epoch.utc=2021-13-01"], "not an ISO-8601 UTC time"),
    (["mission", "--sim", "sensors.sun.albedo_cloud_sigma=5"], "out of range [0, 2] (--sim)"),
    (["mission", "--sim", "sensors.sun.albedo_grid=/no/such.npy"], "albedo grid file not found: /no/such.npy (--sim)"),
    (["montecarlo", "--sim", "sensors.sun.albedo_grid=/no/such.npy", "--out", "mc"], "albedo grid file not found"),
    (["truth", "--duration-s", "0", "--out", "t.npz"], "--duration-s 0"),
    (["truth", "--orbits", "-2", "--out", "t.npz"], "--orbits -2"),
    (["truth", "--out", "t.txt"], "must be an NPZ file path ending in .npz"),
    (["truth", "--set", "orbit.forces.drag=maybe", "--out", "t.npz"], "orbit.forces.drag = 'maybe' must be true or false"),
    (["montecarlo", "--runs", "0", "--out", "mc"], "--runs 0: must be an integer >= 1"),
    (["montecarlo", "--workers", "0", "--out", "mc"], "--workers 0: must be an integer >= 1"),
    (["montecarlo", "--cycle-ms", "0", "--out", "mc"], "--cycle-ms 0: must be an integer in [50, 60000]"),
    (["montecarlo", "--magcal-samples", "5", "--out", "mc"], "--magcal-samples 5: must be an integer in [12, 2000]"),
    (["montecarlo", "--duration-s", "-1", "--out", "mc"], "--duration-s -1"),
    (["montecarlo", "--epoch", "garbage", "--out", "mc"], "'garbage' is not an ISO-8601 UTC time such as 2025-06-01T00:00:00 (--epoch)"),
    (["montecarlo", "--sim", "sensors.profile=thesis-stated", "--out", "mc"], "set it with --profile"),
    (["montecarlo", "--sim-set", "sensors.sun.albedo_cloud_sigma=5", "--out", "mc"], "out of range [0, 2] (--sim)"),
    (["montecarlo", "--sim", "novalue", "--out", "mc"], "--sim 'novalue': expected KEY=VALUE"),
    (["montecarlo", "--only-run", "12", "--out", "mc"], "--only-run 12: is not a run of --runs 10 (0..9)"),
    (["bench", "--only", "nosuch"], "--only nosuch: matches no benchmark"),
    (["bench", "--repeat", "0"], "--repeat 0: must be an integer >= 1"),
    (["bench-sim", "--duration-s", "0.05"], "must be a positive multiple of attitude.dt_s = 0.1 s"),
    (["deploy", "--drive", "no_such_drive"], "--drive no_such_drive: is not a folder"),
]


@pytest.mark.parametrize("argv,needle", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_refused_up_front_one_line_exit_2_nothing_created(argv, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cfg").mkdir()                      # something that is there before, and only that
    if argv[0] == "mission" and "--out" not in argv:
        argv = argv + ["--out", "m", "--no-progress"]
    assert cli.main(argv) == 2
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if "is deprecated" not in ln]
    assert len(lines) == 1 and lines[0].startswith("adcs %s: " % argv[0]), cap.err
    assert needle in lines[0], lines[0]
    assert cap.out == ""
    assert sorted(os.listdir(tmp_path)) == ["cfg"]  # no output folder, no partial file


def test_bad_config_file_refused_naming_file_and_key(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cfgf = tmp_path / "adcs_config.txt"
    cfgf.write_text("cycle_ms = 500\nsettle_ms = banana\n")
    assert cli.main(["mission", "--config", str(cfgf), "--out", "m"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("adcs mission: --config %s: " % cfgf) and "settle_ms" in err and "banana" in err
    (tmp_path / "bad.json").write_bytes(b"\xff\xfe\x00garbage")
    assert cli.main(["mission", "--config", "bad.json", "--out", "m"]) == 2
    assert "not UTF-8" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "m")


def test_deprecated_spellings_still_work_with_a_note(capsys):
    p = cli.build_parser()
    a = p.parse_args(["mission", "--duration", "60"])
    assert a.duration_s == 60.0 and "--duration is deprecated" in capsys.readouterr().err
    a = p.parse_args(["truth", "--set", "orbit.forces.drag=false", "--duration", "20"])
    assert a.sim == ["orbit.forces.drag=false"] and a.duration_s == 20.0
    assert "--set is deprecated (kept for one release): use --sim" in capsys.readouterr().err
    a = p.parse_args(["montecarlo", "--out", "x", "--sim-set", "a.b=1", "--sim", "c.d=2"])
    assert a.sim_set == ["a.b=1", "c.d=2"] and "--sim-set is deprecated" in capsys.readouterr().err
    a = p.parse_args(["bench-sim", "--duration", "100"])
    assert a.duration_s == 100.0 and "--duration is deprecated" in capsys.readouterr().err
    a = p.parse_args(["mission", "--duration-s", "60", "--sim", "a.b=1", "--set", "cycle_ms=500"])
    assert a.duration_s == 60.0 and a.sim == ["a.b=1"] and a.set == ["cycle_ms=500"]
    assert capsys.readouterr().err == ""              # the new spellings print nothing


def test_one_vocabulary_in_every_subcommand(capsys):
    """Scenario overrides are --sim and lengths in seconds --duration-s everywhere (issue 16 item 4):
    detumble-mc's --sim-set and the --duration of hitl and monitor are deprecated aliases now."""
    p = cli.build_parser()
    a = p.parse_args(["detumble-mc", "--out", "x", "--sim-set", "a.b=1", "--sim", "c.d=2", "--set", "k=1"])
    assert a.sim_set == ["a.b=1", "c.d=2"] and a.set == ["k=1"]
    assert "--sim-set is deprecated (kept for one release): use --sim" in capsys.readouterr().err
    a = p.parse_args(["hitl", "--emulate", "--duration", "10"])
    assert a.duration == 10.0 and "--duration is deprecated (kept for one release): use --duration-s" in \
        capsys.readouterr().err
    a = p.parse_args(["monitor", "--duration", "5"])
    assert a.duration == 5.0 and "--duration is deprecated" in capsys.readouterr().err
    a = p.parse_args(["hitl", "--emulate", "--duration-s", "10"])
    b = p.parse_args(["monitor", "--duration-s", "5"])
    c = p.parse_args(["detumble-mc", "--out", "x", "--sim", "c.d=2"])
    assert a.duration == 10.0 and b.duration == 5.0 and c.sim_set == ["c.d=2"]
    assert capsys.readouterr().err == ""
    # every subcommand that takes scenario or flight-config overrides spells them --sim / --set
    sub = next(x for x in p._actions if x.__class__.__name__ == "_SubParsersAction")
    for name, sp in sub.choices.items():
        opts = {o for act in sp._actions for o in act.option_strings if act.help != "==SUPPRESS=="}
        assert not opts & {"--sim-set", "--duration", "--scenario-set"}, (name, opts)


def test_montecarlo_identity_is_the_same_for_old_and_new_spellings():
    """--resume compares run identities: the same overrides under the old spelling (--sim-set) and
    the new (--sim) give the same identity, and the flight-config values parse as before."""
    p = cli.build_parser()
    old = p.parse_args(["montecarlo", "--out", "x", "--sim-set", "sensors.sun.albedo_cloud_sigma=0.3",
                        "--set", "diodecal_max_s=3600", "--set", "pointing_axis=[0,0,1]", "--set", "use_albedo=false"])
    new = p.parse_args(["montecarlo", "--out", "x", "--sim", "sensors.sun.albedo_cloud_sigma=0.3",
                        "--set", "diodecal_max_s=3600", "--set", "pointing_axis=[0,0,1]", "--set", "use_albedo=false"])
    ids = []
    for a in (old, new):
        extra, sim_extra = MC._parse_set(a.set), MC._parse_set(a.sim_set, "--sim")
        ids.append(MC._run_identity(a, extra, {"head": "abc", "dirty_files": []}, sim_extra))
    assert ids[0] == ids[1]
    assert ids[0]["extra"] == {"diodecal_max_s": 3600, "pointing_axis": "[0,0,1]", "use_albedo": False}
    assert ids[0]["sim_extra"] == {"sensors.sun.albedo_cloud_sigma": 0.3}


def test_value_syntax():
    assert V.parse_value("5") == 5 and V.parse_value("0.3") == 0.3 and V.parse_value("true") is True
    assert V.parse_value("[0, 0, 1]") == [0, 0, 1] and V.parse_value('"a b"') == "a b"
    assert V.parse_value("[0, 0, 1]", toml=False) == "[0, 0, 1]"
    assert V.parse_value("2021-01-01T00:00:00") == "2021-01-01T00:00:00"     # not a TOML datetime
    assert V.parse_value("MAG_CAL") == "MAG_CAL"


def test_short_campaign_allowed_with_the_flag_and_igrf_extrapolation_with_its_flag(capsys):
    p = cli.build_parser()
    a = p.parse_args(["montecarlo", "--out", "x", "--orbits", "1", "--allow-short"])
    MC.check(a, {}, {})
    a = p.parse_args(["montecarlo", "--out", "x", "--orbits", "1", "--set", "start_mode=DIODE_CAL"])
    MC.check(a, {"start_mode": "DIODE_CAL"}, {})        # no magnetometer calibration asked for: fine
    a = p.parse_args(["montecarlo", "--out", "x", "--magcal-samples", "60", "--set", "magcal_sample_s=10",
                      "--orbits", "1"])
    MC.check(a, {"magcal_sample_s": 10}, {})           # 600 s of MAG_CAL fits in one orbit
    a = p.parse_args(["montecarlo", "--out", "x", "--epoch", "2015-01-01T00:00:00", "--igrf-extrapolate"])
    MC.check(a, {}, {})
    assert "flying anyway (--igrf-extrapolate)" in capsys.readouterr().err
    from ground import cmd_mission

    a = p.parse_args(["mission", "--sim", "epoch.utc=2018-06-01T00:00:00", "--igrf-extrapolate", "--quick",
                      "--set", "cycle_ms=500"])
    cfg, sim_over, dur = cmd_mission.check(a)
    assert cfg["cycle_ms"] == 500 and cfg["magcal_samples"] == 60 and sim_over["epoch.utc"].startswith("2018")
    assert "years before the first epoch 2020.0; flying anyway" in capsys.readouterr().err
    # past 2030 the truth simulator has no field either: refused even with the flag
    a = p.parse_args(["mission", "--sim", "epoch.utc=2031-06-01T00:00:00", "--igrf-extrapolate"])
    with pytest.raises(V.UsageError, match="truth simulator's IGRF-14 .brahe. ends there"):
        cmd_mission.check(a)


def test_igrf_span_reads_the_flight_table():
    assert V.igrf_epochs() == [2020.0, 2025.0, 2030.0]
    assert V.igrf_span("2021-01-01T00:00:00", 3 * 5600, False) == 0.0
    with pytest.raises(V.UsageError, match="ends after 2030.0"):
        V.igrf_span("2029-12-31T23:00:00", 7200, False)


def test_valid_mission_with_new_spellings_flies(tmp_path):
    out = tmp_path / "m"
    rc = cli.main(["mission", "--duration-s", "20", "--no-progress", "--out", str(out), "--set", "status_every=10",
                   "--sim", "attitude.initial=tumbling"])
    assert rc == 0
    s = json.load(open(out / "summary.json"))
    assert s["cycles"] == 20 and s["config"]["status_every"] == 10 and s["config_errors"] == []
