"""adcs.app state machine: unit behaviour on a scripted board (fault
isolation, SAFE, MemoryError, coil duty cycle, integer-ns ticks, mag-cal
retries) and phase transitions on the twin against the truth simulator."""
import math
import os

import numpy as np
import pytest

from adcs import app as A
from adcs import config, telemetry

NS = 10 ** 9
T0 = 820497600 * NS          # 2026-01-01T00:00:00 UTC


class Stop(BaseException):
    pass


class ScriptedBoard:
    """Deterministic board: field rotating slowly in the body frame, fixed
    position, dark diodes; records every call in order."""
    name = "scripted"

    def __init__(self, rate_deg_s=2.0, mag_const=False, stop_after_s=None):
        self.t = T0
        self.calls = []
        self.rate = math.radians(rate_deg_s)
        self.mag_const = mag_const
        self.dipoles = []
        self.fail = {}
        self.stop_at = None if stop_after_s is None else T0 + stop_after_s * NS

    def time_ns(self):
        return self.t

    def _fail(self, what):
        f = self.fail.get(what)
        if f is not None:
            raise f

    def read_gyro(self, out):
        self.calls.append("gyro")
        self._fail("gyro")
        out[0], out[1], out[2] = self.rate, 0.0, 0.0
        return True

    def read_mag(self, out):
        self.calls.append("mag")
        self._fail("mag")
        a = 0.0 if self.mag_const else (self.t - T0) / NS * 0.01
        out[0], out[1], out[2] = 30.0 * math.cos(a), 30.0 * math.sin(a), 10.0
        return True

    def read_sun(self, out):
        self.calls.append("sun")
        for j in range(6):
            out[j] = 0.0
        return True

    def read_position(self, out):
        self.calls.append("pos")
        out[0], out[1], out[2] = 6798.0, 0.0, 0.0
        return True

    def set_dipole(self, m):
        self.calls.append("set_dipole")
        self.dipoles.append((float(m[0]), float(m[1]), float(m[2])))
        return True

    def coils_off(self):
        self.calls.append("coils_off")
        return True

    def wait_until(self, t_ns):
        assert isinstance(t_ns, int), "wait_until must get integer ns"
        self.calls.append(("wait", t_ns))
        if t_ns > self.t:
            self.t = t_ns
        if self.stop_at is not None and self.t >= self.stop_at:
            raise Stop()
        return True


def make(board, **cfg):
    c = config.Config(dict({"status_every": 0, "cal_path": ""}, **cfg))
    assert c.errors == []
    return A.ADCS(board, c, log=None)


def test_duty_cycle_and_integer_ticks():
    b = ScriptedBoard(rate_deg_s=30.0)
    # (no dead-band modulator: the scripted field's small dipoles would arrive as pulses, and
    # this test counts actuations; adcs.deadband has its own tests)
    adcs = make(b, cycle_ms=500, settle_ms=100, detumble_law="bdot", coil_deadband_Am2=0.0)
    adcs.run(max_cycles=4)
    assert adcs.mode == A.DETUMBLE and len(b.dipoles) >= 2
    # every cycle after an actuation: coils_off, settle wait, then the magnetometer
    # (B-dot's first command needs two field samples: the coils first go on in cycle 1)
    seq = b.calls
    i = seq.index("set_dipole")
    j = seq.index("coils_off", i)
    assert seq[j + 1] == ("wait", T0 + 2 * 500 * 10 ** 6 + 100 * 10 ** 6)
    assert seq.index("mag", j) > j + 1
    waits = [c[1] for c in seq if isinstance(c, tuple)]
    ticks = [w for w in waits if (w - T0) % (500 * 10 ** 6) == 0]
    assert ticks == [T0 + k * 500 * 10 ** 6 for k in range(1, 5)]


def test_module_fault_is_isolated_then_safe_then_recovers():
    b = ScriptedBoard()
    adcs = make(b, fault_limit=3, safe_hold_s=5)
    b.fail["gyro"] = RuntimeError("bus stuck")
    adcs.run(max_cycles=2)
    assert adcs.faults == 2 and adcs.mode == A.DETUMBLE
    adcs.run(max_cycles=2)
    assert adcs.mode == A.SAFE
    assert any("entering SAFE" in e[2] for e in adcs.events)
    assert any("bus stuck" in e[2] for e in adcs.events)
    del b.fail["gyro"]
    adcs.run(max_cycles=8)
    assert adcs.mode == A.DETUMBLE and adcs.modes.bad_cycles == 0
    modes = [m for _, m in adcs.timeline]
    assert modes[-2:] == [A.SAFE, A.DETUMBLE]


def test_actuator_and_wait_failures_never_stop_the_loop():
    b = ScriptedBoard(rate_deg_s=30.0)
    adcs = make(b, cycle_ms=50, settle_ms=0, detumble_law="bcross", fault_limit=100)

    def bad_set(m):
        raise OSError(5, "coil bus")
    b.set_dipole = bad_set
    real_wait = b.wait_until
    n = {"w": 0}

    def flaky_wait(t):
        n["w"] += 1
        if n["w"] == 2:
            raise RuntimeError("rtc")
        return real_wait(t)
    b.wait_until = flaky_wait
    adcs.run(max_cycles=6)          # B-dot (the fallback until the bias is known) commands from cycle 1
    assert adcs.cycle == 6
    texts = " ".join(e[2] for e in adcs.events)
    assert "coil bus" in texts and "rtc" in texts
    assert adcs.faults >= 4


def test_memory_error_drops_estimator_to_safe():
    b = ScriptedBoard()
    adcs = make(b)
    adcs.est.filter = object()
    adcs.est.ready = True
    b.fail["mag"] = MemoryError()
    adcs.step(b.time_ns())
    assert adcs.mem_errors == 1 and adcs.mode == A.SAFE and adcs.est.filter is None and not adcs.est.ready
    assert any("MemoryError" in e[2] for e in adcs.events)


def test_a_full_heap_escapes_no_stage_of_the_cycle():
    """With the heap full (no allocation can succeed: on the device even reading an array item
    builds a view) every stage of the cycle fails, and each is caught: the ADCS counts the
    MemoryError, goes to SAFE and keeps cycling; once there is room again it runs on.  The
    actuation stage reads the dipole array outside any guard of its own: run() ends such a cycle
    (before, the MemoryError left run(), and on the board code.py reset the microcontroller)."""
    from boards.twin import heap
    b = ScriptedBoard()
    adcs = make(b, start_mode="FINE_DETUMBLE")
    adcs.run(max_cycles=3)
    old = heap.set_limit(heap.live_bytes())
    try:
        adcs.run(max_cycles=5)
    finally:
        heap.set_limit(old)
    assert adcs.cycle == 8 and adcs.mem_errors >= 1 and adcs.mode == A.SAFE
    adcs.run(max_cycles=3)
    assert adcs.cycle == 11


def test_a_step_the_mekf_skips_for_memory_is_not_silent():
    """The MEKF catches MemoryError itself (it keeps its last good state and counts
    rejected['memory']); the estimator raises it on, so it is counted in mem_errors, logged as a
    MEMORY_ERROR event and sends the ADCS to SAFE, where the filter is freed."""
    b = ScriptedBoard()
    adcs = make(b, start_mode="FINE_DETUMBLE")
    flt = adcs.est.filter
    assert flt is not None and adcs.mode == A.FINE_DETUMBLE
    adcs.run(max_cycles=2)
    assert adcs.mem_errors == 0 and adcs.mode == A.FINE_DETUMBLE

    def starved_update(*args):
        flt.rejected["memory"] += 1          # what MEKF.update does on a MemoryError
        return 0
    flt.update = starved_update
    adcs.run(max_cycles=1)
    assert adcs.mem_errors == 1 and adcs.mode == A.SAFE and adcs.est.filter is None
    ev = [e for e in adcs.events if e[1] == telemetry.event_id("MEMORY_ERROR")]
    assert ev and "mode FINE_DETUMBLE" in ev[-1][2]


def test_filter_arrays_are_made_once_at_start_up_and_reused():
    """Fragmentation by design: the MEKF's arrays are allocated when the ADCS starts (for the
    largest state set the configuration can ask for) and every later filter, after SAFE or a
    rejected calibration, restarts in the same buffers; steps add nothing that persists."""
    from boards.twin import heap
    b = ScriptedBoard()
    adcs = make(b, start_mode="FINE_DETUMBLE", diodecal_filter="simultaneous")
    flt = adcs.est.filter
    assert flt is adcs.est._flt and flt.n_max == 33 and flt.n == 6
    bufs = {id(flt._Zf), id(flt._Hf), id(flt._dxf), id(flt._Bf)}
    adcs.run(max_cycles=3)
    with heap.measure() as m:
        adcs.run(max_cycles=3)
    assert m.live_bytes <= 1024                  # no array made by a cycle outlives it (views only)
    adcs.est.drop()
    adcs._est_new("simultaneous")
    assert adcs.est.filter is flt and flt.n == 33 and not flt.initialized
    assert {id(flt._Zf), id(flt._Hf), id(flt._dxf), id(flt._Bf)} == bufs
    small = make(ScriptedBoard(), start_mode="FINE_DETUMBLE")        # diode-cal: 24 states at most
    assert small.est.filter.n_max == 24


def test_a_memory_error_at_start_up_is_counted_not_fatal(monkeypatch):
    """ADCS start-up survives a MemoryError while it makes the filter: counted in mem_errors,
    logged as a MEMORY_ERROR event; the filter is made later, when a mode needs it."""
    from adcs import mekf
    real = mekf.MEKF

    def starved(*a, **k):
        raise MemoryError("memory allocation failed, allocating 4356 bytes")
    monkeypatch.setattr(mekf, "MEKF", starved)
    b = ScriptedBoard()
    adcs = make(b)
    assert adcs.mem_errors == 1 and adcs.est._flt is None and adcs.mode == A.DETUMBLE
    ev = [e for e in adcs.events if e[1] == telemetry.event_id("MEMORY_ERROR")]
    assert ev and "mekf init" in ev[-1][2]
    adcs.run(max_cycles=2)
    monkeypatch.setattr(mekf, "MEKF", real)
    adcs._est_new("mekf")
    assert adcs.est.filter is not None and adcs.est.filter.n == 6


def test_magcal_failure_is_retried_with_reason_then_given_up():
    b = ScriptedBoard(rate_deg_s=1.0, mag_const=True)          # no field variation at all
    adcs = make(b, start_mode="MAG_CAL", magcal_sample_s=1, magcal_samples=20, magcal_extend_samples=10,
                magcal_max_tries=2)
    adcs.run(max_cycles=40)
    fails = [e[2] for e in adcs.events if e[1] == telemetry.event_id("MAGCAL_FAILED")]
    assert len(fails) == 2 and "variation" in fails[0]
    assert adcs.cal.magcal_failed and not adcs.cal.magcal_done and adcs.cal.magcal_tries == 2
    assert adcs.mode != A.MAG_CAL                                # moved on with the raw magnetometer
    assert any("gave up" in e[2] for e in adcs.events)


class SpinBoard(ScriptedBoard):
    """Consistent kinematics: a constant body rate w (deg/s) in a fixed inertial field b_N, the
    gyro reading w + bias (deg/s): b_B(t) = R(t)^T b_N with R(t) = exp([w] t)."""

    def __init__(self, w_deg_s, bias_deg_s, b_N=(0.0, 0.0, 1.0)):
        super().__init__()
        self.w = np.radians(np.asarray(w_deg_s, float))
        self.beta = np.radians(np.asarray(bias_deg_s, float))
        self.b_N = np.asarray(b_N, float) / np.linalg.norm(b_N)

    def read_gyro(self, out):
        g = self.w + self.beta
        out[0], out[1], out[2] = float(g[0]), float(g[1]), float(g[2])
        return True

    def read_mag(self, out):
        t = (self.t - T0) / NS
        wn = np.linalg.norm(self.w)
        k = self.w / wn
        th = -wn * t
        v = self.b_N
        b = v * math.cos(th) + np.cross(k, v) * math.sin(th) + k * np.dot(k, v) * (1 - math.cos(th))
        out[0], out[1], out[2] = 30.0 * float(b[0]), 30.0 * float(b[1]), 30.0 * float(b[2])
        return True


def _w_oblique(rate, off_deg):
    a = math.radians(off_deg)
    return [rate * math.sin(a), 0.0, rate * math.cos(a)]


def test_detumble_exit_holds_for_a_biased_gyro():
    """True rate 5 deg/s, 60 deg off the field, gyro bias 12 deg/s along it: the raw gyro reads
    17 deg/s > tau_1 = 10, but the bias estimated in DETUMBLE gives |g - beta^| = 5: the exit
    fires after the hold, with the bias-free rate in its reason."""
    b = SpinBoard(_w_oblique(5.0, 60.0), np.array(_w_oblique(12.0, 60.0)))
    adcs = make(b, detumble_exit_deg_s=10.0, detumble_hold_s=5)
    adcs.run(max_cycles=30)
    assert adcs.mode == A.DETUMBLE                   # the bias estimate needs 30 samples
    adcs.run(max_cycles=60)
    assert adcs.mode == A.MAG_CAL
    ev = [e[2] for e in adcs.events if "DETUMBLE -> MAG_CAL" in e[2]]
    assert ev and "|w~ - b^| = 5.0" in ev[0], ev


class FlakyMagSpinBoard(SpinBoard):
    """SpinBoard whose magnetometer read fails (returns False) on every ``every``-th call, or
    for every call in [t_from_s, t_to_s) after T0."""

    def __init__(self, *a, every=0, gap_s=None, **k):
        super().__init__(*a, **k)
        self.every = every
        self.gap_s = gap_s
        self.n_mag = 0

    def read_mag(self, out):
        self.n_mag += 1
        t = (self.t - T0) / NS
        if (self.every and self.n_mag % self.every == 0) or (
                self.gap_s is not None and self.gap_s[0] <= t < self.gap_s[1]):
            return False
        return super().read_mag(out)


def test_detumble_exit_hold_survives_occasional_failed_reads():
    """One magnetometer read in four fails: a cycle without a reading neither confirms nor breaks
    the DETUMBLE exit's hold, so the exit still fires (it was pinned in DETUMBLE for good by
    read errors more frequent than the hold, as on a PIL link corrupting one frame in 25)."""
    w, bias = _w_oblique(5.0, 60.0), np.array(_w_oblique(12.0, 60.0))
    clean = make(SpinBoard(w, bias), detumble_exit_deg_s=10.0, detumble_hold_s=20)
    clean.run(max_cycles=200)
    flaky_b = FlakyMagSpinBoard(w, bias, every=4)
    flaky = make(flaky_b, detumble_exit_deg_s=10.0, detumble_hold_s=20)
    flaky.run(max_cycles=200)
    assert clean.mode == A.MAG_CAL and flaky.mode == A.MAG_CAL, flaky.events
    assert flaky.read_errors > 0


def test_a_hold_is_broken_by_a_false_reading_or_a_long_outage():
    """ModeManager.held: True after hold_s of True readings; a False reading restarts it; missing
    readings (None) never complete it and restart it when they last more than 5 s."""
    adcs = make(ScriptedBoard())
    mm, clock = adcs.modes, adcs.clock
    t0 = clock.t_ns

    def at(s, cond):
        clock.t_ns = t0 + int(s * NS)
        return mm.held(cond, 10)

    assert not at(0, True) and not at(9, True) and at(10, True)
    assert not at(11, False) and not at(12, True) and not at(21, True) and at(22, True)
    assert not at(23, False)
    assert not at(30, True) and not at(34, None) and not at(40, None)   # 10 s, but 6 s unseen
    assert not at(41, True) and at(51, True)
    assert not at(52, False)
    assert not at(60, True) and not at(63, None) and not at(65, None) and not at(66, True) and at(70, True)


def test_detumble_exit_stays_while_the_true_rate_is_high():
    """Two cases that the previous exit (raw gyro OR field-direction rate below tau_1) let out:
    20 deg/s exactly about the field line (|db/dt| = 0: the rate about B is unobservable, no
    estimate, stay); 20 deg/s 10 deg off the field (|db/dt| = 3.5 deg/s < tau_1; the bias
    estimate sees the 20 deg/s: stay), with a gyro bias that makes the raw reading 14 deg/s."""
    for w in (_w_oblique(20.0, 0.0), _w_oblique(20.0, 10.0)):
        bias = -0.3 * np.asarray(w)
        b = SpinBoard(w, bias)
        adcs = make(b, detumble_exit_deg_s=15.0, detumble_hold_s=5)
        adcs.run(max_cycles=150)
        assert adcs.mode == A.DETUMBLE, adcs.events
        assert adcs.meas.mag_rate_deg_s < 15.0
        assert np.degrees(np.linalg.norm(b.w + b.beta)) < 15.0
        dr = adcs.ctl.det_rate_deg_s
        assert dr < 0 or dr == pytest.approx(20.0, abs=0.5)


def test_field_rate_measures_rotation():
    b = ScriptedBoard()                               # field turns 0.01 rad/s about body z
    adcs = make(b)
    adcs.run(max_cycles=3)
    assert adcs.meas.mag_rate_deg_s == pytest.approx(math.degrees(0.01) * 30 / math.hypot(30, 10), rel=1e-3)


def test_pointing_rate_envelope_falls_back_then_disables():
    b = ScriptedBoard(rate_deg_s=10.0)
    adcs = make(b, start_mode="POINTING", pointing_max_rate_deg_s=8.0, pointing_max_aborts=2)  # > the 5.73 spin
    adcs.run(max_cycles=1)
    assert adcs.mode == A.FINE_DETUMBLE and adcs.modes.pointing_aborts == 1 and not adcs.modes.pointing_failed
    adcs.modes.set_mode(A.POINTING, "test")
    adcs.run(max_cycles=1)
    assert adcs.mode == A.FINE_DETUMBLE and adcs.modes.pointing_failed
    assert sum("POINTING rate" in e[2] for e in adcs.events) == 2


def test_config_errors_become_events_and_beacon_decodes():
    b = ScriptedBoard()
    c = config.Config({"cycle_ms": "fast", "status_every": 0, "beacon_every": 1, "cal_path": ""})
    adcs = A.ADCS(b, c, log=None)
    assert any("cycle_ms" in e[2] for e in adcs.events)
    adcs.run(max_cycles=2)
    d = telemetry.decode_beacon(adcs.last_beacon)
    assert d["mode_name"] == "DETUMBLE" and d["cycle"] == 1
    assert d["t_s"] == (b.time_ns() - NS) // NS
    assert abs(d["rate_deg_s"] - 2.0) < 1e-3


def test_calibration_store_round_trip_skips_finished_phases(tmp_path):
    path = str(tmp_path / "adcs_cal")
    b = ScriptedBoard(rate_deg_s=5.0)
    adcs = make(b, cal_path=path)
    cal = adcs.cal
    assert not cal.magcal_done
    cal.magcal_done = True
    cal.mag_params = [1.1, 0.9, 1.05, 0.02, -0.01, 0.03, 1.5, -2.0, 0.5]
    cal.diodecal_done = True
    for j in range(6):
        cal.C_est[j] = 0.9 + 0.02 * j
    cal.save(adcs.clock.t_ns)
    assert not os.path.exists(path + ".tmp")
    b2 = SpinBoard(_w_oblique(5.0, 60.0), [0.0, 0.0, 0.0])     # consistent gyro and field: the exit can fire
    a2 = make(b2, cal_path=path, detumble_exit_deg_s=10.0, detumble_hold_s=0)
    assert a2.cal.magcal_done and a2.cal.diodecal_done
    assert a2.mag_params == pytest.approx(adcs.mag_params)
    assert float(a2.C_est[5]) == pytest.approx(1.0, abs=1e-6)
    # the restored magnetometer calibration is applied: x = (B~x - x0) / a
    a2.run(max_cycles=2)
    assert float(a2.meas.mag_body[0]) == pytest.approx((float(a2.meas.mag_raw[0]) - 1.5) / 1.1, rel=1e-5)
    a2.run(max_cycles=60)                               # the DETUMBLE bias estimate needs ~30 samples
    assert a2.mode == A.FINE_DETUMBLE                   # MAG_CAL and DIODE_CAL skipped


def test_calibration_store_malformed_is_ignored(tmp_path):
    path = tmp_path / "adcs_cal"
    (tmp_path / "adcs_cal.a").write_text("{not json")
    (tmp_path / "adcs_cal.b").write_bytes(b"AR\x01\x01" + b"\x00" * 40)
    adcs = make(ScriptedBoard(), cal_path=str(path))
    assert not adcs.cal.magcal_done
    assert any("calibration store:" in e[2] and "adcs_cal.a truncated" in e[2] and "adcs_cal.b bad CRC" in e[2]
               for e in adcs.events)


def test_status_line_printed_every_n_cycles():
    lines = []
    b = ScriptedBoard()
    adcs = A.ADCS(b, config.Config({"status_every": 2, "cal_path": ""}), log=lines.append)
    adcs.run(max_cycles=5)
    status = [l for l in lines if "DETUMBLE t=" in l]
    assert len(status) == 3


def _simcal_app(params):
    """An app in DIODE_CAL with the simultaneous filter whose magcal holds 150 samples of a
    known distortion (the samples the app takes during DIODE_CAL for the check)."""
    from ground.benchmarks.bench_magcal import run_flight, synth_orbit_case

    app = make(ScriptedBoard(stop_after_s=5), diodecal_filter="simultaneous", start_mode="DIODE_CAL")
    with pytest.raises(Stop):
        app.run()
    assert app.mode == A.DIODE_CAL and app.est.kind == "simultaneous"
    case = synth_orbit_case(7, noise_uT=0.3)
    app.cal.magcal = run_flight(case)
    return app, [float(v) for v in case["params"]]


def test_simultaneous_result_accepted_when_the_field_magnitude_agrees():
    app, truth = _simcal_app(None)
    cal = app.cal
    assert cal.simcal_check(truth, app.clock.t_ns, app.health) is True
    assert not cal.simcal_rejected and 0.2 < cal.simcal_rms_uT < 0.4
    assert cal.simcal_ref_rms_uT == pytest.approx(cal.simcal_rms_uT, abs=0.05)
    assert app.mode == A.DIODE_CAL and not cal.magcal.calibrated   # finish_diodecal adopts it


def test_simultaneous_result_rejected_falls_back_to_batch_and_diode_cal():
    """A diverged simultaneous filter (wrong scale factor) is caught by the attitude-independent
    |B| check: the batch fit of the same samples is adopted, the diodes go back to nominal and
    DIODE_CAL restarts with the 24-state filter."""
    app, truth = _simcal_app(None)
    cal = app.cal
    cal.C_est[0] = 1.4
    bad = list(truth)
    bad[0] *= 1.3
    flt = app.est.filter
    for i in range(3):                          # the filter's (diverged) magnetometer estimate
        flt.mag_s[i] = bad[i]
        flt.mag_zeta[i] = bad[3 + i]
        flt.mag_bias_uT[i] = bad[6 + i]
    app.est.ready = True
    app._finish_diodecal("time cap")            # what the DIODE_CAL exit does
    assert cal.simcal_rejected and cal.simcal_rms_uT > 2.0
    assert cal.magcal_done and cal.magcal.calibrated
    assert np.allclose(cal.mag_params[:3], truth[:3], atol=0.02)     # the batch fit, not the bad one
    assert cal.C_est[0] == 1.0 and not cal.diodecal_done
    assert app.mode == A.DIODE_CAL and app.est.kind == "diode-cal" and app.est.filter.mode == "diode-cal"
    texts = " | ".join(e[2] for e in app.events)
    assert "rejected" in texts and "batch fit of the DIODE_CAL samples" in texts


# ---------------------------------------------------------------- on the twin (truth simulator)

SHORT = {"magcal_sample_s": 20, "magcal_samples": 100, "diodecal_min_s": 120, "diodecal_max_s": 400,
         "fine_max_s": 150, "fine_hold_s": 20, "mekf_min_s": 60, "status_every": 0}


@pytest.fixture(scope="module")
def short_mission():
    from boards.twin.mission import run_mission
    # mag-cal needs the field to turn in the sensor frame: 100 samples 20 s apart
    # (a third of an orbit) instead of the thesis's 186 x 60 s
    return run_mission("pycubed_1u", seed=3, duration_s=2600, config=SHORT)


def test_twin_phase_sequence(short_mission):
    s = short_mission["summary"]
    seq = [e["mode"] for e in s["timeline"]]
    assert seq[:5] == ["DETUMBLE", "MAG_CAL", "DIODE_CAL", "FINE_DETUMBLE", "MEKF"], seq
    assert s["faults"] == 0 and s["mem_errors"] == 0 and s["ended"] == "duration"
    # mag-cal produced a converged result that beats the raw magnetometer
    assert s["magcal"]["converged"]
    assert s["field_err_deg_final"] < 0.5 * s["field_err_deg_initial"]
    # the MEKF was initialised and tracks the truth (TRIAD start; filter after)
    assert s["att_err_deg_DIODE_CAL"]["median"] < 5.0
    assert s["magcal"]["scale_err_max"] < 0.05 and s["magcal"]["bias_err_uT_max"] < 1.0
    assert s["heap_peak_bytes"] < s["heap_device_bytes"]


def test_diode_cal_minimum_time_counts_from_the_first_triad(short_mission):
    """The first TRIAD may wait (gyro bias, Sun/field geometry): DIODE_CAL's minimum time is the
    calibrating filter's own run time, counted from that TRIAD, while its time cap counts from
    the mode entry."""
    from adcs import mekf

    app = make(ScriptedBoard(), start_mode="DIODE_CAL", diodecal_min_s=100, diodecal_max_s=1000)
    est = app.est
    est.filter = mekf.MEKF({"mode": "diode-cal"})
    est.filter.set_attitude(np.array([1.0, 0.0, 0.0, 0.0]))
    est.ready = True
    est.sig_groups = {"att_deg": 0.1, "bias_deg_s": 0.01, "C": 0.001, "alpha_deg": 0.1, "eps_deg": 0.1}
    t = app.clock.t_ns
    app.modes.mode_t0_ns = t - 300 * NS             # mode entered 300 s ago ...
    est.t0_ns = t - 50 * NS                         # ... TRIAD 50 s ago
    app._switch(app.modes.check(A.EXIT))
    assert app.mode == A.DIODE_CAL                  # converged, but the filter ran only 50 s
    est.t0_ns = t - 100 * NS
    app._switch(app.modes.check(A.EXIT))
    assert app.mode == A.FINE_DETUMBLE and app.cal.diodecal_done
    # on the twin: the first TRIAD came after the mode entry; the on-board albedo is the zonal model
    s = short_mission["summary"]
    t_init = [e["t_s"] for e in s["events"] if "initialised by TRIAD" in e["text"]]
    t_enter = [e["t_s"] for e in s["timeline"] if e["mode"] == "DIODE_CAL"]
    assert t_init and t_enter and t_init[0] > t_enter[0]
    alb = short_mission["adcs"].env.albedo
    assert alb is not None and alb.zonal


def test_twin_records_are_consistent(short_mission):
    a = short_mission["arrays"]
    n = len(a["t_s"])
    assert n == short_mission["summary"]["cycles"]
    assert np.all(np.diff(a["t_s"]) > 0)
    # coils are never energised in MAG_CAL (clean magnetometer samples)
    mc = a["mode"] == A.MAG_CAL
    assert mc.any() and np.all(a["dipole_cmd"][mc] == 0.0)


def test_twin_diode_sun_vector_has_albedo_removed():
    """Once the estimator runs, the flight's diode Sun vector is computed with the on-board
    albedo (at the attitude estimate) removed, I/C - a: it matches a desktop least squares
    with that albedo removed, not the one without."""
    from boards.twin.mission import run_mission
    from ground import metrics as M

    # the Monte Carlo's setup (epoch 2021-01-01: day side first), straight into DIODE_CAL
    r = run_mission("pycubed_1u", seed=5, duration_s=900,
                    config={"start_mode": "DIODE_CAL", "status_every": 0},
                    sim_overrides={"epoch.utc": "2021-01-01T00:00:00"})
    a = r["arrays"]
    ready = a["est_ready"] > 0.5
    removed = np.all(np.isfinite(a["albedo_est"]), axis=1)
    assert not removed[~ready].any()                       # no attitude yet: no albedo term
    amax = np.max(np.where(removed[:, None], a["albedo_est"], 0.0), axis=1)
    sel = np.nonzero(removed & (a["sun_valid"] > 0.5) & (amax > 0.005))[0]
    sel = sel[sel > 0]
    assert len(sel) > 15
    assert np.all(a["albedo_est"][sel] >= 0.0)
    d_with, d_without = [], []
    for i in sel:     # the parameters the flight used that cycle: the previous cycle's estimate
        C, al, ep = a["C_est"][i - 1], a["alpha_est"][i - 1], a["eps_est"][i - 1]
        I = a["sun_raw"][i][None]
        w = M.ls_sun_vector(I, C, al, ep, a["albedo_est"][i][None], threshold=0.05)
        wo = M.ls_sun_vector(I, C, al, ep, None, threshold=0.05)
        d_with.append(M.angle_deg(a["sun_body_est"][i][None], w)[0])
        d_without.append(M.angle_deg(a["sun_body_est"][i][None], wo)[0])
    assert np.median(d_with) < 0.05 < np.median(d_without)


@pytest.mark.slow
def test_twin_detumble_reduces_rate():
    from boards.twin.mission import run_mission
    dur = 2400 if os.environ.get("ADCS_FULL") == "1" else 900
    r = run_mission("pycubed_1u", seed=1, duration_s=dur, config={"detumble_exit_deg_s": 0.01, "status_every": 0},
                    sim_overrides={"attitude.initial": "tumbling"})
    a = r["arrays"]
    w = np.degrees(np.linalg.norm(a["omega_true"], axis=1))
    assert np.all(a["mode"] == A.DETUMBLE)
    assert w[-30:].mean() < 0.7 * w[:30].mean(), (w[:30].mean(), w[-30:].mean())


def test_twin_detumble_from_30_deg_s_exits_only_below_tau1():
    """Closed loop on the twin, default flight config (non-monotonic law, bias-tolerant exit), from
    30 deg/s about a random axis with the thesis priors (gyro bias N(0, 5 deg/s) per axis,
    uncalibrated magnetometer): the true rate falls and DETUMBLE is never left while the TRUE
    rate is above tau_1."""
    from boards.twin.mission import run_mission
    r = run_mission("pycubed_1u", seed=2, duration_s=700, config={"status_every": 0},
                    sim_overrides={"attitude.initial": "dispersed", "sensors.sun.albedo": False})
    a = r["arrays"]
    w = np.degrees(np.linalg.norm(a["omega_true"], axis=1))
    det = a["mode"] == A.DETUMBLE
    assert w[0] == pytest.approx(30.0, abs=0.1)
    assert w[det][-1] < 0.7 * w[0]
    if not det.all():
        k = int(np.argmin(det))                    # first cycle after DETUMBLE
        assert det[:k].all() and w[k] < 15.0, (k, w[k])


def test_twin_default_detumble_flies_the_non_monotonic_law_with_its_prediction():
    """The default DETUMBLE law ("dnm") on the twin from 30 deg/s, albedo on: the field predictor
    makes TRIAD attitudes from the raw magnetometer and the diodes when sunlit, and the true rate
    falls (the law itself: tests/firmware/test_detumble_dnm.py; its Monte Carlo: adcs detumble-mc)."""
    from boards.twin.mission import run_mission
    r = run_mission("pycubed_1u", seed=2, duration_s=600, config={"status_every": 0, "beacon_every": 0},
                    sim_overrides={"attitude.initial": "dispersed"})
    adcs, a = r["adcs"], r["arrays"]
    assert adcs.cfg.detumble_law == "dnm" and adcs.ctl.detumbler_rough.mode == "dnm"
    assert a["lit_true"].mean() > 0.9                       # this seed starts in sunlight (seed 1: eclipse)
    p = adcs.ctl.predictor
    assert p is not None and p.n_fix > 100 and p.have_rate, p.n_fix
    w = np.degrees(np.linalg.norm(a["omega_true"], axis=1))
    assert w[-30:].mean() < 0.7 * w[:30].mean(), (w[:30].mean(), w[-30:].mean())


def test_twin_detumble_triad_bias_beats_the_field_direction_tracker_at_slow_rates():
    """DETUMBLE at 3 deg/s on the twin, sunlit, held for 600 s: the gyro bias from the predictor's
    TRIADs (adcs.detumble.TriadBias) is within 0.05 deg/s of the simulator's bias (9.8 deg/s) and
    at most half the field-direction tracker's error; the law then flies on it (seed 2: 0.018
    against 0.16 deg/s)."""
    from boards.twin.mission import run_mission
    r = run_mission("pycubed_1u", seed=2, duration_s=600,
                    config={"detumble_hold_s": 86400, "status_every": 0, "beacon_every": 0},
                    sim_overrides={"orbit.M_deg_mean": 20.0, "attitude.initial": "dispersed",
                                   "attitude.omega0_min_deg_s": 3.0, "attitude.omega0_max_deg_s": 3.0})
    adcs, a = r["adcs"], r["arrays"]
    tb, bt = adcs.ctl.triad_bias, adcs.ctl.bias_tracker
    assert a["lit_true"].mean() > 0.99 and tb.valid and tb.n_sol >= 10, tb.n_sol
    truth = a["bias_true"][-1]
    e_tb = math.degrees(np.linalg.norm(np.array(tb.beta) - truth))
    e_bt = math.degrees(np.linalg.norm(np.array(bt.beta) - truth))
    assert math.degrees(np.linalg.norm(truth)) > 5.0
    assert e_tb < 0.05 and e_tb < 0.5 * e_bt, (e_tb, e_bt)
    assert r["summary"]["detumble_triad_bias_solves"] == tb.n_sol


def test_twin_runs_at_the_thesis_5hz_rate():
    from boards.twin.mission import run_mission
    r = run_mission("pycubed_1u", seed=4, duration_s=40, config={"cycle_ms": 200, "settle_ms": 50,
                                                                  "status_every": 0})
    s = r["summary"]
    a = r["arrays"]
    assert s["cycles"] == 200 and s["cycle_ms"] == 200
    # measurement instants: tick + settle, on the 0.1-s integrator grid (50 ms rounds up to 100 ms)
    np.testing.assert_allclose(np.diff(a["t_s"]), 0.2, atol=1e-9)
    assert r["adcs"].board.n_reads["mag"] == 200


def test_mekf_noise_figures_from_the_flight_config():
    # V_mag's reference-field term against an independent numpy Monte Carlo: a dipole
    # field at 420 km, |latitude| < 52 deg, 20 km per-axis position error, per-axis RMS
    # field change as a fraction of |B|
    rng = np.random.default_rng(3)
    m = np.array([0.0, 0.0, -1.0])

    def dipole(r):
        rn = np.linalg.norm(r, axis=-1, keepdims=True)
        rh = r / rn
        return (3.0 * np.sum(m * rh, -1, keepdims=True) * rh - m) / rn ** 3

    uv = rng.standard_normal((20000, 3))
    uv /= np.linalg.norm(uv, axis=1, keepdims=True)
    uv = uv[np.abs(uv[:, 2]) < math.sin(math.radians(52.0))]
    r = (6378.137 + 420.0) * uv
    b0 = dipole(r)
    db = dipole(r + 20.0 * rng.standard_normal(r.shape)) - b0
    frac_ref = math.sqrt(np.mean(np.sum(db ** 2, 1) / np.sum(b0 ** 2, 1)) / 3.0)
    a = make(ScriptedBoard(), orbit_alt_km=420.0, mekf_pos_sigma_km=20.0, mekf_mag_ref_frac=0.0,
             mekf_gyro_noise_rad_s=2.73e-4, mekf_gyro_walk_rad_s_rts=1.45e-5, mekf_att_noise_rad_rts=2e-5,
             mekf_mag_noise_uT=0.3, mekf_diode_noise=0.01, mekf_diode_resid=0.02,
             mekf_diode_cal_consider=True)
    mc = a.est.mekf_config("diode-cal")
    assert abs(mc["sigma_mag_frac"] - frac_ref) < 0.1 * frac_ref
    assert mc["gyro_noise_rad_s"] == 2.73e-4 and mc["q_bias_rad_s_rts"] == 1.45e-5
    assert mc["q_att_rad_rts"] == 2e-5 and mc["sigma_mag_uT"] == 0.3 and mc["consider_diode_cal"] is True
    assert abs(mc["sigma_diode"] - math.hypot(0.01, 0.02)) < 1e-12
    a2 = make(ScriptedBoard(), mekf_pos_sigma_km=20.0, mekf_mag_ref_frac=0.004)
    assert abs(a2.est.mekf_config("mekf")["sigma_mag_frac"] - math.hypot(frac_ref, 0.004)) < 0.1 * frac_ref
    from adcs import mekf
    f = mekf.MEKF(mc)                     # every key is an MEKF key with a valid value
    assert f.n == 24 and f.cfg["sigma_mag_frac"] == mc["sigma_mag_frac"]
    bad = config.Config({"mekf_gyro_noise_rad_s": -1.0})
    assert any("mekf_gyro_noise_rad_s" in e for e in bad.errors)


def test_gyro_bias_estimated_from_the_magnetometer_before_triad():
    """Before its first TRIAD the calibrating MEKF waits bias_init_s for an attitude-free
    gyro-bias estimate from the calibrated field direction (db/dt = b x (g - beta)); a 10 deg/s
    bias (a 2-sigma draw of the reference code's prior) is recovered to ~0.3 deg/s."""
    from scipy.spatial.transform import Rotation

    app = make(ScriptedBoard(), start_mode="DIODE_CAL")
    est = app.est
    m = app.meas
    est.reset_bias_init()
    rng = np.random.default_rng(4)
    w = np.array([0.05, -0.03, 0.04])                  # rad/s, body
    beta = np.radians([10.4, 2.9, -1.7])
    BN = np.array([20.0, -15.0, 35.0])
    collecting = []
    for k in range(70):
        t = float(k)
        R = Rotation.from_rotvec(w * t)                # body -> inertial (constant rate)
        mb = R.inv().apply(BN) + 0.3 * rng.standard_normal(3)
        g = w + beta + 2.7e-4 * rng.standard_normal(3)
        for i in range(3):
            m.mag_body[i] = float(mb[i])
            m.gyro[i] = float(g[i])
        m.ok_mag = m.ok_gyro = True
        m.t_ns = T0 + k * NS
        collecting.append(est._bias_init_step(m, True))
    assert all(collecting[:60]) and not collecting[-1]      # waits bias_init_s = 60 s, then done
    b = np.array(est.bias_init)
    assert np.degrees(np.max(np.abs(b - beta))) < 0.3, np.degrees(b - beta)
    # no calibrated magnetometer (e.g. the simultaneous filter): nothing to wait for
    app2 = make(ScriptedBoard(), start_mode="DIODE_CAL")
    app2.est.reset_bias_init()
    assert app2.est._bias_init_step(app2.meas, False) is False and app2.est.bias_init is None


def test_a_date_outside_the_igrf_table_is_flown_on_extrapolation_and_said():
    """2015 lies before IGRF-14's first epoch (2020): the on-board field is extrapolated (adcs.igrf),
    which the ADCS logs once and carries in telemetry flag bit 9; no fault, no SAFE."""
    b = ScriptedBoard()
    b.t = T0 - 11 * 365 * 86400 * NS                # ~2015
    adcs = make(b, start_mode="MAG_CAL", beacon_every=1)
    adcs.run(max_cycles=3)
    ev = [e[2] for e in adcs.events if "IGRF extrapolated" in e[2]]
    assert len(ev) == 1 and "-" in ev[0]             # years before the table
    assert adcs.faults == 0 and adcs.mode == A.MAG_CAL
    assert adcs.flags() & 512
    d = telemetry.decode_beacon(adcs.last_beacon)
    assert d["flags"] & 512
    b2 = ScriptedBoard()
    a2 = make(b2, start_mode="MAG_CAL")
    a2.run(max_cycles=3)
    assert not a2.flags() & 512 and not any("IGRF extrapolated" in e[2] for e in a2.events)
