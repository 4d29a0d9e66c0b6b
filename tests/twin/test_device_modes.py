"""The mode manager's way back from SAFE (adcs/modes.py) on the device interpreter
(build/micropython: 32-bit MicroPython 1.25, CircuitPython's core), from the .py files and
frozen.  The replayed missions (test_device_replay.py) never enter SAFE, so this path is run
here with the manager alone: SAFE resumes the phase it interrupted (POINTING and MEKF: MEKF,
once DETUMBLE has the bias-corrected rate below tau_1; else FINE_DETUMBLE), a watchdog reset's
SAFE knows the saved phase, a calibration still missing comes first.  The same cases on CPython:
tests/firmware/test_resume.py."""
import json
import os
import subprocess

import pytest

from boards.micropython import interp
from tests.twin.devinterp import device_exe

SCRIPT = r"""
import json
from adcs import modes as M


class O:
    pass


class Log:
    def event(self, eid, text):
        pass


cfg = O()
cfg.detumble_exit_deg_s = 15.0
clock = O()
clock.t_ns = 0
cal = O()
cal.magcal_done = True
cal.magcal_failed = False
cal.magcal = None
cal.diodecal_done = True
ctl = O()
ctl.det_rate_deg_s = -1.0
entered = []
mm = M.ModeManager(cfg, clock, Log(), O(), O(), cal, ctl, True, True, entered.append)
out = {}


def back(interrupted, rate):
    mm.set_mode(interrupted, "test")
    mm.enter_safe("MemoryError in read")
    mm.enter_safe("again")
    mm.set_mode(M.DETUMBLE, "SAFE hold over")
    ctl.det_rate_deg_s = rate
    nxt = mm.next_phase()
    mm.set_mode(nxt, "detumbled")
    mm.set_mode(M.DETUMBLE, "test")
    ctl.det_rate_deg_s = 6.0
    return [M.MODE_NAMES[nxt], M.MODE_NAMES[mm.next_phase()]]


out["nominal"] = M.MODE_NAMES[mm.next_phase()]
out["pointing"] = back(M.POINTING, 6.0)
out["mekf"] = back(M.MEKF, 6.0)
out["fine"] = back(M.FINE_DETUMBLE, 6.0)
out["time_cap"] = back(M.POINTING, -1.0)
out["still_fast"] = back(M.POINTING, 20.0)
r = mm.resume(M.POINTING, 0, 0, True)
mm.set_mode(r[0], r[1])
mm.set_mode(M.DETUMBLE, "SAFE hold over")
ctl.det_rate_deg_s = 6.0
out["watchdog"] = [M.MODE_NAMES[r[0]], M.MODE_NAMES[mm.next_phase()]]
r = mm.resume(M.SAFE, 0, 0, True)
mm.set_mode(r[0], r[1])
mm.set_mode(M.DETUMBLE, "SAFE hold over")
ctl.det_rate_deg_s = 6.0
out["watchdog_in_safe"] = [M.MODE_NAMES[r[0]], M.MODE_NAMES[mm.next_phase()]]
mm.set_mode(M.POINTING, "test")
mm.enter_safe("test")
mm.set_mode(M.DETUMBLE, "SAFE hold over")
ctl.det_rate_deg_s = 6.0
cal.diodecal_done = False
out["diodes_missing"] = M.MODE_NAMES[mm.next_phase()]
print("RESULT", json.dumps(out))
"""

WANT = {
    "nominal": "FINE_DETUMBLE",
    "pointing": ["MEKF", "FINE_DETUMBLE"],
    "mekf": ["MEKF", "FINE_DETUMBLE"],
    "fine": ["FINE_DETUMBLE", "FINE_DETUMBLE"],
    "time_cap": ["FINE_DETUMBLE", "FINE_DETUMBLE"],
    "still_fast": ["FINE_DETUMBLE", "FINE_DETUMBLE"],
    "watchdog": ["SAFE", "MEKF"],
    "watchdog_in_safe": ["SAFE", "FINE_DETUMBLE"],
    "diodes_missing": "DIODE_CAL",
}


@pytest.mark.parametrize("frozen", [False, True])
def test_the_way_back_from_safe_on_the_device_interpreter(frozen):
    exe = device_exe(frozen=frozen)
    env = dict(os.environ)
    if frozen:
        env["MICROPYPATH"] = ".frozen:" + os.path.join(interp.REPO, "boards", "twin", "mpy_ulab")
    else:
        env["MICROPYPATH"] = os.path.join(interp.REPO, "firmware", "lib") + ":" + os.path.join(
            interp.REPO, "boards", "twin", "mpy_ulab")
    p = subprocess.run([exe, "-X", "heapsize=256k", "-c", SCRIPT], capture_output=True, text=True, timeout=120,
                       env=env)
    assert p.returncode == 0, (p.stdout[-2000:], p.stderr[-2000:])
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    assert line, p.stdout[-2000:]
    assert json.loads(line[0][7:]) == WANT
