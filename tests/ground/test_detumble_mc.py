"""`adcs detumble-mc` (ground/cmd_detumble_mc.py): the exit replay and settle-time rules, bad
input, and a tiny closed-loop run of the CLI (the full campaign is the README's command)."""
import json
import os

import numpy as np
import pytest

from ground import cli
from ground import cmd_detumble_mc as D


def test_settle_time_needs_the_rate_to_stay_below():
    t = np.arange(0.0, 100.0)
    r = np.where(t < 30, 20.0, 0.5)
    r[40] = 2.0                                   # one bounce above 1 deg/s
    assert D.settle_time(t, r, 1.0, 20.0, 1e30) == 41.0
    assert D.settle_time(t, r, 1.0, 80.0, 1e30) is None
    assert D.settle_time(t, r, 1.0, 80.0, 99.0) == 41.0      # below until the cap


def test_replay_exit_is_the_flight_condition_with_its_hold():
    t = np.arange(0.0, 100.0)
    w_hat = np.where(t < 50, -1.0, 10.0)          # no estimate for 50 s
    mag = np.full(100, 5.0)
    assert D.replay_exit(t, w_hat, mag, 15.0, 30.0) == 80
    mag[60] = 16.5                                # above tau_1 + 1: the hold restarts
    assert D.replay_exit(t, w_hat, mag, 15.0, 30.0) == 91


@pytest.mark.parametrize("extra", [["--laws", "magic"], ["--runs", "0"], ["--cap-h", "100"],
                                   ["--omega0-min-deg-s", "40"], ["--set", "detumble_law"]])
def test_bad_arguments_exit_2(tmp_path, extra, capsys):
    assert cli.main(["detumble-mc", "--out", str(tmp_path)] + extra) == 2
    assert "adcs detumble-mc:" in capsys.readouterr().err


@pytest.mark.slow
def test_tiny_monte_carlo_from_30_deg_s(tmp_path, capsys):
    """One run of the projection law from 30 deg/s, 6 min of DETUMBLE (the CI version; the full
    campaign is `adcs detumble-mc --runs 100 ...`): the true rate falls, the flight's exit
    (replayed) fires only with the true rate below tau_1, and the files exist."""
    cap = 0.5 if os.environ.get("ADCS_FULL") == "1" else 0.12
    rc = cli.main(["detumble-mc", "--runs", "1", "--laws", "projection", "--cap-h", str(cap), "--workers", "1",
                   "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "projection" in out and "below 1 deg/s" in out
    d = json.load(open(tmp_path / "detumble_mc.json"))
    r = d["runs"][0]
    assert r["ok"] and r["w0_deg_s"] == pytest.approx(30.0, abs=0.01)   # first cycle: after the settle
    assert r["w_final_deg_s"] < 0.8 * r["w0_deg_s"]
    if r["t_exit_flight_s"] is not None:
        assert r["w_true_at_exit_deg_s"] < r["tau1_deg_s"]
    for f in ("detumble_mc.csv", "table.txt", "cdf_projection.png", "cdf_all.png"):
        assert (tmp_path / f).stat().st_size > 0


@pytest.mark.slow
def test_study_laws_replace_the_flight_law(tmp_path, capsys):
    """The non-monotonic study laws (ground/dnm_law.py) fly in place of the flight's DETUMBLE law:
    the same seed gives four different tumbles for projection, dnm-own-rate (its own field-rate estimate),
    dnm-truth-rate (the simulator's field rate) and the flight's own dnm (its predictor making
    TRIAD attitudes through a sunlit start), each detumbling."""
    rc = cli.main(["detumble-mc", "--runs", "1", "--laws", "projection,dnm-own-rate,dnm-truth-rate,dnm", "--cap-h", "0.1",
                   "--workers", "1", "--no-plots", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "dnm-truth-rate" in out and "dnm-own-rate" in out
    runs = {r["law"]: r for r in json.load(open(tmp_path / "detumble_mc.json"))["runs"]}
    assert all(r["ok"] and r["w_final_deg_s"] < 0.8 * r["w0_deg_s"] for r in runs.values()), runs
    finals = {round(r["w_final_deg_s"], 6) for r in runs.values()}
    assert len(finals) == 4, runs
    assert runs["dnm"]["triad_fixes"] > 100 and "triad_fixes" not in runs["dnm-own-rate"], runs
