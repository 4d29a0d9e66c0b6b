"""Tests of the Earth-albedo truth model (sim/albedo.py).

Outside references: the eight reference cases of Bhanderi's MATLAB Earth Albedo Toolbox
(../shared/data/albedo/matlab_toolbox_cases.npz, 1e-9 relative cell by cell), the reference
figure of 375.9 W/m² (0.275 AM0) at 400 km with the Sun at the zenith (anchors.md §5.4), and
1-D quadratures of the Lambertian-sphere integrals for a uniform-reflectivity Earth (scipy),
which do not use any grid.
"""

import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate

import sim.albedo as alb
from sim.albedo import (AM0_W_M2, EARTH_RADIUS_M, AlbedoFallbackWarning, AlbedoGridError,
                        AlbedoModel, albedo_cells, install_grid)

REPO = Path(__file__).resolve().parents[2]


def _shared_dir():
    env = os.environ.get("ADCS_SHARED_DIR")
    cands = [Path(env), Path(env) / "data"] if env else []
    cands.append(REPO.parent / "shared" / "data")
    for c in cands:
        if (c / "albedo" / "matlab_toolbox_cases.npz").is_file():
            return c
    return None


SHARED = _shared_dir()
needs_shared = pytest.mark.skipif(
    SHARED is None,
    reason="albedo reference data not found: expected ../shared/data/albedo/ beside the repo "
           "(or set ADCS_SHARED_DIR) with toms_reflectivity_2005_mean.npy and "
           "matlab_toolbox_cases.npz")


@pytest.fixture(scope="module")
def toms():
    return np.load(SHARED / "albedo" / "toms_reflectivity_2005_mean.npy")


@pytest.fixture(scope="module")
def cases():
    with np.load(SHARED / "albedo" / "matlab_toolbox_cases.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def model(toms):
    return AlbedoModel(toms, source="test")


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _cell_centre_dir(lat_deg, lon_deg):
    la, lo = math.radians(lat_deg), math.radians(lon_deg)
    return np.array([math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)])


# ------------------------------------------------------------------------------------------
# The toolbox reference cases
# ------------------------------------------------------------------------------------------

@pytest.mark.shared
@needs_shared
@pytest.mark.parametrize("k", range(8))
def test_toolbox_reference_cases_cell_by_cell(k, toms, cases, model):
    assert float(cases["earth_radius_m"]) == EARTH_RADIUS_M
    assert float(cases["am0_W_m2"]) == AM0_W_M2
    sat, sun = cases["sat_ecef_m"][k], cases["sun_ecef_m"][k]
    expected = cases["irradiance_W_m2"][k]
    got = albedo_cells(sat, sun, toms)
    assert got.shape == expected.shape == (180, 288)
    # same cells contribute (the toolbox's clipped-incidence cells carry ~1e-17 W/m², not 0)
    np.testing.assert_array_equal(got != 0, expected != 0)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=0.0)
    total = float(cases["total_W_m2"][k])
    if total == 0.0:
        assert got.sum() == 0.0
    else:
        assert got.sum() == pytest.approx(total, rel=1e-9, abs=0.0)
    # the fast model (candidate culling + cache) gives the same matrix and total
    np.testing.assert_allclose(model.cells(sat, sun), expected, rtol=1e-9, atol=0.0)
    assert model.total_irradiance(sat, sun) * AM0_W_M2 == pytest.approx(total, rel=1e-9,
                                                                        abs=1e-300)


@pytest.mark.shared
@needs_shared
def test_reference_scale_400km_sun_at_zenith(model):
    # anchors.md §5.4 / data/albedo/README.md: 375.9 W/m² = 0.275 AM0
    sat = np.array([EARTH_RADIUS_M + 400e3, 0.0, 0.0])
    sun = np.array([1.496e11, 0.0, 0.0])
    tot = model.total_irradiance(sat, sun)
    assert tot * AM0_W_M2 == pytest.approx(375.9, abs=0.05)
    assert tot == pytest.approx(0.275, abs=0.0005)


# ------------------------------------------------------------------------------------------
# Physics against independent quadratures (uniform reflectivity, no grid in the reference)
# ------------------------------------------------------------------------------------------

RHO_UNIFORM = 0.3


def _sphere_integrals(r):
    """Sun at the sub-satellite zenith, Sun infinitely far, uniform ρ: (Σ P, nadir-diode E)."""
    R = EARTH_RADIUS_M
    gmax = math.acos(R / r)

    def common(g):
        d2 = R * R + r * r - 2 * R * r * math.cos(g)
        d = math.sqrt(d2)
        cos_out = (r * math.cos(g) - R) / d      # at the cell, towards the satellite
        return d, AM0_W_M2 * RHO_UNIFORM * math.cos(g) * cos_out / (math.pi * d2) \
            * 2 * math.pi * R * R * math.sin(g)

    def total(g):
        return common(g)[1]

    def nadir(g):
        d, p = common(g)
        return p * (r - R * math.cos(g)) / d     # n = -r̂, n·ĝ at the satellite

    t = integrate.quad(total, 0.0, gmax, epsabs=0, epsrel=1e-12, limit=200)[0]
    n = integrate.quad(nadir, 0.0, gmax, epsabs=0, epsrel=1e-12, limit=200)[0]
    return t, n


@pytest.mark.parametrize("alt_km", [400.0, 800.0])
def test_uniform_sphere_matches_quadrature(alt_km):
    m = AlbedoModel(np.full((180, 288), RHO_UNIFORM), source="uniform")
    # put satellite and Sun over a cell centre so the toolbox's sub-solar quantisation is void
    u = _cell_centre_dir(0.5, 0.625)
    r = EARTH_RADIUS_M + alt_km * 1e3
    sat, sun = u * r, u * 1.496e11
    t_ref, n_ref = _sphere_integrals(r)
    assert m.total_irradiance(sat, sun) * AM0_W_M2 == pytest.approx(t_ref, rel=2e-3)
    e = m.diode_irradiance(sat, sun, np.stack([-u, u]))
    assert e[0] * AM0_W_M2 == pytest.approx(n_ref, rel=2e-3)
    assert e[1] == 0.0                              # zenith-facing diode sees no Earth


def test_night_side_is_zero_and_terminator_partial():
    m = AlbedoModel(np.full((180, 288), RHO_UNIFORM), source="uniform")
    u = _cell_centre_dir(20.5, 40.625)
    sat = u * (EARTH_RADIUS_M + 500e3)
    normals = np.stack([-u, u, _unit(np.cross(u, [0, 0, 1]))])
    assert np.all(m.diode_irradiance(sat, -u * 1.496e11, normals) == 0.0)
    assert m.total_irradiance(sat, -u * 1.496e11) == 0.0
    day = m.total_irradiance(sat, u * 1.496e11)
    # Sun on the local horizon: roughly half the visible cap is lit, at grazing incidence
    east = _unit(np.cross([0, 0, 1], u))
    dusk = m.total_irradiance(sat, east * 1.496e11)
    assert 0.0 < dusk < 0.2 * day


def test_east_west_symmetry():
    m = AlbedoModel(np.full((180, 288), RHO_UNIFORM), source="uniform")
    u = _cell_centre_dir(0.5, 0.625)
    sat, sun = u * (EARTH_RADIUS_M + 450e3), u * 1.496e11
    east = _unit(np.cross([0, 0, 1], u))
    west = -east
    tilt = math.radians(60.0)
    n_e = math.cos(tilt) * (-u) + math.sin(tilt) * east
    n_w = math.cos(tilt) * (-u) + math.sin(tilt) * west
    e = m.diode_irradiance(sat, sun, np.stack([n_e, n_w, -u]))
    assert e[0] == pytest.approx(e[1], rel=1e-9)
    assert 0.0 < e[0] < e[2]


# ------------------------------------------------------------------------------------------
# Per-diode sum: attitude dependence and agreement with a brute-force sum
# ------------------------------------------------------------------------------------------

@pytest.mark.shared
@needs_shared
def test_diode_response_is_attitude_dependent(model):
    u = _unit([0.6, -0.3, 0.5])
    sat, sun = u * (EARTH_RADIUS_M + 420e3), _unit([0.7, -0.2, 0.5]) * 1.496e11
    east = _unit(np.cross([0, 0, 1], u))
    angles = np.radians([0, 30, 60, 89, 120, 180])
    normals = np.stack([math.cos(a) * (-u) + math.sin(a) * east for a in angles])
    e = model.diode_irradiance(sat, sun, normals)
    assert np.all(np.diff(e) < 0)            # tilting away from nadir lowers the albedo
    assert e[0] > 0.1                        # ≈ 0.1–0.3 AM0 facing nadir in daylight
    assert e[-1] == 0.0                      # facing zenith: nothing
    assert e[3] > 0.0                        # near-horizontal still sees the limb
    # single (3,) normal returns shape (1,)
    one = model.diode_irradiance(sat, sun, -u)
    assert one.shape == (1,) and one[0] == pytest.approx(e[0], rel=1e-12)


@pytest.mark.shared
@needs_shared
def test_model_equals_brute_force_along_random_trajectory(toms, cases):
    """Culling and the candidate cache change nothing: compare with albedo_cells (full grid)
    and an independent ĝ from the grid's lat/lon, along a seeded random walk of positions."""
    rng = np.random.default_rng(12345)
    m = AlbedoModel(toms, source="test", margin_rad=0.01)
    lat = np.radians(cases["cell_lat_deg"])[:, None]
    lon = np.radians(cases["cell_lon_deg"])[None, :]
    cells = EARTH_RADIUS_M * np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon),
                                       np.sin(lat) * np.ones_like(lon)], axis=-1)
    u = _unit(rng.normal(size=3))
    sun_dir = _unit(u + 0.5 * rng.normal(size=3))
    for k in range(24):
        # jumps both below and above the cache margin, altitudes 300–2000 km
        step = 0.004 if k % 3 else 0.05
        u = _unit(u + step * rng.normal(size=3))
        r = EARTH_RADIUS_M + rng.uniform(300e3, 2000e3)
        sat, sun = u * r, sun_dir * 1.496e11
        normals = np.array([_unit(v) for v in rng.normal(size=(6, 3))])
        ref = albedo_cells(sat, sun, toms)
        np.testing.assert_allclose(m.cells(sat, sun), ref, rtol=1e-12, atol=0.0)
        g = cells - sat
        g /= np.linalg.norm(g, axis=-1, keepdims=True)
        brute = np.array([(ref * np.maximum(0.0, g @ n)).sum() for n in normals]) / AM0_W_M2
        np.testing.assert_allclose(m.diode_irradiance(sat, sun, normals), brute, rtol=1e-9,
                                   atol=1e-15)
    assert 1 < m.rebuilds < 24          # the cache was both used and refreshed


@pytest.mark.shared
@needs_shared
def test_high_orbit_uses_whole_visible_hemisphere(toms, cases, model):
    k = list(cases["case_name"]).index("extra6")     # satellite at 1e6 km
    sat, sun = cases["sat_ecef_m"][k], cases["sun_ecef_m"][k]
    e = model.diode_irradiance(sat, sun, -_unit(sat))
    # the Earth subtends 0.365° from there, so n·ĝ >= cos(0.365°) = 1 - 2e-5 for every cell
    assert e[0] * AM0_W_M2 <= cases["total_W_m2"][k]
    assert e[0] * AM0_W_M2 == pytest.approx(cases["total_W_m2"][k], rel=2.1e-5)


# ------------------------------------------------------------------------------------------
# Grid loading, cache, fallback
# ------------------------------------------------------------------------------------------

@pytest.fixture
def no_grid(monkeypatch, tmp_path):
    """An environment where no grid can be found."""
    monkeypatch.delenv("ADCS_ALBEDO_GRID", raising=False)
    monkeypatch.delenv("ADCS_SHARED_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(alb, "_shared_candidates", lambda: [])
    monkeypatch.setattr(alb, "_packaged_candidates", lambda: [])
    return tmp_path


# ------------------------------------------------------------------------------------------
# The copy shipped with the package (sim/data/)
# ------------------------------------------------------------------------------------------

@pytest.fixture
def fresh_machine(monkeypatch, tmp_path):
    """No ../shared (ADCS_SHARED_DIR names an empty folder), no user cache, no $ADCS_ALBEDO_GRID:
    what a fresh clone sees."""
    empty = tmp_path / "empty_shared"
    empty.mkdir()
    monkeypatch.delenv("ADCS_ALBEDO_GRID", raising=False)
    monkeypatch.setenv("ADCS_SHARED_DIR", str(empty))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return empty


def test_packaged_grid_is_used_without_shared(fresh_machine):
    with warnings.catch_warnings():
        warnings.simplefilter("error")            # no fallback warning
        m = AlbedoModel.load()
    assert m.source == str(alb.packaged_grid_path()) and not m.is_fallback
    assert m.shape == alb.TOMS_SHAPE and m.refl.dtype == np.float64
    assert alb.grid_sha256(m.refl) == alb.PACKAGED_SHA256
    # the README's statistics of the TOMS grid (../shared/data/albedo/README.md)
    assert (round(float(m.refl.min()), 4), round(float(m.refl.max()), 4)) == (0.0675, 1.074)
    lat = np.radians(-89.5 + np.arange(180))
    w = np.sin(lat + np.radians(0.5)) - np.sin(lat - np.radians(0.5))
    assert float((m.refl * w[:, None]).sum() / (w.sum() * 288)) == pytest.approx(0.356, abs=5e-4)
    assert alb.find_grid() == alb.packaged_grid_path()


@pytest.mark.shared
@needs_shared
def test_packaged_grid_equals_the_reference_bundle(fresh_machine, toms):
    got = alb.load_grid(alb.packaged_grid_path())
    assert got.dtype == toms.dtype and got.shape == toms.shape
    assert got.tobytes() == np.ascontiguousarray(toms).tobytes()      # bit for bit
    assert alb.grid_sha256(toms) == alb.PACKAGED_SHA256


@pytest.mark.shared
@needs_shared
def test_simulator_albedo_identical_with_and_without_shared(fresh_machine, monkeypatch):
    """The truth simulator on a fresh machine (package copy) and beside ../shared (reference
    bundle) produce the same diode albedo, bit for bit."""
    import sim.simulator as simmod
    from sim import Simulator, load_scenario

    out = {}
    for tag, shared in (("package", str(fresh_machine)), ("shared", str(SHARED))):
        monkeypatch.setenv("ADCS_SHARED_DIR", shared)
        monkeypatch.setattr(simmod, "_ALBEDO_CACHE", {})        # load afresh from the search
        sim = Simulator(load_scenario("pycubed_1u"), seed=5)
        assert not sim.albedo_model.is_fallback
        rows = []
        for _ in range(60):                 # one orbit, sampled every 100 s
            sim.step(100.0)
            sim.read_sensors()
            rows.append(np.asarray(sim.truth().albedo, float))
        out[tag] = (sim.albedo_model.source, np.array(rows))
    assert out["package"][0] == str(alb.packaged_grid_path())
    assert out["shared"][0] == str(SHARED / "albedo" / alb.GRID_FILENAME)
    assert np.any(out["package"][1] > 0)
    np.testing.assert_array_equal(out["package"][1], out["shared"][1])


def test_damaged_packaged_grid_is_refused(fresh_machine, tmp_path, monkeypatch):
    good = alb.load_grid(alb.packaged_grid_path())
    bad = good.copy()
    bad[10, 20] += 1e-6
    d = tmp_path / "pkg"
    d.mkdir()
    np.savez_compressed(d / alb.PACKAGED_FILENAME, refl=bad)
    monkeypatch.setattr(alb, "packaged_grid_path", lambda: d / alb.PACKAGED_FILENAME)
    with pytest.raises(AlbedoGridError, match="damaged.*reinstall"):
        AlbedoModel.load()
    np.savez_compressed(d / "other.npz", refl=bad)      # a user's own .npz of that form loads
    assert AlbedoModel.load(d / "other.npz").refl[10, 20] == bad[10, 20]


def test_fallback_loads_with_warning(no_grid):
    with pytest.warns(AlbedoFallbackWarning) as rec:
        m = AlbedoModel.load()
    msg = str(rec[0].message)
    assert "fallback" in msg and "ADCS_ALBEDO_GRID" in msg and "install" in msg
    assert str(alb.cache_path()) in msg
    assert m.is_fallback and m.source == "fallback"
    assert m.shape == alb.FALLBACK_SHAPE
    # the zonal profile keeps the TOMS area-weighted mean (0.356) and is plausible physically
    lat = np.radians(-90 + (np.arange(m.shape[0]) + 0.5) * 180 / m.shape[0])
    w = np.cos(lat)
    assert float((m.refl.mean(axis=1) * w).sum() / w.sum()) == pytest.approx(0.356, abs=0.005)
    assert 0.1 < m.refl.min() and m.refl.max() < 1.1
    tot = m.total_irradiance([EARTH_RADIUS_M + 400e3, 0, 0], [1.496e11, 0, 0])
    assert 0.15 < tot < 0.35
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        AlbedoModel.load(quiet=True)       # quiet=True: no warning


@pytest.mark.shared
@needs_shared
def test_install_grid_into_cache_then_found(no_grid, toms):
    src = SHARED / "albedo" / "toms_reflectivity_2005_mean.npy"
    dst = install_grid(src)
    assert dst == alb.cache_path() and dst.is_file()
    assert str(no_grid) in str(dst)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = AlbedoModel.load()
    assert m.source == str(dst) and not m.is_fallback
    np.testing.assert_array_equal(m.refl, toms)


def test_env_var_and_explicit_path(no_grid, monkeypatch):
    g = np.full((18, 36), 0.25)
    p = no_grid / "g.npy"
    np.save(p, g)
    monkeypatch.setenv("ADCS_ALBEDO_GRID", str(p))
    m = AlbedoModel.load()
    assert m.source == str(p) and m.shape == (18, 36)
    m2 = AlbedoModel.load(p)
    assert m2.shape == (18, 36)
    monkeypatch.setenv("ADCS_ALBEDO_GRID", str(no_grid / "missing.npy"))
    with pytest.raises(AlbedoGridError, match="ADCS_ALBEDO_GRID"):
        AlbedoModel.load()
    with pytest.raises(AlbedoGridError, match="not found"):
        AlbedoModel.load(no_grid / "nope.npy")


@pytest.mark.parametrize("kind", ["1d", "nan", "percent", "negative", "garbage", "pickle",
                                  "npz", "strings"])
def test_malformed_grid_file_raises(kind, tmp_path):
    p = tmp_path / "bad.npy"
    if kind == "1d":
        np.save(p, np.ones(100))
        match = "2-D"
    elif kind == "nan":
        a = np.full((180, 288), 0.3)
        a[5, 7] = np.nan
        np.save(p, a)
        match = "non-finite"
    elif kind == "percent":
        np.save(p, np.full((180, 288), 35.0))
        match = "percent"
    elif kind == "negative":
        np.save(p, np.full((180, 288), -0.1))
        match = r"\[0, 2\]"
    elif kind == "garbage":
        p.write_bytes(b"this is not a numpy file at all")
        match = "cannot read"
    elif kind == "pickle":
        np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        match = "cannot read"
    elif kind == "npz":
        np.savez(p.with_suffix(".npz"), a=np.ones((4, 4)))
        p = p.with_suffix(".npz")
        match = "not a single .npy array"
    else:
        np.save(p, np.array([["a", "b"], ["c", "d"]]))
        match = "not numeric"
    with pytest.raises(AlbedoGridError, match=match):
        AlbedoModel.load(p)
    assert issubclass(AlbedoGridError, ValueError)


# ------------------------------------------------------------------------------------------
# Bad inputs
# ------------------------------------------------------------------------------------------

SAT = np.array([EARTH_RADIUS_M + 400e3, 0.0, 0.0])
SUN = np.array([1.496e11, 0.0, 0.0])
NORMALS = np.eye(3)


@pytest.fixture(scope="module")
def small_model():
    return AlbedoModel(np.full((36, 72), 0.3), source="small")


@pytest.mark.parametrize("sat,sun,match", [
    (np.zeros(3), SUN, "r_sat_ecef_m.*inside the Earth"),
    (SAT[:2], SUN, r"r_sat_ecef_m must have shape \(3,\)"),
    (np.ones((3, 1)), SUN, r"r_sat_ecef_m must have shape \(3,\)"),
    ([np.nan, 0, 7e6], SUN, "r_sat_ecef_m must be finite"),
    ([np.inf, 0, 0], SUN, "r_sat_ecef_m must be finite"),
    (SAT / 1e3, SUN, "r_sat_ecef_m.*inside the Earth"),      # km instead of m
    (SAT, np.zeros(3), "r_sun_ecef_m is the zero vector"),
    (SAT, [1.0, 2.0, 3.0], "r_sun_ecef_m.*inside the Earth"),
    (SAT, [1e11, np.nan, 0], "r_sun_ecef_m must be finite"),
    (SAT, "sun", "r_sun_ecef_m must be a 3-vector"),
])
def test_bad_positions_raise(small_model, sat, sun, match):
    with pytest.raises(ValueError, match=match):
        small_model.diode_irradiance(sat, sun, NORMALS)
    with pytest.raises(ValueError, match=match):
        small_model.total_irradiance(sat, sun)
    with pytest.raises(ValueError, match=match):
        albedo_cells(sat, sun, small_model.refl)


@pytest.mark.parametrize("normals,match", [
    (np.zeros(3), "norm 0"),
    (np.array([[1.0, 0, 0], [0, 0, 0]]), "row 1 has norm 0"),
    (np.array([[2.0, 0, 0]]), "unit vectors"),
    (np.ones((2, 4)) / 2, r"shape \(n, 3\)"),
    (np.ones((2, 3, 1)), r"shape \(n, 3\)"),
    (np.zeros((0, 3)), r"shape \(n, 3\)"),
    (np.array([[np.nan, 0, 0]]), "finite"),
])
def test_bad_normals_raise(small_model, normals, match):
    with pytest.raises(ValueError, match="normals_ecef"):
        small_model.diode_irradiance(SAT, SUN, normals)
    with pytest.raises(ValueError, match=match):
        small_model.diode_irradiance(SAT, SUN, normals)


def test_bad_refl_array_and_margin():
    with pytest.raises(AlbedoGridError, match="2-D"):
        albedo_cells(SAT, SUN, np.ones(10))
    with pytest.raises(AlbedoGridError, match="non-finite"):
        AlbedoModel(np.full((4, 4), np.inf))
    with pytest.raises(ValueError, match="margin_rad"):
        AlbedoModel(np.full((4, 4), 0.3), margin_rad=-1.0)


def test_bench_runs_and_reports(capsys, small_model):
    us = alb.bench(small_model, n_calls=50)
    out = capsys.readouterr().out
    assert "us/call" in out and us > 0


def _on_the_edge(rng, th0, ph0, r0, theta, phi):
    """Move the first quarter of the cells (theta, phi in place) onto the edge of the cap about
    (th0, ph0) seen from r0: great-circle angle acos(R/r0) + offsets of 0 .. +-1e-8 rad. -> their count."""
    k = theta.shape[0] // 4
    rho = math.acos(EARTH_RADIUS_M / r0)
    off = rng.choice([-1e-8, -1e-10, -1e-12, 0.0, 1e-12, 1e-10, 1e-8], k)
    az = rng.uniform(0, 2 * math.pi, k)
    p0 = np.array([math.sin(ph0) * math.cos(th0), math.sin(ph0) * math.sin(th0), math.cos(ph0)])
    e1 = _unit(np.cross(p0, [0.3, 0.5, 0.8]))
    e2 = np.cross(p0, e1)
    a = rho + off
    v = (np.cos(a)[:, None] * p0 + np.sin(a)[:, None] * (np.cos(az)[:, None] * e1 + np.sin(az)[:, None] * e2))
    theta[:k] = np.arctan2(v[:, 1], v[:, 0])
    phi[:k] = np.arccos(np.clip(v[:, 2], -1, 1))
    return k


def test_cap_mask_equals_arccos_on_every_cell():
    """_cap_mask takes the arccos only near the cap's edge: the same booleans as earthfov.m's
    arccos on every cell, including cells placed within 1e-12 .. 1e-8 rad of the edge."""
    rng = np.random.default_rng(7)
    n = 20000
    for _ in range(30):
        r0 = EARTH_RADIUS_M + rng.uniform(200e3, 3000e3)
        th0, ph0 = rng.uniform(-math.pi, math.pi), rng.uniform(0.0, math.pi)
        theta = rng.uniform(-math.pi, math.pi, n)
        phi = rng.uniform(0.0, math.pi, n)
        k = _on_the_edge(rng, th0, ph0, r0, theta, phi)
        args = (th0, ph0, r0, np.sin(phi), np.cos(phi), theta)
        m_fast, m_ref = alb._cap_mask(*args), alb._cap_mask_reference(*args)
        assert m_fast.dtype == bool and np.array_equal(m_fast, m_ref)
        assert 0 < m_ref[:k].sum() < k          # both sides of the edge were tried


def test_simulator_albedo_path_equals_the_checked_one(model):
    """The simulator's own call (_diode_irradiance, checks skipped) gives the public call's numbers."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        sat = _unit(rng.normal(size=3)) * (EARTH_RADIUS_M + 420e3)
        sun = _unit(sat + rng.normal(size=3)) * 1.496e11
        normals = np.array([_unit(v) for v in rng.normal(size=(6, 3))])
        a = model.diode_irradiance(sat, sun, normals)
        b = model._diode_irradiance(sat, sun, normals, False)
        assert np.array_equal(a, b)


def test_cap_kernel_equals_arccos_on_every_cell():
    """sim/_albedo_kernel.cap_masks (one pass, cos(θ0 - θ) once per distinct longitude, the arccos
    only near the edge) gives earthfov.m's booleans for one cap and for the intersection of two,
    with cells placed within 1e-12 .. 1e-8 rad of the edges and longitudes shared by many cells."""
    from sim import _albedo_kernel as AK

    rng = np.random.default_rng(11)
    n = 20000
    for _ in range(20):
        caps = []
        for _c in range(2):
            r0 = EARTH_RADIUS_M + rng.uniform(200e3, 3000e3) if _c == 0 else 1.496e11
            caps.append((rng.uniform(-math.pi, math.pi), rng.uniform(0.0, math.pi), r0))
        cols = rng.uniform(-math.pi, math.pi, 288)
        theta = cols[rng.integers(0, 288, n)]                  # a grid's shared longitudes
        phi = rng.uniform(0.0, math.pi, n)
        k = _on_the_edge(rng, *caps[0], theta, phi)              # a share of the cells on cap 0's edge
        sp, cp = np.sin(phi), np.cos(phi)
        ut, inv = np.unique(theta, return_inverse=True)
        refs = [alb._cap_mask_reference(t0, f0, rr, sp, cp, theta) for t0, f0, rr in caps]
        args = []
        for t0, f0, rr in caps:
            rh = alb._cap_rho(rr)
            args.append((math.sin(f0), math.cos(f0), math.cos(rh), rh, t0))
        for both in (False, True):
            m = np.empty(n, dtype=bool)
            cnt = AK.cap_masks(*args[0], both, *args[1], sp, cp, ut, inv.astype(np.int64), m)
            want = refs[0] & refs[1] if both else refs[0]
            assert np.array_equal(m, want) and cnt == int(want.sum())
        assert 0 < refs[0][:k].sum() < k                       # both sides of the edge were tried


def test_cell_kernel_equals_its_numpy_reference(model):
    """albedo.m's per-cell work in sim/_albedo_kernel's numba kernels gives the numpy form's numbers
    (P, d, |d|) on the TOMS grid, with and without the candidate disc's bound, day and night."""
    rng = np.random.default_rng(5)
    compared = 0
    for _ in range(150):
        sat = _unit(rng.normal(size=3)) * (EARTH_RADIUS_M + rng.uniform(300e3, 900e3))
        sun = _unit(rng.normal(size=3)) * 1.496e11
        u0, _, cs, lim = model._candidates(sat)
        for bound in (None, (u0, lim)):
            a = alb._cell_kernel(sat, sun, model.shape[0], model.shape[1], cs, bound, None)
            b = alb._cell_kernel_reference(sat, sun, model.shape[0], model.shape[1], cs, bound, None)
            assert (a is None) == (b is None)
            if a is not None:
                compared += 1
                for x, y in zip(a, b):
                    # (1e-12: a few ulps of libm cos/acos differences, e.g. 1.1e-13 on one cell on a Xeon)
                    np.testing.assert_allclose(x, y, rtol=1e-12, atol=0.0)
                    # bit for bit where the platform's libm cos/acos are numpy's (checked here)
                    if _libm_is_numpys():
                        assert np.array_equal(x, y)
    assert compared > 100


def _libm_is_numpys():
    x = np.linspace(-1.0, 1.0, 1001)
    return all(math.cos(math.acos(v)) == c for v, c in zip(x, np.cos(np.arccos(x))))
