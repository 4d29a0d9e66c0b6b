"""The flight code on the real interpreter, in the loop (issue 11, item 2): a twin mission's board
traffic is recorded (boards/twin/recorder.py), replayed through firmware/code.py's main() on the
device interpreter (boards/micropython/, boards/replay/), and the flight outputs of the two runs
must agree cycle by cycle within float32 tolerance (boards/twin/replay_compare.py).

Missions (boards/twin/recorder.SHORT_MISSIONS) are short versions of the real one (faster
magnetometer sampling, shorter phase caps; the 24-state one with a gyro outage); recorded at test time, so they follow the flight code.  About 1 min of twin and 1 min of device
time in all.
"""
import os
import pytest

from boards.micropython import interp
from boards.twin import replay_compare as rc
from boards.twin.recorder import SHORT_MISSIONS, record_short_in_subprocess
from tests.twin.devinterp import device_exe

MODES = ["DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF", "POINTING"]
M24 = SHORT_MISSIONS["24-state"]
S33 = SHORT_MISSIONS["33-state"]
# heaps with room to spare: the correctness of the numerics is checked here, the heap budget by
# `adcs bench --only device_heap` (.py needs ~300 KiB for the 33-state filter, frozen ~150 KiB)
HEAP = {"py": 400 * 1024, "mpy": 400 * 1024, "frozen": 256 * 1024}


def _replay(tmp_path, tape, twin_out, form, probe=0, tol=None):
    dev_out = str(tmp_path / ("device_%s.out" % form))
    r = interp.replay(tape, dev_out, form=form, heap=HEAP[form], probe_every=probe)
    assert r.ok, "replay on the device interpreter (%s) ended %s:\n%s\n%s" % (form, r.status, r.stdout[-2000:],
                                                                              r.stderr[-2000:])
    twin, dev = rc.read(twin_out), rc.read(dev_out)
    diff = rc.compare(twin, dev, tol)
    assert diff is None, "%s form: %s" % (form, diff)
    if probe:
        _heap_calibrated(r, form)
    return twin, dev


_TWIN_SUMMARY = {}


def _heap_calibrated(r, form):
    """The twin's heap accountant against the device (issue 11 item 4): the heap in use after the
    cycle's collection, largest over the mission, device vs twin (live arrays + RESIDENT_BYTES,
    boards/twin/heap.py), within -10 % / +15 %: the twin is not optimistic."""
    from boards.twin import heap
    dev = HEAP[form] - r.mem_free_min
    twin = heap.HEAP_BYTES - _TWIN_SUMMARY["s"]["mem_free_min"]
    assert 0.90 * dev <= twin <= 1.15 * dev, "heap in use: twin %d B vs device %d B" % (twin, dev)


def _record(tmp_path, name, **change):
    # in a fresh process: nothing another test left in this one (patched modules, shim state) may
    # change the twin's run
    tape, twin_out = str(tmp_path / "mission.tape"), str(tmp_path / "twin.out")
    s = record_short_in_subprocess(name, tape, twin_out, **change)
    assert not s["config_errors"] and s["faults"] == 0, s
    _TWIN_SUMMARY["s"] = s
    return tape, twin_out, s


# a gyro outage in DIODE_CAL (the filter running): the estimate is held on the last rate, re-acquired
# by TRIAD once the held rate's uncertainty passes hold_reinit_rad (~100 s), and the gyro returns
# (adcs/estimation.py _hold); the replay runs that path on the device interpreter too
GYRO_OUTAGE = {"kind": "gyro_dropout", "t_s": 760.0, "dur_s": 130.0}


def test_24_state_mission_replays_equal_on_the_device(tmp_path):
    device_exe()
    device_exe(frozen=True)
    tape, twin_out, s = _record(tmp_path, "24-state", fault=GYRO_OUTAGE)
    assert [p["mode"] for p in s["timeline"]] == MODES, s["timeline"]
    ev = [e["text"] for e in s["events"]]
    assert any("gyro lost" in e for e in ev) and any("gyro back after 130 s" in e for e in ev), ev
    assert any("initialised by TRIAD (re-inits 1)" in e for e in ev), ev
    for form in ("py", "frozen"):
        twin, dev = _replay(tmp_path, tape, twin_out, form, probe=25 if form == "frozen" else 0)
        assert len(dev) == s["cycles"] and dev.final and dev.mag_params is not None
        assert int(dev.mem_errors[-1]) == 0
    assert [rc.MODE_NAMES[m] for _, m in dev.timeline] == MODES


def test_33_state_simultaneous_filter_replays_equal_on_the_device(tmp_path):
    device_exe()
    device_exe(frozen=True)
    tape, twin_out, s = _record(tmp_path, "33-state")
    assert [p["mode"] for p in s["timeline"]][:1] == ["DIODE_CAL"] and "POINTING" in [p["mode"] for p in s["timeline"]]
    assert "simcal" in s and not s["simcal"]["rejected"], s.get("simcal")   # the 33-state filter flew and was adopted
    for form in ("py", "mpy", "frozen"):
        twin, dev = _replay(tmp_path, tape, twin_out, form, probe=25 if form == "frozen" else 0)
        assert dev.mag_params is not None and dev.C_est is not None


@pytest.mark.parametrize("mission", ["detumble-dnm", "detumble-slow"])
def test_non_monotonic_detumble_replays_equal_on_the_device(tmp_path, mission):
    """The default DETUMBLE law on the device interpreter: 300 s in sunlight, where its predictor
    makes TRIAD attitudes from the raw magnetometer and diodes and the law flies the closed-form
    non-monotonic solve, from 30 deg/s and from 8 deg/s (there the TRIADs' gyro-bias estimate
    solves, adcs.detumble.TriadBias); the dipoles and every other flight output agree with the
    twin cycle by cycle, in the .py and the frozen (flight) form, with no MemoryError."""
    device_exe()
    device_exe(frozen=True)
    tape, twin_out, s = _record(tmp_path, mission)
    assert [p["mode"] for p in s["timeline"]] == ["DETUMBLE"], s["timeline"]
    assert s["config"]["detumble_law"] == "dnm" and s["detumble_triad_fixes"] > 150, s["detumble_triad_fixes"]
    solves = s["detumble_triad_bias_solves"]
    assert (solves == 0) if mission == "detumble-dnm" else (solves >= 5), solves
    # at 8 deg/s the law (tanh gain 3e3 on the momentum) carries the 30-bit rounding of the
    # gyro-carried attitude into the dipoles: up to 5e-5 A m^2 (same with the TriadBias off), so
    # there the dipoles agree to 1e-4 A m^2, a tenth of a DRV8830 step (~1.1e-3 A m^2)
    tol = {"dipole": (1e-4, 2e-3)} if mission == "detumble-slow" else None
    for form in ("py", "frozen"):
        twin, dev = _replay(tmp_path, tape, twin_out, form, tol=tol)
        assert len(dev) == s["cycles"] and int(dev.mem_errors[-1]) == 0


# payload bytes after each tape tag (boards/replay/adcs_board.py); read_* carry data only when ok
_FIXED = {b"t": 8, b"w": 8, b"d": 12, b"c": 0, b"E": 0}
_READ = {b"g": 12, b"m": 12, b"p": 12, b"s": 24}


def _first_record(data, tag):
    k = data.index(b"\n", len(b"ADCSTAPE1\n")) + 1       # past the magic and the JSON header line
    while bytes(data[k:k + 1]) != tag:
        t = bytes(data[k:k + 1])
        k += 1 + (_FIXED[t] if t in _FIXED else 1 + (_READ[t] if data[k + 1] else 0))
    return k


def test_a_difference_is_named_by_cycle_and_field(tmp_path):
    """The comparison can fail: a perturbed device record is reported at its first bad cycle."""
    device_exe()
    tape, twin_out, _ = _record(tmp_path, "33-state", config=dict(S33["config"], diodecal_max_s=60), duration_s=80)
    twin, dev = _replay(tmp_path, tape, twin_out, "py")
    bad = rc.read(str(tmp_path / "device_py.out"))
    bad.q_est[40] = bad.q_est[40] * [1.0, 1.0, 1.0, -1.0]
    d = rc.compare(twin, bad)
    assert d is not None and d.cycle == 40 and d.field == "q_est", d
    bad = rc.read(str(tmp_path / "device_py.out"))
    bad.mode[55] = 5
    d = rc.compare(twin, bad)
    assert d is not None and d.cycle == 55 and d.field == "mode" and "MEKF" in str(d), d
    # a tape whose first wait_until target was changed: the device run stops, naming the call
    data = bytearray(open(tape, "rb").read())
    k = _first_record(data, b"w")
    data[k + 1] ^= 1
    bad_tape = str(tmp_path / "bad.tape")
    open(bad_tape, "wb").write(bytes(data))
    r = interp.replay(bad_tape, str(tmp_path / "bad.out"), form="py", heap=HEAP["py"])
    assert r.status == "divergence" and not r.ok, r
    assert any("wait_until" in x for x in rc.read(str(tmp_path / "bad.out")).stops)


def test_replay_board_is_circuitpython_code():
    """The replay board and its output writer pass the flight-code lint (they run on the device)."""
    from tests.twin import flightlint as fl

    for name in ("adcs_board.py", "flight_out.py"):
        path = os.path.join(interp.REPLAY, name)
        with open(path) as f:
            assert fl.lint_source(f.read(), path, local_modules={"flight_out"}) == []
