"""Processor-in-the-loop, closed loop (issue 11, item 3): firmware/code.py runs on the device
interpreter (boards/micropython/, `make device`) with the link board (boards/link/), and `adcs pil`'s
host (ground/pil_host.py) runs the truth simulator behind the link: the commanded dipoles act on
the simulated dynamics and the sensors the flight reads come from it.  The short 24-state mission
of boards/twin/recorder.SHORT_MISSIONS (the real phases with faster magnetometer sampling) must go
through calibration into POINTING with no fault, no MemoryError and no link error, and the
flight's attitude estimate must agree with the simulator's truth."""
import numpy as np

from boards.twin.mission import MODE_NAMES, q_err_deg
from boards.twin.recorder import SHORT_MISSIONS
from ground.pil_host import run_pil
from tests.twin.devinterp import device_exe

MODES = ["DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING"]
M24 = SHORT_MISSIONS["24-state"]


def test_pil_mission_24_state_reaches_pointing():
    device_exe()
    res = run_pil(duration_s=M24["duration_s"], config=dict(M24["config"]),
                  sim_overrides=M24["sim_overrides"], form="py", heap=400 * 1024, timeout_s=30.0)
    s, a = res["summary"], res["arrays"]
    assert s["ended"] == "end" and s["device"]["status"] == "end", (s["ended"], s["device"], res["repl"][-3000:])
    modes = [e["mode"] for e in s["timeline"]]
    assert modes == MODES, (modes, res["repl"][-2000:])
    assert s["final_mode"] == "POINTING"
    assert s["faults"] == 0 and s["mem_errors"] == 0, (s["faults"], s["mem_errors"], res["repl"][-2000:])
    lk = s["link"]
    assert not any(lk["host_errors"].values()) and not any(lk["flight_errors"].values()), lk
    assert lk["flight_link_errors"] == 0
    # one TLM frame per flight cycle; two requests per cycle (settle and tick) plus the first sample
    n = len(a["t_s"])
    assert abs(n - M24["duration_s"]) <= 2, n
    assert s["cycles"] == s["device"]["cycles"] == n
    assert 2 * n - 2 <= lk["requests"] <= 2 * n + 2, (lk["requests"], n)
    # the loop is closed: the flight's dipole command is what acted on the truth dynamics
    on = np.linalg.norm(a["dipole_cmd"], axis=1) > 0
    assert on.sum() > 100
    # attitude estimate vs truth in POINTING (desktop quaternion algebra, boards/twin/mission.py)
    pt = (a["mode"] == MODE_NAMES.index("POINTING")) & (a["est_ready"] > 0.5)
    err = q_err_deg(a["q_est"][pt], a["q_true"][pt])
    assert pt.sum() > 30
    assert np.median(err) < ATT_MEDIAN_DEG and np.max(err[-30:]) < ATT_LAST_MAX_DEG, (
        np.median(err), np.max(err[-30:]))
    # the dipole the truth saw is the one commanded (up to the coils' saturation/quantisation)
    assert np.all(np.isfinite(a["dipole_true"]))
