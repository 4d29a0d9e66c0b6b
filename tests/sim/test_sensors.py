"""Sensor and actuator models: noise statistics against the configured values,
bias random walk sigma*sqrt(dt), diode clipping before albedo, coil/driver model
and magnetometer leakage."""
import math

import numpy as np
import pytest

from sim import Simulator, load_scenario
from sim import sensors as S

QUIET = {"sensors.sun.albedo": False, "sensors.magnetometer.rate_hz": 10.0, "sensors.gyro.rate_hz": 10.0,
         "sensors.sun.rate_hz": 10.0, "sensors.position.rate_hz": 10.0}


@pytest.fixture(scope="module")
def log_and_sim():
    # find a sunlit start: epoch chosen so the first 600 s are partly lit for this seed
    sim = Simulator(load_scenario("pycubed_1u", QUIET), seed=11)
    log = sim.run(800.0)
    return log, sim


def _check_stats(resid, sigma, n_eff):
    m = resid.mean(axis=0)
    s = resid.std(axis=0, ddof=1)
    assert np.all(np.abs(m) < 4 * sigma / math.sqrt(n_eff)), (m, sigma)
    assert np.all(np.abs(s / sigma - 1.0) < 4 / math.sqrt(2 * n_eff)), (s, sigma)


def test_gyro_noise_statistics(log_and_sim):
    log, sim = log_and_sim
    r = log["gyro_meas_rad_s"] - log["omega_body_rad_s"] - log["gyro_bias_rad_s"]
    _check_stats(r, 2.73e-4, len(r))


def test_magnetometer_model_and_noise(log_and_sim):
    log, sim = log_and_sim
    pred = log["B_body_T"] @ sim.mag_T.T + sim.mag_bias_uT * 1e-6
    r = (log["mag_meas_T"] - pred) * 1e6
    _check_stats(r, 0.3, len(r))
    # T follows Eq. 3.11
    a, b, c, rho, lam, phi = sim.mag_params
    assert np.isclose(sim.mag_T[1, 0], b * math.sin(rho)) and np.isclose(sim.mag_T[2, 2], c * math.cos(phi) * math.cos(lam))
    assert sim.mag_T[0, 1] == 0 and sim.mag_T[0, 2] == 0 and sim.mag_T[1, 2] == 0


def test_position_noise(log_and_sim):
    log, sim = log_and_sim
    r = (log["pos_meas_eci_m"] - log["r_eci_m"]) / 1e3
    _check_stats(r, 20.0, len(r))


def test_diode_model_and_noise(log_and_sim):
    log, sim = log_and_sim
    direct = np.maximum(0.0, log["sun_body"] @ sim.diode_normals.T)
    lit = log["lit_fraction"]
    assert lit.max() == 1.0       # the residual test below covers sunlit samples
    r = log["sun_meas"] - sim.diode_C * (direct * lit[:, None] * _dist_factor(sim, log)[:, None] + log["albedo"])
    _check_stats(r, 0.01, len(r))
    dark = lit == 0.0
    if dark.any():   # in eclipse: zero signal plus noise, never clipped
        assert (log["sun_meas"][dark] < 0).any()


def _dist_factor(sim, log):
    e = sim._env_at(np.array([sim.t_s]))
    d = np.linalg.norm(e[0, 9:12] - e[0, 0:3])
    return np.full(len(log["t_s"]), (1.495978707e11 / d) ** 2)


def test_bias_random_walk_scales_with_sqrt_dt():
    sim = Simulator(load_scenario("pycubed_1u", dict(QUIET, **{"attitude.dt_s": 0.05, "sim.knot_s": 1.0})), seed=3)
    log = sim.run(600.0)
    d = np.diff(log["gyro_bias_rad_s"], axis=0)
    _check_stats(d / math.sqrt(0.05), 1.45e-5, len(d))


def test_diode_direct_term_clipped_before_albedo():
    class ConstAlbedo:
        def diode_irradiance(self, r, s, n):
            return np.full(len(n), 0.2)

    sc = load_scenario("pycubed_1u", {"sensors.sun.noise": 0.0, "sensors.sun.rate_hz": 10.0})
    sim = Simulator(sc, seed=1, albedo_model=ConstAlbedo())
    log = sim.run(20.0)
    back = (log["sun_body"] @ sim.diode_normals.T) < 0
    got = log["sun_meas"][back]
    C = np.broadcast_to(sim.diode_C, back.shape)[back]
    assert back.any() and np.allclose(got, C * 0.2)     # back-facing diodes keep their albedo light


def test_coils_drv8830_quantisation_saturation_and_leak():
    sc = load_scenario("pycubed_1u", {"sensors.magnetometer.noise_uT": 0.0})
    sim = Simulator(sc, seed=1)
    c = sim.coils
    m_max = 100 * 0.0064 / 45.0 * 63 * S.DRV8830_V_PER_STEP
    assert np.allclose(c.m_max, m_max)
    m = sim.step(0.1, [1.0, -1.0, 0.0])
    assert np.allclose(m, [m_max, -m_max, 0.0])
    step_m = 100 * 0.0064 / 45.0 * S.DRV8830_V_PER_STEP
    m = sim.step(0.1, [0.3 * m_max, 0.001 * m_max, 0.0])
    assert np.isclose(m[0] / step_m, round(m[0] / step_m)) and m[1] == 0.0   # below VSET 6 coasts
    # leak: magnetometer differs by T-independent leak_uT_per_Am2 * m while energised
    s_on = sim.read_sensors().mag_uT
    sim.coils_off()
    sim2 = Simulator(sc, seed=1)
    sim2.step(0.1, [1.0, -1.0, 0.0]); sim2.step(0.1, [0.3 * m_max, 0.001 * m_max, 0.0]); sim2.coils_off()
    s_off = sim2.read_sensors().mag_uT
    assert np.allclose(s_on - s_off, 400.0 * m, atol=1e-9)


def test_device_realism_quantises_and_saturates():
    sc = load_scenario("pycubed_1u", {"sensors.realism": True, "sensors.sun.albedo": False,
                                      "sensors.sun.saturation": 0.5, "sensors.magnetometer.driver_gain": [1.75, 1.75, 0.8]})
    sim = Simulator(sc, seed=11)
    log = sim.run(300.0)
    g = log["gyro_meas_rad_s"]
    lsb = math.radians(500.0) / 32768.0
    assert np.allclose(g / lsb, np.round(g / lsb), atol=1e-6)
    m = log["mag_meas_T"] * 1e6
    assert np.allclose(m * 16.0, np.round(m * 16.0), atol=1e-6)
    s = log["sun_meas"]
    assert s.min() >= 0.0 and s.max() <= 0.5
    assert np.array_equal(log["sun_saturated"], s >= 0.5) and log["sun_saturated"].any()
    ideal = Simulator(load_scenario("pycubed_1u", {"sensors.sun.albedo": False}), seed=11).run(300.0)
    ratio = np.median(np.abs(m / (ideal["mag_meas_T"] * 1e6)), axis=0)
    assert np.allclose(ratio, [1.75, 1.75, 0.8], rtol=0.02)


def test_albedo_is_called_in_earth_fixed_frames():
    """The diode albedo the simulator logs equals the albedo model evaluated on
    independently built inputs: ECEF satellite position and Earth->Sun vector
    from brahe's GCRF->ITRF rotation, diode normals rotated body->GCRF by scipy
    and then into ECEF (the three frame defects of the thesis code, §7.1)."""
    import brahe as bh
    from scipy.spatial.transform import Rotation

    from sim import environment as env

    class Spy:
        def __init__(self):
            from sim.albedo import AlbedoModel

            self.m = AlbedoModel.load(quiet=True)

        def diode_irradiance(self, r, s, n):
            return self.m.diode_irradiance(r, s, n)

    spy = Spy()
    sc = load_scenario("pycubed_1u", {"sensors.sun.noise": 0.0})
    sim = Simulator(sc, seed=5, albedo_model=spy)
    sim.step(1.0)
    sim.read_sensors()
    tr = sim.truth()
    assert tr.lit_fraction == 1.0 and np.all(tr.albedo > 1e-3)      # sunlit, Earth in view
    R = np.asarray(bh.rotation_eci_to_ecef(sim.tb.epoch(sim.t_s)))
    s_eci = env.sun_eci_m(sim.tb, [sim.t_s], (tr.v_eci_km_s * 1e3)[None])[0]
    n_eci = Rotation.from_quat(np.roll(tr.q, -1)).apply(sim.diode_normals)
    want = spy.m.diode_irradiance(R @ (tr.r_eci_km * 1e3), R @ s_eci, (R @ n_eci.T).T)
    assert np.allclose(tr.albedo, want, rtol=1e-4, atol=1e-7)
    # attitude matters: flipping the body changes which diodes see the Earth
    flipped = spy.m.diode_irradiance(R @ (tr.r_eci_km * 1e3), R @ s_eci, -(R @ n_eci.T).T)
    assert not np.allclose(flipped, want, atol=1e-4)


def test_tsl2561_integration_time_sets_rate_lsb_and_clip():
    """integration_ms: one new diode reading per integration period; raw-count clip
    at the driver thresholds, counts proportional to the integration time."""
    base = {"sensors.realism": True, "sensors.sun.albedo": False, "sensors.sun.saturation": 0.5,
            "sensors.sun.rate_hz": 10.0}
    logs = {}
    for t_int in (402.0, 101.0):
        sim = Simulator(load_scenario("pycubed_1u", dict(base, **{"sensors.sun.integration_ms": t_int})), seed=11)
        logs[t_int] = sim.run(120.0)
        lsb, sat = S.tsl2561_scale(t_int, 0.5)
        s = logs[t_int]["sun_meas"]
        assert np.allclose(s / lsb, np.round(s / lsb), atol=1e-6)
        assert s.min() >= 0.0 and s.max() <= sat + 1e-12
        assert np.array_equal(logs[t_int]["sun_saturated"], s >= sat)
        # new readings (any diode changed) no more often than once per integration period
        t = logs[t_int]["t_s"]
        changed = np.nonzero(np.any(np.diff(s, axis=0) != 0, axis=1))[0] + 1
        n_periods = int(t[-1] * 1000.0 / t_int) + 1
        assert n_periods - 2 <= len(changed) + 1 <= n_periods
    assert S.tsl2561_scale(402.0, 0.5) == pytest.approx((0.5 / 65000.0, 0.5))
    lsb13, sat13 = S.tsl2561_scale(13.7, 1.0)
    assert sat13 == pytest.approx(4900.0 / 65000.0 * 402.0 / 13.7)          # ~2.2x the 402 ms clip
    assert lsb13 == pytest.approx(402.0 / 13.7 / 65000.0)
    # the 402 ms setting clips where the 101 ms one does not (clip 0.5 vs 1.13)
    assert logs[402.0]["sun_saturated"].any()
    assert logs[101.0]["sun_meas"].max() > 0.5
    with pytest.raises(Exception, match="integration_ms"):
        load_scenario("pycubed_1u", {"sensors.sun.integration_ms": 200.0})


def test_mag_T_reproduces_thesis_component_equations():
    """T of Eq. 3.11 applied to B equals the component form, Eqs. 2.10-2.12."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        a, b, c = 1.0 + 0.2 * rng.standard_normal(3)
        rho, lam, phi = np.radians(4.0) * rng.standard_normal(3)
        B = 40.0 * rng.standard_normal(3)
        Bx, By, Bz = B
        want = [a * Bx,
                b * (Bx * math.sin(rho) + By * math.cos(rho)),
                c * (Bx * math.sin(lam) + By * math.cos(lam) * math.sin(phi) + Bz * math.cos(lam) * math.cos(phi))]
        assert np.allclose(S.mag_T(a, b, c, rho, lam, phi) @ B, want, rtol=1e-13, atol=1e-12)


def test_magnetometer_range_clips_per_axis():
    """BMM150 ranges: +-range_uT on x, y and +-range_z_uT on z (realism only);
    a large coil leak drives the reading into the limits."""
    sc = load_scenario("pycubed_1u", {"sensors.realism": True, "sensors.sun.albedo": False,
                                      "sensors.magnetometer.range_uT": 100.0, "sensors.magnetometer.range_z_uT": 150.0,
                                      "actuators.coils.leak_uT_per_Am2": [5e4, 5e4, 5e4], "actuators.coils.driver": "ideal"})
    sim = Simulator(sc, seed=1)
    sim.step(0.1, [0.05, -0.05, 0.05])        # leak 2500 uT per axis
    m = sim.read_sensors().mag_uT
    assert np.allclose(m, [100.0, -100.0, 150.0])


def test_cloud_perturbation_of_the_albedo_map():
    """sensors.sun.albedo_cloud_sigma draws a seeded lognormal "weather" factor on the truth
    reflectivity map: positive, <= 1, mean-preserving before the clip, spatially smooth, the same
    for the same seed, and without touching any other random stream of the simulator."""
    from sim.albedo import cloud_perturbed
    base = np.full((180, 288), 0.3)
    a = cloud_perturbed(base, 0.3, 10.0, np.random.default_rng(7))
    b = cloud_perturbed(base, 0.3, 10.0, np.random.default_rng(7))
    assert np.array_equal(a, b) and np.all(a >= 0.0) and np.all(a <= 1.0)
    ratio = np.log(a / 0.3)
    assert abs(ratio.std() - 0.3) < 0.02 and abs(np.exp(ratio).mean() - 1.0) < 0.05
    # smooth over ~10 deg: neighbouring cells nearly equal, far cells independent
    assert np.corrcoef(ratio[:, :-1].ravel(), ratio[:, 1:].ravel())[0, 1] > 0.95
    assert np.array_equal(cloud_perturbed(base, 0.0, 10.0, np.random.default_rng(1)), base)
    with pytest.raises(ValueError, match="cloud sigma"):
        cloud_perturbed(base, -0.1, 10.0, np.random.default_rng(1))
    s0 = Simulator(load_scenario("pycubed_1u"), seed=3)
    s1 = Simulator(load_scenario("pycubed_1u", {"sensors.sun.albedo_cloud_sigma": 0.3}), seed=3)
    if s0.albedo_model is None or s0.albedo_model.is_fallback:
        pytest.skip("TOMS grid not available (../shared/data/albedo or $ADCS_ALBEDO_GRID)")
    assert not np.array_equal(s0.albedo_model.refl, s1.albedo_model.refl)
    assert "clouds" in s1.albedo_model.source
    r0, r1 = s0.read_sensors(), s1.read_sensors()
    assert np.array_equal(r0.gyro_rad_s, r1.gyro_rad_s) and np.array_equal(r0.mag_uT, r1.mag_uT)
    assert np.array_equal(r0.pos_eci_km, r1.pos_eci_km)


def test_coil_command_repeats_and_the_truth_cache_change_no_number():
    """Speed-ups (issue 16 item 2) with the same numbers: a repeated coil command is answered
    from the last results, bit for bit what a fresh coil set computes (signed zeros, both
    drivers); truth rows are computed once per integrator step and shared by read_sensors()
    and truth(), which returns copies (changing them changes nothing)."""
    sc = load_scenario("pycubed_1u", {"sensors.sun.albedo": False})
    for driver in ("drv8830", "ideal"):
        cfg = dict(sc["actuators"]["coils"], driver=driver)
        a, rng = S.CoilSet(cfg), np.random.default_rng(3)
        cmds = [rng.standard_normal(3) * 0.02 for _ in range(4)] + [np.zeros(3), -np.zeros(3), [0.0, -0.0, 1e-9]]
        for cmd in cmds + cmds[::-1] + cmds:
            got = a.command(cmd)
            ref = S.CoilSet(cfg).command(cmd)
            assert got.tobytes() == ref.tobytes() and a.m.tobytes() == ref.tobytes()
            got[:] = 99.0                                     # the caller's copy, not the memo
        assert a.command(cmds[0]).tobytes() == S.CoilSet(cfg).command(cmds[0]).tobytes()
        with pytest.raises(ValueError, match="finite"):
            a.command([np.nan, 0.0, 0.0])
    sim, ref = Simulator(sc, seed=4), Simulator(sc, seed=4)
    for k in range(5):
        t1 = sim.truth()
        t1.q[:] = 0.0                                         # scribbling on a copy
        s1 = sim.read_sensors()
        t2 = sim.truth()
        ref._truth_cache = None                               # the reference recomputes every time
        r_t = ref.truth()
        ref._truth_cache = None
        r_s = ref.read_sensors()
        for key in ("q", "omega_rad_s", "B_body_uT", "sun_body", "r_eci_km", "r_ecef_km", "v_ecef_km_s"):
            assert getattr(t2, key).tobytes() == getattr(r_t, key).tobytes(), key
        assert s1.mag_uT.tobytes() == r_s.mag_uT.tobytes() and s1.gyro_rad_s.tobytes() == r_s.gyro_rad_s.tobytes()
        sim.step(0.3, [0.01, 0.0, -0.01])
        ref.step(0.3, [0.01, 0.0, -0.01])
