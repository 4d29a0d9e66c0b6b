"""Scenario files and determinism: built-ins load, invalid values are rejected
with the field and its allowed range, orbit priors never give e < 0, the same
seed reproduces a run bit for bit, and batch logs equal what read_sensors()
returns when stepping."""
import numpy as np
import pytest

from sim import ScenarioError, Simulator, load_scenario

FAST = {"sensors.sun.albedo": False}


@pytest.mark.parametrize("name,mass", [("pycubed_1u", 1.3), ("pycubed_1_5u", 1.9), ("pycubed_3u", 4.0)])
def test_builtin_scenarios_load(name, mass):
    sc = load_scenario(name)
    assert sc["spacecraft"]["mass_kg"] == mass
    assert sc["orbit"]["forces"]["gravity_degree"] >= 20
    assert 5400 < sc["orbit"]["period_s"] < 5700
    J = np.array(sc["spacecraft"]["inertia_kg_m2"])
    assert 1e-3 < J[0, 0] < 0.1


@pytest.mark.parametrize("override,needle", [
    ({"orbit.i_deg_mean": 200.0}, "orbit.i_deg_mean = 200.0 is out of range [0, 180]"),
    ({"attitude.dt_s": 0.0}, "attitude.dt_s = 0.0 is out of range [0.001, 1]"),
    ({"sensors.profile": "loud"}, "allowed: thesis-stated, thesis-effective"),
    ({"spacecraft.mass_kg": "heavy"}, "spacecraft.mass_kg = 'heavy' must be a number in [0.05, 200]"),
    ({"orbit.forces.drag": 1}, "orbit.forces.drag = 1 must be true or false"),
    ({"orbit.foo": 1}, "unknown key orbit.foo"),
    ({"spacecraft.dims_m": [0.1, 0.1]}, "spacecraft.dims_m = [0.1, 0.1] must be a list of 3 numbers"),
    ({"spacecraft.inertia_kg_m2": [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 5e-3]]}, "triangle inequality"),
    ({"orbit.forces.gravity_order": 21}, "gravity_order = 21 must not exceed gravity_degree = 20"),
    ({"orbit.kind": "keplerian", "orbit.a_km": 6500.0}, "orbit.a_km = 6500.0 is out of range [6528, 50000]"),
    ({"attitude.initial": "fixed", "attitude.q0": [1.0, 1.0, 0.0, 0.0]}, "must be a unit quaternion"),
])
def test_invalid_scenarios_name_field_and_range(override, needle):
    with pytest.raises(ScenarioError) as e:
        load_scenario("pycubed_1u", override)
    assert needle in str(e.value)
    assert "pycubed_1u.toml" in str(e.value)


def test_bad_file_and_name(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[orbit]\nkind = sampled\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(str(p))
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        load_scenario("nope")


def test_profiles_differ_as_documented():
    a = load_scenario("pycubed_1u", {"sensors.profile": "thesis-stated"})
    b = load_scenario("pycubed_1u", {"sensors.profile": "thesis-effective"})
    assert a["sensors"]["magnetometer"]["noise_uT"] == 0.3
    assert b["sensors"]["magnetometer"]["noise_uT"] < 1e-6
    assert a["sensors"]["gyro"]["noise_rad_s"] == 2.73e-4 and np.isclose(b["sensors"]["gyro"]["noise_rad_s"], 5.46e-5)
    # an explicit value beats the profile
    c = load_scenario("pycubed_1u", {"sensors.profile": "thesis-effective", "sensors.magnetometer.noise_uT": 0.5})
    assert c["sensors"]["magnetometer"]["noise_uT"] == 0.5


def test_sampled_eccentricity_never_negative():
    sc = load_scenario("pycubed_1u")
    es = []
    for seed in range(300):
        el = Simulator._draw_orbit(sc["orbit"], np.random.default_rng(seed))
        es.append(el["e"])
        assert 6378.1363 + 380 < el["a_km"] * (1 + el["e"]) < 6378.1363 + 460
    es = np.array(es)
    assert es.min() >= 0.0 and (es > 0.0015).any()


def test_same_seed_bit_for_bit_and_different_seed_differs():
    a = Simulator(load_scenario("pycubed_1u", FAST), seed=7).run(120.0)
    b = Simulator(load_scenario("pycubed_1u", FAST), seed=7).run(120.0)
    c = Simulator(load_scenario("pycubed_1u", FAST), seed=8).run(120.0)
    for k in a:
        if k == "wall_s":
            continue
        assert np.array_equal(a[k], b[k]), k
    assert not np.array_equal(a["q_body_to_eci"], c["q_body_to_eci"])
    assert not np.array_equal(a["r_eci_m"], c["r_eci_m"])


def test_batch_log_equals_stepping_reads():
    sc = load_scenario("pycubed_1u", FAST)
    log = Simulator(sc, seed=3).run(30.0)
    sim = Simulator(sc, seed=3)
    rows = [sim.read_sensors()]
    for _ in range(300):
        sim.step(0.1, (0.0, 0.0, 0.0))
        rows.append(sim.read_sensors())
    g = np.array([r.gyro_rad_s for r in rows])
    m = np.array([r.mag_uT for r in rows]) * 1e-6
    s = np.array([r.sun for r in rows])
    p = np.array([r.pos_eci_km for r in rows]) * 1e3
    assert np.array_equal(np.array([r.t_ns for r in rows]), log["t_ns"])
    assert np.allclose(g, log["gyro_meas_rad_s"], rtol=0, atol=1e-15)
    assert np.allclose(m, log["mag_meas_T"], rtol=0, atol=1e-15)
    assert np.allclose(s, log["sun_meas"], rtol=0, atol=1e-14)
    assert np.allclose(p, log["pos_meas_eci_m"], rtol=0, atol=1e-6)
    tr = sim.truth()
    assert np.allclose(tr.q, log["q_body_to_eci"][-1], rtol=0, atol=1e-15)


def test_step_rejects_non_multiple_dt():
    sim = Simulator(load_scenario("pycubed_1u", FAST), seed=1)
    with pytest.raises(ValueError, match="multiple of attitude.dt_s"):
        sim.step(0.15)
    sim.step(0.3)
    assert sim.t_ns - sim.epoch_t_ns == 300_000_000


def test_tle_scenario_and_truth_command(tmp_path):
    """A TLE orbit through the scenario file path and `adcs truth` end to end."""
    from ground import cli

    l1 = "1 25544U 98067A   25152.00000000  .00016717  00000-0  10270-3 0  9991"
    l2 = "2 25544  51.6400 200.0000 0003000 100.0000 260.0000 15.50000000    05"
    out = tmp_path / "t.npz"
    rc = cli.main(["truth", "--scenario", "pycubed_1u", "--seed", "2", "--duration", "20", "--out", str(out),
                   "--set", "orbit.kind=tle", "--set", "orbit.tle_line1=" + l1, "--set", "orbit.tle_line2=" + l2,
                   "--set", "sensors.sun.albedo=false", "--log-every", "1.0"])
    assert rc == 0
    d = np.load(out)
    assert d["t_s"].shape == (21,) and d["t_s"][-1] == 20.0
    r = np.linalg.norm(d["r_eci_m"], axis=1)
    assert 6.6e6 < r.min() < r.max() < 6.9e6
    assert np.allclose(np.linalg.norm(d["q_body_to_eci"], axis=1), 1.0)
    assert str(d["quaternion_convention"]).startswith("scalar-first")
    assert cli.main(["truth", "--scenario", "pycubed_1u", "--out", str(out), "--set", "orbit.i_deg_mean=500"]) == 2


def test_dispersed_initial_rate_magnitude_and_axis():
    """attitude.initial = 'dispersed': |w0| uniform in [min, max] deg/s about a uniform random axis,
    seeded; min > max refused naming both keys."""
    mags, axes = [], []
    for seed in range(40):
        sc = load_scenario("pycubed_1u", {"attitude.initial": "dispersed", "attitude.omega0_min_deg_s": 10.0,
                                          "attitude.omega0_max_deg_s": 30.0, "sensors.sun.albedo": False})
        w = Simulator(sc, seed=seed).truth().omega_rad_s
        mags.append(np.degrees(np.linalg.norm(w)))
        axes.append(w / np.linalg.norm(w))
    mags = np.array(mags)
    assert mags.min() >= 10.0 - 1e-9 and mags.max() <= 30.0 + 1e-9 and mags.std() > 3.0
    assert np.linalg.norm(np.mean(axes, axis=0)) < 0.4          # no preferred direction
    sc = load_scenario("pycubed_1u", {"attitude.initial": "dispersed", "sensors.sun.albedo": False})
    w1 = Simulator(sc, seed=3).truth().omega_rad_s
    assert np.degrees(np.linalg.norm(w1)) == pytest.approx(30.0, abs=1e-9)   # default: exactly 30 deg/s
    np.testing.assert_array_equal(w1, Simulator(sc, seed=3).truth().omega_rad_s)
    with pytest.raises(ScenarioError, match="omega0_min_deg_s = 40 must not exceed attitude.omega0_max_deg_s = 30"):
        load_scenario("pycubed_1u", {"attitude.initial": "dispersed", "attitude.omega0_min_deg_s": 40.0})
