"""`adcs hitl` end to end without hardware: the truth simulator, the host loop,
the real firmware in simavr, and an emulated light box around it with a B-dot
stand-in for the satellite (ground/hitl_box.py)."""
import numpy as np
import pytest

from ground import hitl_protocol as P
from ground.hitl_box import EmulatedBox, SatelliteStandIn
from ground.hitl_link import ProtocolVersionError, TestbedLink
from ground.hitl_loop import (BoxGeometry, CoilCalibration, HitlLoop, LedCalibration, estimate_dipole,
                              light_field)
from ground.hitl_sim import TestbedSim
from sim import Simulator, load_scenario


def test_dipole_estimate_recovers_a_dipole_under_a_uniform_field():
    geom = BoxGeometry()
    m = np.array([0.03, -0.02, 0.045])
    c = np.array([20.0, -5.0, 40.0])
    from ground.hitl_loop import dipole_matrix_uT
    b = np.array([c + dipole_matrix_uT(r) @ m for r in geom.sensor_pos_m])
    m_est, c_est, rms = estimate_dipole(b, geom)
    assert np.allclose(m_est, m, atol=1e-9) and np.allclose(c_est, c, atol=1e-6) and rms < 1e-6
    # One sensor missing still leaves 15 equations in 6 unknowns.
    m_est, _, _ = estimate_dipole(b, geom, valid=[1, 1, 0, 1, 1, 1])
    assert np.allclose(m_est, m, atol=1e-9)


def _loop(tsim, sim, n_reconnects=3, gamma=(1.0,) * 6):
    coil = CoilCalibration()
    box = EmulatedBox(tsim, uT_per_code=coil.uT_per_code, gamma=gamma)
    sat = SatelliteStandIn(box)
    box.push_fields()

    def after(loop, codes):
        want = {a: 2048 + int(c) for a, c in zip("XYZ", codes)}
        for a, code in want.items():
            if tsim.dac_codes().get(a) != code:
                tsim.wait_for("DAC", lambda e, a=a, code=code: e["axis"] == a and e["code"] == code)
        sat.update(loop.dt)
        tsim.sleep_sim(0.015)

    loop = HitlLoop(lambda: TestbedLink(tsim.pty, reply_timeout=20.0), sim, LedCalibration(), coil,
                    time_scale=0, reconnects=n_reconnects, after_actuate=after)
    loop.true_dipole = lambda: box.sat_dipole.copy()
    return loop, box


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("pycubed_1u")


def test_hitl_loop_closes_through_the_box(built, scenario, tmp_path):
    sim = Simulator(scenario, seed=3)
    w0 = np.linalg.norm(sim.truth().omega_rad_s)
    free = Simulator(scenario, seed=3)             # the same spacecraft without control
    with TestbedSim(build=False) as tsim:
        loop, box = _loop(tsim, sim)
        summary = loop.run(8.0, progress=False)
        loop.save(tmp_path / "hitl.npz", summary)
    assert summary["status"] == "completed" and summary["steps"] == 40
    L = {k: np.asarray(v) for k, v in loop.log.items()}
    # The box magnetometers give back the satellite's dipole.
    assert np.max(np.abs(L["dipole_est_Am2"] - L["dipole_true_Am2"])) < 2e-4
    assert np.max(np.linalg.norm(L["dipole_true_Am2"], axis=1)) > 0.01
    # The Helmholtz codes reproduce the body field to half a code.
    B_box = L["coil_codes"] * CoilCalibration().uT_per_code + loop.coil_cal.lab_field_uT
    assert np.all(np.abs(B_box - L["B_body_uT"]) <= 0.5 * 0.0823 + 1e-9)
    # B-dot through the box detumbles the simulated spacecraft faster than no control.
    for _ in range(40):
        free.step(0.2, [0.0, 0.0, 0.0])
    w_free = np.linalg.norm(free.truth().omega_rad_s)
    w_end = np.linalg.norm(sim.truth().omega_rad_s)
    assert w0 - w_end > 5 * abs(w0 - w_free), (w0, w_end, w_free)
    # The log has every step, LED levels follow the simulated light.
    assert L["led_levels"].shape == (40, 6)
    assert np.all(L["led_levels"] == np.round(np.clip(L["led_target_am0"], 0, 1) * 65535))
    saved = np.load(tmp_path / "hitl.npz")
    assert saved["dipole_est_Am2"].shape == (40, 3)


def test_led_tables_linearise_a_nonlinear_led(built):
    gamma = np.array([2.0, 1.5, 2.2, 1.0, 2.5, 1.8])
    levels = [16384, 32768, 49152, 20000, 40000, 60000]
    with TestbedSim(build=False) as tsim:
        box = EmulatedBox(tsim, gamma=gamma)
        lk = TestbedLink(tsim.pty, reply_timeout=20.0)
        try:
            lk.hello(link_timeout_ms=5000)
            m = tsim.mark()
            lk.set_leds(levels)
            tsim.wait_for("LED", lambda e: e["n"][0][0] > 0, since=m)
            raw = box.diodes_lux() / box.lux_full
            m = tsim.mark()
            for k, g in enumerate(gamma):            # the inverse of each LED's curve
                lk.set_lut(k, P.gamma_lut(1.0 / g))  # (re-applies the current levels)
            want = [P.led_on_time(v, P.gamma_lut(1.0 / g)) for v, g in zip(levels, gamma)]
            tsim.wait_for("LED", lambda e: [n for n, _ in e["n"]] == want, since=m)
            lin = box.diodes_lux() / box.lux_full
        finally:
            lk.close()
    target = np.array(levels) / 65535
    assert np.max(np.abs(raw - target)[gamma != 1]) > 0.1          # uncorrected: far off
    assert np.max(np.abs(lin - target)) < 0.02                      # corrected: 8-bit PWM, 17 breakpoints


def test_hitl_survives_a_disconnect_and_stops_cleanly_without_one(built, scenario):
    for reconnects, want in ((2, "completed"), (0, "stopped: link lost at step 3")):
        sim = Simulator(scenario, seed=4)
        with TestbedSim(build=False) as tsim:
            loop, box = _loop(tsim, sim, n_reconnects=reconnects)

            def unplug(lp, i):
                if i == 3 and not getattr(lp, "_unplugged", False):
                    lp._unplugged = True
                    lp.link.ser.close()             # the USB cable comes out
            summary = loop.run(1.6, progress=False, before_step=unplug)
        assert summary["status"].startswith(want), summary
        n = len(loop.log["t_s"])
        assert n == (8 if reconnects else 3)
        assert list(loop.log["t_s"]) == pytest.approx([0.2 * i for i in range(n)])
        if reconnects:
            assert any("reconnected" in e for e in summary["events"])


def test_hitl_refuses_a_firmware_of_another_protocol_version(built, scenario, monkeypatch):
    sim = Simulator(scenario, seed=5)
    monkeypatch.setattr(P, "PROTO_MAJOR", 2)          # this host now speaks 2.x, the firmware 1.x
    with TestbedSim(build=False) as tsim:
        loop, _ = _loop(tsim, sim)
        with pytest.raises(ProtocolVersionError, match="protocol 1.x"):
            loop.run(1.0, progress=False)
    assert loop.log["t_s"] == []


def test_light_field_splits_the_sun_over_faces():
    class T:
        sun_body = np.array([0.6, -0.8, 0.0])
        lit_fraction = 1.0
        albedo = np.zeros(6)
    out = light_field(T)
    assert np.allclose(out, [0.6, 0, 0, 0.8, 0, 0])


def test_unchanged_flight_code_detumbles_inside_the_box(built):
    """firmware/code.py on the twin's strict shim, its board inside the
    emulated box: its diodes see the LEDs, its magnetometer the Helmholtz
    field, its coil commands reach the box magnetometers, and the host feeds
    the estimated dipole to the dynamics."""
    from ground.hitl_flight import box_after_actuate, run_flight_in_box
    sc = load_scenario("pycubed_1u", {"attitude.initial": "tumbling"})
    sim = Simulator(sc, seed=2)
    free = Simulator(sc, seed=2)
    w0 = np.linalg.norm(sim.truth().omega_rad_s)
    with TestbedSim(build=False) as tsim:
        coil = CoilCalibration()
        box = EmulatedBox(tsim, uT_per_code=coil.uT_per_code)
        box.push_fields()
        loop = HitlLoop(lambda: TestbedLink(tsim.pty, reply_timeout=20.0), sim, LedCalibration(), coil,
                        dt_s=0.5, time_scale=0, after_actuate=box_after_actuate(tsim))
        board, lines, status = run_flight_in_box(loop, box, 10.0)
    assert status == "completed"
    text = "\n".join(map(str, lines))
    assert "BOOT -> DETUMBLE" in text, text
    assert board.n_reads["mag"] >= 9 and board.n_reads["sun"] >= 9
    L = {k: np.asarray(v) for k, v in loop.log.items()}
    assert len(L["t_s"]) == 20
    m_true, m_est = L["dipole_true_Am2"], L["dipole_est_Am2"]
    assert np.max(np.abs(m_true)) > 0.03                     # the flight commanded its coils
    assert np.sqrt(np.mean((m_est - m_true) ** 2)) < 2e-3    # ... and the box saw them
    for _ in range(20):
        free.step(0.5, [0.0, 0.0, 0.0])
    w_free = np.linalg.norm(free.truth().omega_rad_s)
    w_end = np.linalg.norm(sim.truth().omega_rad_s)
    assert w0 - w_end > 5 * abs(w0 - w_free), (w0, w_end, w_free)


def test_light_field_albedo_as_a_nadir_source():
    q = np.array([np.cos(0.3), 0.0, np.sin(0.3), 0.0])        # some attitude
    from sim.simulator import quat_to_dcm
    r = np.array([7000.0, 0.0, 0.0])
    nadir_b = -(quat_to_dcm(q).T @ r) / 7000.0
    normals = np.array([[np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]
                        for a, e in zip([0, np.pi, np.pi / 2, -np.pi / 2, 0, np.pi],
                                        [-np.pi / 4, np.pi / 4, 0, 0, np.pi / 4, -np.pi / 4])])

    class T:
        sun_body = np.array([0.0, 0.0, 1.0])
        lit_fraction = 0.0                                     # eclipse: albedo only
        diode_normals = normals
        albedo = 0.3 * np.clip(normals @ nadir_b, 0, None)
    T.q, T.r_eci_km = q, r
    out = light_field(T)
    from ground.hitl_loop import FACE_NORMALS
    assert np.allclose(out, 0.3 * np.clip(FACE_NORMALS @ nadir_b, 0, None))


def test_cancel_mode_nulls_the_lab_field(built, scenario):
    sim = Simulator(scenario, seed=6)
    with TestbedSim(build=False) as tsim:
        loop, box = _loop(tsim, sim)
        loop.field_mode = "cancel"
        summary = loop.run(1.0, progress=False)
    assert summary["status"] == "completed"
    lab = box.lab + box.offsets.mean(axis=0)          # what the box measures with the coils at zero
    assert np.allclose(loop.coil_cal.lab_field_uT, lab, atol=0.02)
    # With the satellite's dipole fitted out, what is left at the box is the
    # lab field minus the coils' half-code quantisation.
    assert np.all(np.abs(np.asarray(loop.log["uniform_uT"])) < 0.5 * 0.0823 + 0.02)
