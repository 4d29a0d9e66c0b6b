"""Processor-in-the-loop, closed loop (issue 11, item 3): firmware/code.py runs on the device
interpreter (boards/micropython/, `make device`) with the link board (boards/link/), and `adcs pil`'s
host (ground/pil_host.py) runs the truth simulator behind the link: the commanded dipoles act on
the simulated dynamics and the sensors the flight reads come from it.  The short 24-state mission
of boards/twin/recorder.SHORT_MISSIONS (the real phases with faster magnetometer sampling) must go
through calibration into POINTING with no fault, no MemoryError and no link error, and the
flight's attitude estimate must agree with the simulator's truth.  And the PIL mission is the SIL
mission: the host repeats the flight's coil calls and samples the sensors when the flight reads
them, so for the same seed the simulator's noise stream is the twin's (`adcs mission`), and the
flight outputs agree with a twin run cycle by cycle within the replay tolerances
(boards/twin/replay_compare.TOL).  About 10 s of PIL and 25 s of twin (recorded in a fresh
process)."""
import numpy as np

from boards.twin import replay_compare as rc
from boards.twin.mission import MODE_NAMES, q_err_deg
from boards.twin.recorder import SHORT_MISSIONS, record_short_in_subprocess
from ground.pil_host import run_pil
from tests.twin.devinterp import device_exe

MODES = ["DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING"]
M24 = SHORT_MISSIONS["24-state"]
# attitude error against truth (deg); measured 2026-12-17: MEKF mean 0.60, POINTING median 0.74,
# max 1.37 (the twin's run of the same mission: the same to 0.001 deg)
ATT_MEDIAN_DEG = 1.5
ATT_MAX_DEG = 3.0


def test_pil_mission_24_state_reaches_pointing(tmp_path):
    device_exe()
    res = run_pil(duration_s=M24["duration_s"], config=dict(M24["config"]),
                  sim_overrides=M24["sim_overrides"], form="py", heap=400 * 1024, timeout_s=30.0)
    s, a = res["summary"], res["arrays"]
    assert s["ended"] == "end" and s["device"]["status"] == "end", (s["ended"], s["device"], res["repl"][-3000:])
    modes = [e["mode"] for e in s["timeline"]]
    assert modes == MODES, (modes, res["repl"][-2000:])
    assert s["final_mode"] == "POINTING"
    texts = [e["text"] for e in s["events"]]          # from the device's REPL lines
    assert any(t.startswith("magnetometer calibrated") for t in texts), texts
    assert any(t.startswith("diodes calibrated") for t in texts), texts
    assert s["faults"] == 0 and s["mem_errors"] == 0, (s["faults"], s["mem_errors"], res["repl"][-2000:])
    lk = s["link"]
    assert not any(lk["host_errors"].values()) and not any(lk["flight_errors"].values()), lk
    assert lk["flight_link_errors"] == 0
    # one TLM frame per flight cycle; three requests per cycle (settle, sample, tick) plus the first
    n = len(a["t_s"])
    assert abs(n - M24["duration_s"]) <= 2, n
    assert s["cycles"] == s["device"]["cycles"] == n
    assert 3 * n - 2 <= lk["requests"] <= 3 * n + 2, (lk["requests"], n)
    # the loop is closed: the flight's dipole command is what acted on the truth dynamics
    on = np.linalg.norm(a["dipole_cmd"], axis=1) > 0
    assert on.sum() > 100
    # attitude estimate vs truth in POINTING (desktop quaternion algebra, boards/twin/mission.py)
    pt = (a["mode"] >= MODE_NAMES.index("MEKF")) & (a["est_ready"] > 0.5)
    err = q_err_deg(a["q_est"][pt], a["q_true"][pt])
    assert pt.sum() > 60
    assert np.median(err) < ATT_MEDIAN_DEG and np.max(err) < ATT_MAX_DEG, (np.median(err), np.max(err))

    # the same mission on the twin (SIL), in a fresh process: the same flight outputs, cycle by cycle
    twin_out = str(tmp_path / "twin.out")
    ts = record_short_in_subprocess("24-state", str(tmp_path / "m.tape"), twin_out)
    tw = rc.read(twin_out)
    assert len(tw) == n, (len(tw), n)
    assert [e["mode"] for e in ts["timeline"]] == modes
    assert np.allclose([e["t_s"] for e in ts["timeline"]], [e["t_s"] for e in s["timeline"]], atol=1.0)
    assert np.array_equal(tw.mode, a["mode"].astype(int))
    dq = rc.q_angle_deg(tw.q_est, a["q_est"])
    k = int(np.argmax(dq))
    assert dq[k] <= rc.TOL["q_est"], "cycle %d: q_est differs from the twin's by %.4f deg" % (k, dq[k])
    ab, rel = rc.TOL["dipole"]
    bad = np.abs(tw.dipole - a["dipole_cmd"]) > ab + rel * np.abs(tw.dipole)
    assert not bad.any(), "cycle %d: dipole differs from the twin's" % np.nonzero(bad.any(axis=1))[0][0]
    assert abs(ts["att_err_deg_POINTING"]["mean"] - s["att_err_deg_POINTING"]["mean"]) < 0.01
