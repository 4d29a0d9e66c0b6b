"""The PyCubed's board module and chip drivers flying the twin through register-level fakes fed by
the simulator (boards/twin/driver_board.py, ``adcs mission --board drivers``).

Every reading goes simulator -> chip registers (the chip's encoding, chip frame) -> the driver's
I2C transfers on the shim's busio -> the PyCubed board's rotation into the body frame, and every
dipole goes the other way through the DRV8830 registers: so the readings equal the simulator's
within one LSB, the dipole the simulator flies is the DRV8830-quantised command (dead band
included), and a closed-loop mission flies on it."""
import json
import math

import pytest

from boards.twin import shimpath


@pytest.fixture
def boards():
    shimpath.activate()
    from boards.twin.adcs_board import Board
    from boards.twin.driver_board import DriverBoard
    from sim import Simulator, load_scenario

    sim = Simulator(load_scenario("pycubed_1u"), seed=3)
    twin = Board(sim, duration_s=600)
    drv = DriverBoard(twin)
    yield twin, drv
    drv.close()


def test_readings_equal_the_simulator_within_one_lsb(boards):
    twin, drv = boards
    D = drv.D
    for _ in range(5):
        g, m, s = [0.0] * 3, [0.0] * 3, [0.0] * 6
        gt, mt, st = [0.0] * 3, [0.0] * 3, [0.0] * 6
        assert drv.read_gyro(g) and drv.read_mag(m)
        drv.read_sun(s)
        twin.read_gyro(gt), twin.read_mag(mt), twin.read_sun(st)
        # one LSB per chip axis, rotated into the body: at most sqrt(3)/2 LSB of error per body axis
        assert max(abs(a - b) for a, b in zip(g, gt)) <= 0.87 * D.GYRO_LSB_RAD_S
        assert max(abs(a - b) for a, b in zip(m, mt)) <= 0.87 * D.MAG_XY_LSB_UT
        for j in range(6):
            if drv.sun_saturated & (1 << j):
                continue
            if st[j] * D.SUN_COUNTS_AM0[j] <= D.SUN_DARK_COUNTS:
                assert s[j] == 0.0                                    # the driver's dark rule
            else:
                assert s[j] == pytest.approx(st[j], abs=0.5 / D.SUN_COUNTS_AM0[j] + 1e-12)
        drv.wait_until(drv.time_ns() + 10 ** 9)
    counts = drv.chip_counts()
    assert counts["imu"] >= 10 and counts["sun"] >= 30


def test_dipole_reaches_the_simulator_through_the_drv8830_steps(boards):
    twin, drv = boards
    D = drv.D
    m = [0.021, -0.013, 0.030]
    drv.set_dipole(m)
    flown = list(twin._dipole)                    # the dipole the twin board steps the simulator with
    assert flown == pytest.approx(drv.dipole_B, abs=0)
    # and the simulator flies it as the driver chain made it: its own per-body-axis DRV8830 model
    # (other steps, and the panels are 45 deg from the body axes) does not quantise it again
    twin.wait_until(int(twin.time_ns()) + 10 ** 8)
    assert list(twin.sim.coils.m) == pytest.approx(drv.dipole_B, abs=1e-12)
    # per panel axis: two coils of half the axis's dipole each, 64 voltage steps of 1.285*4/64 V
    step_P = [0.5 * D.COIL_DIPOLE_MAX_AM2[a] * (4 * 1.285 / 64.0) / D.COIL_VMAX for a in range(3)]
    m_P = [sum(D.DCM_PB[i][k] * m[k] for k in range(3)) for i in range(3)]
    f_P = [sum(D.DCM_PB[i][k] * flown[k] for k in range(3)) for i in range(3)]
    for a in range(3):
        assert f_P[a] == pytest.approx(m_P[a], abs=2 * step_P[a])          # each coil within half a step
        n = f_P[a] / (2 * step_P[a])                                       # whole steps on both coils
        assert abs(n - round(n)) < 1e-6
    # below the DRV8830's lowest code (VSET 6) the driver coasts: no dipole at all
    drv.set_dipole([1e-4, 0.0, 0.0])
    assert max(abs(v) for v in twin._dipole) == 0.0 and not twin.coils_energised
    drv.set_dipole(m)
    drv.coils_off()
    assert not twin.coils_energised and all(c.regs[0] == 0 for c in drv.coil_chips)


def test_time_is_the_simulators(boards):
    twin, drv = boards
    t = drv.time_ns()
    assert t == twin.time_ns()
    drv.wait_until(t + 2 * 10 ** 9)
    assert drv.time_ns() == twin.time_ns() and abs(drv.time_ns() - (t + 2 * 10 ** 9)) <= twin.h_ns


def test_mission_with_the_drivers_flies(tmp_path):
    from ground import cli

    out = tmp_path / "m"
    assert cli.main(["mission", "--board", "drivers", "--duration-s", "240", "--out", str(out), "--no-progress"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["board"] == "pycubed" and s["faults"] == 0 and s["read_errors"] == 0
    assert s["chip_transfers"]["imu"] >= 2 * 200 and s["chip_transfers"]["coil"] > 0
    assert [e["mode"] for e in s["timeline"]][:2] == ["DETUMBLE", "MAG_CAL"]
    assert math.isfinite(s["rate_true_deg_s_final"])
