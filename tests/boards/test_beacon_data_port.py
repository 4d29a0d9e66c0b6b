"""firmware/lib/adcs/beacon.py on CircuitPython's data port (usb_cdc.data), flown on the twin:
every packed beacon goes out as one frame while a host has the port open, nothing while it has
not, and a port that raises is dropped without touching the flight.  Each case runs in its own
interpreter because beacon.py looks for usb_cdc once, at import."""
import json
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

SCRIPT = r'''
import json, sys, types
mode = sys.argv[1]


class Port:
    def __init__(self):
        self.connected = mode != "closed"
        self.write_timeout = None
        self.frames = []

    def write(self, buf):
        if mode == "raises":
            raise OSError(5, "USB gone")
        self.frames.append(bytes(buf))
        return len(buf)


usb_cdc = types.ModuleType("usb_cdc")
usb_cdc.data = Port()
sys.modules["usb_cdc"] = usb_cdc
from boards.twin.mission import run_mission
from ground.monitor import load_telemetry
r = run_mission(duration_s=40, config={"beacon_every": 5, "status_every": 0})
adcs = r["adcs"]
tlm = load_telemetry()
f = usb_cdc.data.frames
print(json.dumps({"n": len(f), "cycles": adcs.cycle, "timeout": usb_cdc.data.write_timeout,
                  "last_same": bool(f) and f[-1] == bytes(adcs.last_beacon),
                  "seqs": [tlm.decode_beacon(x)["seq"] for x in f],
                  "cycles_in": [tlm.decode_beacon(x)["cycle"] for x in f],
                  "port_errors": adcs.beacon.port_errors, "port_dropped": adcs.beacon.port is None,
                  "faults": adcs.health.faults}))
'''


def _fly(mode):
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], cwd=REPO, capture_output=True, text=True,
                         timeout=300, env=dict(os.environ, PYTHONPATH=REPO, PYTHONWARNINGS="ignore"))
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_every_beacon_goes_out_on_the_data_port():
    r = _fly("open")
    assert r["timeout"] == 0                               # never blocks the loop
    assert r["n"] == len(range(0, r["cycles"], 5)) and r["n"] >= 7
    assert r["seqs"] == list(range(1, r["n"] + 1)) and all(c % 5 == 0 for c in r["cycles_in"])
    assert r["last_same"] and r["port_errors"] == 0


@pytest.mark.parametrize("mode", ["closed", "raises"])
def test_no_host_or_a_failing_port_leaves_the_flight_alone(mode):
    r = _fly(mode)
    assert r["n"] == 0 and r["faults"] == 0 and r["cycles"] >= 35
    assert (r["port_errors"], r["port_dropped"]) == ((1, True) if mode == "raises" else (0, False))
