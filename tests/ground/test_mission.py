"""`adcs mission` end to end (short): the CLI runs the unchanged flight entry
on the twin, writes the NPZ/JSON/log and prints the timeline and summary."""
import json
import os

import numpy as np

from ground import cli


def test_cli_short_mission(tmp_path, capsys):
    out = tmp_path / "m"
    rc = cli.main(["mission", "--seed", "1", "--duration", "240", "--quick", "--no-progress",
                   "--out", str(out), "--set", "status_every=60"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "Phase timeline" in text and "Summary:" in text and "device heap peak" in text
    s = json.load(open(out / "summary.json"))
    assert s["timeline"][0]["mode"] == "DETUMBLE"
    assert s["cycles"] == 240 and s["ended"] == "duration" and s["faults"] == 0
    assert s["config"]["status_every"] == 60 and s["config"]["magcal_sample_s"] == 10
    a = np.load(out / "mission.npz")
    assert len(a["t_s"]) == 240 and a["q_true"].shape == (240, 4)
    # truth really comes from the simulator: unit quaternions, field magnitude of LEO
    assert np.allclose(np.linalg.norm(a["q_true"], axis=1), 1.0, atol=1e-9)
    B = np.linalg.norm(a["B_body_true"], axis=1)
    assert np.all((B > 15.0) & (B < 65.0))
    log = open(out / "flight_log.txt").read()
    assert "mode BOOT -> DETUMBLE" in log and "DETUMBLE t=" in log


def test_config_file_is_flown(tmp_path, capsys):
    # a config file with errors is refused up front (tests/ground/test_validation.py); a good one is flown
    cfgf = tmp_path / "adcs_config.txt"
    cfgf.write_text("cycle_ms = 500\nsettle_ms = 50\n")
    rc = cli.main(["mission", "--duration-s", "60", "--no-progress", "--out", str(tmp_path / "o"),
                   "--config", str(cfgf)])
    assert rc == 0
    s = json.load(open(tmp_path / "o" / "summary.json"))
    assert s["cycle_ms"] == 500 and s["cycles"] == 120 and s["settle_ms"] == 50 and s["config_errors"] == []


def test_sim_override_reaches_the_simulator(tmp_path):
    rc = cli.main(["mission", "--duration-s", "20", "--no-progress", "--out", str(tmp_path / "o"),
                   "--sim", "attitude.initial=tumbling", "--sim", "sensors.profile=thesis-effective"])
    assert rc == 0
    a = np.load(tmp_path / "o" / "mission.npz")
    # tumbling start: N(0.35, 0.15) rad/s per axis, far above the detumbled ~0.05 rad/s
    assert np.degrees(np.linalg.norm(a["omega_true"][0])) > 8.0


def test_desktop_error_metrics_are_independent():
    from boards.twin import mission as M
    from scipy.spatial.transform import Rotation
    r1 = Rotation.from_rotvec([0.1, -0.2, 0.3])
    r2 = r1 * Rotation.from_rotvec([0.0, 0.0, np.radians(7.0)])
    q1 = np.roll(r1.as_quat(), 1)            # scipy is scalar-last
    q2 = -np.roll(r2.as_quat(), 1)           # sign flip must not matter
    assert abs(M.q_err_deg(q1, q2) - 7.0) < 1e-9
    N = M.diode_normals(M.NOMINAL_ALPHA, M.NOMINAL_EPS)
    s = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    I = np.maximum(0.0, N @ s)[None, :]
    assert M.vec_angle_deg(M.ls_sun_vectors(I, np.ones(6), N), s[None, :])[0] < 1e-6
