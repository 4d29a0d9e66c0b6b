"""Issue 15 items 2-4 on the application: what survives a reset (adcs/checkpoint.py, the
calibration store), where the ADCS resumes, the watchdog, safe mode and the MemoryError path ending
in SAFE with the coils off, on a scripted board; then resets on the twin against the truth
simulator (boards/twin/mission.py reboots, boards/twin/faults.py injects) and a small fault
campaign (adcs faults)."""
import json
import os

import pytest

from adcs import app as A
from adcs import calstore, checkpoint, config, persist
from tests.firmware.test_app import NS, ScriptedBoard


def make(board, path, **cfg):
    c = config.Config(dict({"status_every": 0, "cal_path": str(path)}, **cfg))
    assert c.errors == []
    return A.ADCS(board, c, log=None)


def _store(tmp_path):
    return tmp_path / "adcs_cal"


def test_reset_in_pointing_resumes_in_mekf_with_counters_and_bias(tmp_path):
    path = _store(tmp_path)
    a = make(ScriptedBoard(), path)
    a.cal.magcal_done = a.cal.diodecal_done = True
    a.cal.mag_params = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.5, -0.5, 1.0]
    a.cal.save(a.clock.t_ns)
    a.modes.set_mode(A.POINTING, "test")
    a.health.faults, a.health.mem_errors, a.sense.read_errors, a.slips = 7, 2, 11, 3
    a.modes.pointing_aborts = 1
    a.est.ready = True
    for i, v in enumerate((1e-3, -2e-3, 5e-4)):
        a.est.bias_est[i] = v
    a.ckpt.save(a, a.clock.t_ns)
    b = make(ScriptedBoard(), path)            # the reset: everything rebuilt from the store
    assert b.mode == A.MEKF                    # POINTING re-acquires: a new filter, TRIAD
    assert (b.faults, b.mem_errors, b.read_errors, b.slips) == (7, 2, 11, 3)
    assert b.modes.pointing_aborts == 1 and b.ckpt.boots == 2
    assert b.cal.magcal_done and b.cal.diodecal_done
    assert b.est.bias_init == pytest.approx((1e-3, -2e-3, 5e-4), rel=1e-6)     # float32 in the record
    assert any("resumed after reset" in e[2] for e in b.events)


def test_reset_in_diode_cal_does_not_repeat_the_magnetometer_calibration(tmp_path):
    path = _store(tmp_path)
    a = make(ScriptedBoard(), path)
    a.cal.apply_mag_params([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.5, -0.5, 1.0])
    a.cal.save(a.clock.t_ns)
    a.modes.set_mode(A.DIODE_CAL, "test")
    a.run(max_cycles=2)                        # the checkpoint saves on the mode change
    b = make(ScriptedBoard(), path)
    assert b.mode == A.DIODE_CAL and b.cal.magcal_done
    # the store lost (a new drive): the later phase without its calibration goes back to MAG_CAL
    for f in os.listdir(tmp_path):
        if f.startswith("adcs_cal."):
            os.remove(tmp_path / f)
    c = make(ScriptedBoard(), path)
    assert c.mode == A.MAG_CAL


def test_a_magcal_given_up_is_not_retried_after_a_reset(tmp_path):
    path = _store(tmp_path)
    a = make(ScriptedBoard(), path)
    a.cal.magcal_failed = True
    a.cal.save(a.clock.t_ns)
    a.modes.set_mode(A.FINE_DETUMBLE, "test")
    a.run(max_cycles=1)
    b = make(ScriptedBoard(), path)
    assert b.cal.magcal_failed and b.mode == A.FINE_DETUMBLE


def test_a_corrupt_calibration_copy_uses_its_mirror_not_an_older_calibration(tmp_path):
    # calstore.save mirrors (both slots hold the newest record): one copy corrupted at rest,
    # the boot restores the newest calibration from the other copy, and says so.
    path = _store(tmp_path)
    persist.use_nvm(None)
    calstore.save(str(path), calstore.record(1, [1.0] * 6 + [0.1, 0.2, 0.3]))     # seq 1, 2
    calstore.save(str(path), calstore.record(2, [1.0] * 6 + [0.4, 0.5, 0.6]))     # seq 3, 4
    newest = max(("a", "b"), key=lambda t: persist.decode(open("%s.%s" % (path, t), "rb").read())[0])
    raw = bytearray(open("%s.%s" % (path, newest), "rb").read())
    raw[len(raw) // 2] ^= 0x04
    open("%s.%s" % (path, newest), "wb").write(raw)
    a = make(ScriptedBoard(), path)
    assert a.cal.magcal_done and a.mag_params[6:] == pytest.approx([0.4, 0.5, 0.6])
    assert any("bad CRC; used drive copy seq 3" in e[2] for e in a.events)


def test_watchdog_reset_boots_in_safe_with_the_coils_off(tmp_path):
    import microcontroller
    import watchdog
    path = _store(tmp_path)
    microcontroller.cpu.reset_reason = microcontroller.ResetReason.WATCHDOG
    b = ScriptedBoard(rate_deg_s=30.0)
    a = make(b, path, watchdog_s=8)
    assert a.mode == A.SAFE and a.ckpt.wdt_resets == 1
    assert microcontroller.watchdog.mode == watchdog.WatchDogMode.RESET
    assert microcontroller.watchdog.timeout == 8.0 and microcontroller.watchdog.twin_period_s == 8.0
    a.run(max_cycles=3)
    assert b.dipoles == [] and b.calls[0] == "coils_off"     # held through the reset: off first


def test_memory_error_and_a_hung_sensor_end_in_safe_with_the_coils_off(tmp_path):
    b = ScriptedBoard(rate_deg_s=30.0)
    a = make(b, _store(tmp_path), detumble_law="bcross")
    a.run(max_cycles=2)
    assert b.dipoles                            # detumbling: coils on
    b.fail["gyro"] = MemoryError()
    a.run(max_cycles=3)
    assert a.mode == A.SAFE and a.mem_errors >= 1
    n = len(b.dipoles)
    del b.fail["gyro"]
    a.run(max_cycles=3)
    assert a.mode == A.SAFE and len(b.dipoles) == n            # SAFE commands nothing
    last_set = max(i for i, c in enumerate(b.calls) if c == "set_dipole")
    assert "coils_off" in b.calls[last_set:]                   # and the coils were switched off
    # a hung sensor: board time runs on inside the read until the watchdog resets the board
    import microcontroller
    import watchdog
    from boards.twin import shimpath
    clk = shimpath.Clock(simulated=True)
    with shimpath.patched_time(clk):
        w = microcontroller.watchdog
        w.timeout = 8
        w.mode = watchdog.WatchDogMode.RESET
        b2 = ScriptedBoard()

        def hung(out):
            while True:
                clk.advance(NS)
        b2.read_mag = hung
        a2 = make(b2, tmp_path / "other_cal", watchdog_s=8)
        with pytest.raises(microcontroller.TwinReset, match="watchdog"):
            a2.run(max_cycles=2)
    assert microcontroller.cpu.reset_reason == microcontroller.ResetReason.WATCHDOG
    a3 = make(ScriptedBoard(), tmp_path / "other_cal")
    assert a3.mode == A.SAFE and any("reset cause WATCHDOG" in e[2] for e in a3.events)


def _calibrated(path):
    a = make(ScriptedBoard(), path)
    a.cal.magcal_done = a.cal.diodecal_done = True
    a.cal.mag_params = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.5, -0.5, 1.0]
    a.cal.save(a.clock.t_ns)
    return a


def test_safe_goes_back_to_the_phase_it_interrupted_as_a_reset_would(tmp_path):
    """SAFE's way back is DETUMBLE, then the phase a reset would resume: a SAFE that interrupted
    POINTING or MEKF (the craft spinning for Sun pointing on purpose) goes on to MEKF once
    detumbled, not to FINE_DETUMBLE, which would spend an orbit damping the pointing spin; one
    that interrupted FINE_DETUMBLE goes back there; the rule holds for that one way back only."""
    a = _calibrated(_store(tmp_path))
    m = a.modes
    m.set_mode(A.DETUMBLE, "test")
    a.ctl.det_rate_deg_s = 6.0                                 # DETUMBLE's bias-corrected rate, below tau_1
    assert m.next_phase() == A.FINE_DETUMBLE                   # a nominal DETUMBLE exit
    for interrupted, back in ((A.POINTING, A.MEKF), (A.MEKF, A.MEKF), (A.FINE_DETUMBLE, A.FINE_DETUMBLE)):
        m.set_mode(interrupted, "test")
        m.enter_safe("MemoryError in read")
        m.enter_safe("again")                                  # a second cause inside SAFE changes nothing
        m.set_mode(A.DETUMBLE, "SAFE hold over")
        a.ctl.det_rate_deg_s = 6.0                             # (DETUMBLE's entry cleared it)
        assert m.next_phase() == back, A.MODE_NAMES[interrupted]
        m.set_mode(back, "detumbled")
        m.set_mode(A.DETUMBLE, "test")                         # a later DETUMBLE is a nominal one again
        a.ctl.det_rate_deg_s = 6.0
        assert m.next_phase() == A.FINE_DETUMBLE
    # DETUMBLE ended by its time cap (no bias estimate, or the rate still above tau_1): the full way
    m.set_mode(A.POINTING, "test")
    m.enter_safe("test")
    m.set_mode(A.DETUMBLE, "SAFE hold over")
    for w in (-1.0, 20.0):
        a.ctl.det_rate_deg_s = w
        assert m.next_phase() == A.FINE_DETUMBLE
    a.ctl.det_rate_deg_s = 6.0
    assert m.next_phase() == A.MEKF
    # a calibration still missing comes first, as it does after any DETUMBLE
    m.set_mode(A.POINTING, "test")
    m.enter_safe("test")
    a.cal.diodecal_done = False
    assert m.next_phase() == A.DIODE_CAL


def test_a_watchdog_reset_in_pointing_comes_back_through_safe_to_mekf(tmp_path):
    import microcontroller
    path = _store(tmp_path)
    a = _calibrated(path)
    a.modes.set_mode(A.POINTING, "test")
    a.ckpt.save(a, a.clock.t_ns)
    microcontroller.cpu.reset_reason = microcontroller.ResetReason.WATCHDOG
    b = make(ScriptedBoard(), path)
    assert b.mode == A.SAFE
    b.modes.set_mode(A.DETUMBLE, "SAFE hold over")
    b.ctl.det_rate_deg_s = 6.0
    assert b.modes.next_phase() == A.MEKF
    microcontroller.cpu.reset_reason = microcontroller.ResetReason.WATCHDOG
    a.modes.set_mode(A.SAFE, "test")                           # a watchdog reset in SAFE: nothing to go back to
    a.ckpt.save(a, a.clock.t_ns)
    c = make(ScriptedBoard(), path)
    c.modes.set_mode(A.DETUMBLE, "SAFE hold over")
    c.ctl.det_rate_deg_s = 6.0
    assert c.mode == A.DETUMBLE and c.modes.next_phase() == A.FINE_DETUMBLE


def test_watchdog_config_is_checked_against_the_cycle(tmp_path):
    p = tmp_path / "adcs_config.json"
    p.write_text(json.dumps({"cycle_ms": 5000, "watchdog_s": 8}))
    cfg = config.load(str(p))
    assert cfg.watchdog_s == 0 and any("watchdog_s" in e for e in cfg.errors)
    p.write_text(json.dumps({"watchdog_s": 17}))
    assert config.load(str(p)).watchdog_s == 8


def test_safemode_py_records_the_reason_and_resets(tmp_path):
    import runpy

    import microcontroller
    import supervisor
    from boards.twin import shimpath
    persist.use_nvm(bytearray(b"\xff" * 8192))
    microcontroller.twin_boot("BROWNOUT", safe_mode="BROWNOUT")
    with shimpath.circuitpy_drive(str(tmp_path)):
        for k in (1, 2):
            with pytest.raises(microcontroller.TwinReset, match="reset"):
                runpy.run_path(os.path.join(shimpath.REPO, "firmware", "safemode.py"))
            assert persist.load("/adcs_safe", 1) == (b"BROWNOUT %d" % k, None)
    assert microcontroller.cpu.reset_reason == microcontroller.ResetReason.SOFTWARE
    assert supervisor.runtime.safe_mode_reason == supervisor.SafeModeReason.BROWNOUT
    # the next normal boot logs the recovery once
    microcontroller.twin_boot("SOFTWARE")
    a = make(ScriptedBoard(), tmp_path / "adcs_cal")
    assert a.ckpt.safe_boots == 2 and any("recovered from safe mode (BROWNOUT)" in e[2] for e in a.events)
    a.run(max_cycles=1)
    b = make(ScriptedBoard(), tmp_path / "adcs_cal")
    assert not any("recovered from safe mode" in e[2] for e in b.events)
    persist.use_nvm(None)


def test_code_py_never_ends_on_the_board():
    # what escapes the ADCS on the board resets it (CircuitPython would idle with the watchdog off)
    import importlib.util

    import microcontroller
    from boards.twin import shimpath
    spec = importlib.util.spec_from_file_location("code_py_t", os.path.join(shimpath.REPO, "firmware", "code.py"))
    code = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(code)
    import sys
    sys.modules["adcs_board"] = type(sys)("adcs_board")          # a board module whose Board() fails
    try:
        with pytest.raises(microcontroller.TwinReset):
            code.main(cfg=config.Config({"cal_path": ""}))
    finally:
        del sys.modules["adcs_board"]
    with pytest.raises(AttributeError):             # given a board (the twin): errors propagate
        code.main(board=object(), cfg=config.Config({"cal_path": ""}))


# ---------------------------------------------------------------- on the twin
def test_twin_reset_mid_diode_cal_resumes_there(tmp_path):
    from boards.twin.faults import Fault, FaultBoard
    from boards.twin.mission import run_mission
    from ground.cmd_faults import _seed_store
    fb = {}

    def wrap(board, cfg):
        fb["b"] = FaultBoard(board, Fault("reset", t_s=60, seed=1))
        return fb["b"]

    r = run_mission("pycubed_1u", seed=2, duration_s=150, config={"status_every": 0, "start_mode": "DIODE_CAL"},
                    board_wrapper=wrap, drive_init=_seed_store("diodecal"), out_dir=str(tmp_path / "m"))
    s = r["summary"]
    assert s["ended"] == "duration" and s["resets"] == 1 and fb["b"].log[0]["what"] == "reset"
    (boot,) = s["boots"]
    assert boot["before"]["mode_name"] == "DIODE_CAL" and boot["after"]["mode_name"] == "DIODE_CAL"
    assert boot["after"]["magcal_done"] and boot["after"]["mag_params"] == boot["before"]["mag_params"]
    assert boot["after"]["reset_cause"] == "SOFTWARE" and boot["after"]["boots"] == 2
    assert "MAG_CAL" not in [t["mode"] for t in s["timeline"]]
    assert sorted(f for f in os.listdir(tmp_path / "m" / "drive") if f.startswith("adcs_")) == [
        "adcs_cal.a", "adcs_cal.b", "adcs_state.a", "adcs_state.b"]


def test_twin_memory_error_in_pointing_is_back_in_pointing_without_fine_detumble(tmp_path):
    """A full heap in POINTING (the craft spinning at the pointing rate): SAFE, coils off, then
    DETUMBLE and straight on to MEKF and POINTING; before, the way back went through
    FINE_DETUMBLE, which took longer than the rest of the orbit to damp the 5.7 deg/s spin in 7 of
    the 14 such runs of the memory_error campaign."""
    import math as _m

    import numpy as np

    from boards.twin.faults import Fault, FaultBoard
    from boards.twin.mission import run_mission
    from ground.cmd_faults import _seed_store
    fb = {}

    def wrap(board, cfg):
        fb["b"] = FaultBoard(board, Fault("memory_error", t_s=900, dur_s=20, seed=1))
        return fb["b"]

    r = run_mission("pycubed_1u", seed=3, duration_s=1500, config={"status_every": 0, "safe_hold_s": 60},
                    sim_overrides={"attitude.initial": "fixed", "attitude.q0": [1.0, 0.0, 0.0, 0.0],
                                   "attitude.omega0_rad_s": [0.002, -0.003, 0.001]},
                    board_wrapper=wrap, drive_init=_seed_store("pointing"))
    tl = [(t["t_s"], t["mode"]) for t in r["summary"]["timeline"]]
    i = [k for k, (_, mname) in enumerate(tl) if mname == "SAFE"]
    assert len(i) == 1 and tl[i[0] - 1][1] == "POINTING" and 900 <= tl[i[0]][0] < 921, tl
    assert [mname for _, mname in tl[i[0]:]] == ["SAFE", "DETUMBLE", "MEKF", "POINTING"], tl
    a = r["arrays"]
    k = int(np.searchsorted(a["t_s"], [t for t, mname in tl if mname == "MEKF"][-1]))
    # it went on spinning (POINTING had spun it up to 3.7 deg/s), well above the tau_2 = 1 deg/s
    # that FINE_DETUMBLE would first have damped it to
    assert _m.degrees(float(np.linalg.norm(a["omega_true"][k]))) > 2.0
    assert r["summary"]["final_mode"] == "POINTING" and int(a["mem_errors"][-1]) >= 1


def test_small_fault_campaign(tmp_path, capsys):
    from ground import cli
    out = tmp_path / "faults"
    rc = cli.main(["faults", "--classes", "brownout,nack_mag", "--runs", "2", "--duration-s", "200",
                   "--start", "pointing", "--workers", "1", "--out", str(out)])
    assert rc == 0
    recs = [json.loads(x) for x in open(out / "runs.jsonl")]
    assert [r["fault"] for r in recs] == ["brownout", "nack_mag"]
    for r in recs:
        assert r["ok"] and r["injected"] and r["detected"] and r["survived"], r
        assert r["state_lost"] == 0 and r["recover_s"] is not None
    assert recs[0]["resets"] == 1 and any("safe mode" in w or "reset cause" in w for w in recs[0]["detected_by"])
    assert "read_errors" in recs[1]["detected_by"]
    rows = json.load(open(out / "table.json"))["rows"]
    assert rows[-1]["class"] == "ALL" and rows[-1]["survived"] == 2
    assert "| brownout | 1 | 1 | 1 | 1 | 0 |" in open(out / "table.txt").read()


def test_faults_command_refuses_bad_arguments(tmp_path, capsys):
    from ground import cli
    assert cli.main(["faults", "--classes", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "unknown fault class 'nope'" in capsys.readouterr().err
    assert cli.main(["faults", "--runs", "0", "--out", str(tmp_path / "x")]) == 2
    assert not os.path.exists(tmp_path / "x")
