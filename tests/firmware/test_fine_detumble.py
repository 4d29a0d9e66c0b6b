"""FINE_DETUMBLE's law (firmware/lib/adcs/control.py, Control.fine; config key fine_law).

The default, fine_law = "detumble", flies DETUMBLE's law (the discrete non-monotonic law with the
field prediction) on the MEKF's bias-corrected rate; "bcross" is the thesis's Eq. 5.1.  B-cross
cannot remove momentum along the field (its torque is -k (I - b b^T) omega) and, at a few deg/s,
asks for dipoles that the DRV8830 dead band mostly swallows, so it leaves the craft spinning
about the field line for most of an orbit.  Also POINTING's rule for a gyro or magnetometer outage
(coils off), the case that sent the fault campaign's run 173 back to FINE_DETUMBLE."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from ulab import numpy as unp

from adcs import config, detumble, pointing
from adcs.control import Control


class _Health:
    def call(self, f, what):
        return f()


def _control(**cfg):
    c = config.Config(cfg)
    config.cross_check(c)
    return Control(c, detumble, pointing, _Health()), c


def _meas(w, B, ok_gyro=True, ok_mag=True):
    return SimpleNamespace(ok_gyro=ok_gyro, ok_mag=ok_mag, omega_est=unp.array(w), mag_body=unp.array(B),
                           t_ns=0, in_sun=False, sun_valid=False, sun_body=unp.zeros(3))


def test_fine_law_bcross_is_thesis_eq_5_1_and_a_bad_name_is_reported():
    # B-cross: tau = m x B = -k (I - b b^T) omega for a rate across the field (no saturation)
    ctl, cfg = _control(fine_law="bcross")
    w, B = [0.0, 0.0, math.radians(0.5)], [30.0, 0.0, 0.0]
    out = unp.zeros(3)
    ctl.start_fine()
    ctl.fine(_meas(w, B), 1.0, out)
    tau = np.cross(np.array(out.tolist()), np.array(B) * 1e-6)
    assert tau == pytest.approx(-float(cfg.bcross_gain) * np.array(w), rel=1e-5)
    _, bad = _control(fine_law="bdot")
    assert bad.fine_law == "detumble" and any("'fine_law'" in e and "'bdot'" in e for e in bad.errors)


def test_fine_law_detumble_acts_on_the_bias_corrected_rate_and_needs_gyro_and_field():
    ctl, cfg = _control()
    assert cfg.fine_law == "detumble"
    w, B = [0.0, math.radians(2.0), math.radians(-1.0)], [30.0, 0.0, 0.0]    # the rate across the field
    out = unp.zeros(3)
    for ok_g, ok_m in ((False, True), (True, False)):
        ctl.fine(_meas(w, B, ok_g, ok_m), 1.0, out)
        assert out.tolist() == [0.0, 0.0, 0.0]
    ctl.start_fine()
    ctl.fine(_meas(w, B), 1.0, out)
    # no field prediction (no environment): the projection law, m = (k/|B|) (h x b) at its full
    # gain k1 (h across b), clipped per axis, through the dead-band modulator: a torque that
    # removes momentum, near the coil limits
    m = np.array(out.tolist())
    assert m[0] == 0.0 and np.all(np.abs(m[1:]) > 0.85 * 0.07)
    J = np.array(cfg.inertia_kg_m2)
    assert float(np.dot(np.cross(m, np.array(B) * 1e-6), J * np.array(w))) < 0.0
    assert np.all(np.abs(m) <= np.array(ctl.dipole_limits()) + 1e-7)


def test_twin_fine_detumble_with_the_detumble_law_reaches_tau_2_long_before_bcross():
    """Closed loop on the twin (simulator truth, thesis-stated noise, the DRV8830 chain), from
    4.4 deg/s with true calibrations stored: the default law leaves FINE_DETUMBLE for MEKF within
    1,000 s with the true rate below 1.5 deg/s; B-cross on the same start is still in
    FINE_DETUMBLE after 1,100 s (it takes about 1,530 s)."""
    from boards.twin.mission import run_mission
    from ground.cmd_faults import _seed_store

    def fly(law):
        r = run_mission("pycubed_1u", seed=3, duration_s=1100,
                        config={"status_every": 0, "start_mode": "FINE_DETUMBLE", "fine_law": law},
                        sim_overrides={"attitude.initial": "fixed", "attitude.q0": [1.0, 0.0, 0.0, 0.0],
                                       "attitude.omega0_rad_s": [math.radians(x) for x in (2.0, -3.0, 2.5)]},
                        drive_init=_seed_store("pointing"))
        assert r["summary"]["config_errors"] == []
        return [(t["t_s"], t["mode"]) for t in r["summary"]["timeline"]], r["arrays"]

    tl, a = fly("detumble")
    assert [m for _, m in tl[:2]] == ["FINE_DETUMBLE", "MEKF"] and tl[1][0] < 1000.0, tl
    k = int(np.searchsorted(a["t_s"], tl[1][0]))
    assert math.degrees(float(np.linalg.norm(a["omega_true"][k]))) < 1.5
    tl, a = fly("bcross")
    assert [m for _, m in tl] == ["FINE_DETUMBLE"], tl


def test_twin_gyro_outage_in_pointing_leaves_the_coils_off_instead_of_steering_on_a_held_rate():
    """A 300 s gyro outage while POINTING is still spinning up: no fresh rate, no command, so the
    true rate stays where it was.  Before, the spin law kept steering on the estimate's held rate,
    open loop, and the fault campaign's run 173 came out of a 300 s outage at 2.9 deg/s spinning at
    17 deg/s, past POINTING's 15 deg/s guard."""
    from boards.twin.faults import Fault, FaultBoard
    from boards.twin.mission import run_mission
    from ground.cmd_faults import _seed_store

    def wrap(board, cfg):
        return FaultBoard(board, Fault("gyro_dropout", t_s=560, dur_s=300, seed=1))

    r = run_mission("pycubed_1u", seed=3, duration_s=900, config={"status_every": 0},
                    sim_overrides={"attitude.initial": "fixed", "attitude.q0": [1.0, 0.0, 0.0, 0.0],
                                   "attitude.omega0_rad_s": [0.002, -0.003, 0.001]},
                    board_wrapper=wrap, drive_init=_seed_store("pointing"))
    tl = [(t["t_s"], t["mode"]) for t in r["summary"]["timeline"]]
    assert tl[-1][1] == "POINTING" and tl[-1][0] < 555.0, tl
    a = r["arrays"]
    t = a["t_s"]
    out = (t > 562.0) & (t < 858.0)
    assert np.all(np.asarray(a["dipole_cmd"])[out] == 0.0)
    w = np.degrees(np.linalg.norm(a["omega_true"], axis=1))
    k0, k1 = int(np.searchsorted(t, 561.0)), int(np.searchsorted(t, 859.0))
    assert abs(w[k1] - w[k0]) < 0.5, (w[k0], w[k1])
    ev = [e["text"] for e in r["summary"]["events"]]
    assert any("gyro lost" in e for e in ev) and any("gyro back" in e for e in ev), ev
