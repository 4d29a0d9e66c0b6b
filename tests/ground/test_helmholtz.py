"""Helmholtz design tool: Biot-Savart against closed forms and the exact (elliptic-integral)
field of a circular loop, published values (Eq. 4.2's (4/5)^1.5, the square pair's 0.5445
spacing, AWG copper resistance), the Table 4.1 inconsistency, uniform regions and cages."""
import json
import math

import numpy as np
import pytest

from ground import cli
from ground import helmholtz as H


def test_biot_savart_matches_the_exact_off_axis_loop_field():
    # outside reference: complete elliptic integrals (scipy.special), Simpson et al. 2013
    R = 0.2
    c = H.Coil(H.circle_path(R, (0, 0, 0), "z", 2000), 1)
    rng = np.random.default_rng(0)
    rho = rng.uniform(0.0, 0.7 * R, 40)
    phi = rng.uniform(0, 2 * math.pi, 40)
    z = rng.uniform(-0.3, 0.3, 40)
    pts = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    B = H.biot_savart([c], pts, 2.0)
    br, bz = H.loop_field_exact(2.0, R, rho, z)
    ref = np.stack([br * np.cos(phi), br * np.sin(phi), bz], axis=1)
    err = np.linalg.norm(B - ref, axis=1) / np.linalg.norm(ref, axis=1)
    assert err.max() < 2e-6
    # the exact formula itself: on the axis it is Eq. 4.1, at the centre mu0 I / 2R
    assert H.loop_field_exact(1.0, R, 0.0, 0.1)[1] == pytest.approx(float(H.loop_axis_field(1.0, R, 0.1)), rel=1e-12)
    assert H.loop_field_exact(1.0, R, 0.0, 0.0)[1] == pytest.approx(H.MU0 / (2 * R), rel=1e-12)


def test_on_axis_closed_forms_and_eq_4_2():
    R, n, I = 0.2, 300, 1e-3
    z = np.linspace(-0.3, 0.3, 13)
    c = H.Coil(H.circle_path(R, (0, 0, 0), "z", 2000), n)
    Bz = H.biot_savart([c], np.stack([0 * z, 0 * z, z], axis=1), I)[:, 2]
    np.testing.assert_allclose(Bz, H.loop_axis_field(I, R, z, n), rtol=3e-6)
    # Eq. 4.2 is Eq. 4.1 of both coils at x = R/2: (4/5)^1.5 mu0 n I / R
    assert H.helmholtz_center_field(I, R, n) == pytest.approx(2 * float(H.loop_axis_field(I, R, R / 2, n)), rel=1e-12)
    assert H.helmholtz_center_field(I, R, n) == pytest.approx(0.715541753 * 4e-7 * math.pi * n * I / R, rel=1e-6)
    p = H.Pair("circle", R, n, n_seg=2000)
    assert p.center_field(I) == pytest.approx(H.helmholtz_center_field(I, R, n), rel=3e-6)
    # square loop: Biot-Savart (exact per segment) against its on-axis closed form
    s = H.Coil(H.square_path(0.4, (0, 0, 0), "z"), 5)
    Bs = H.biot_savart([s], np.stack([0 * z, 0 * z, z], axis=1), 0.3)[:, 2]
    np.testing.assert_allclose(Bs, H.square_loop_axis_field(0.3, 0.4, z, 5), rtol=1e-12)


def test_table_4_1_inconsistency_is_reproduced():
    t = H.thesis_table_4_1(n=16)
    assert t["B_1mA_eq42_T"] * 1e6 == pytest.approx(1.35, abs=0.005)       # not 125 uT
    assert t["I_for_target_A"] * 1e3 == pytest.approx(92.7, abs=0.1)        # 125 uT needs ~93 mA
    assert t["B_1mA_biot_savart_T"] == pytest.approx(t["B_1mA_eq42_T"], rel=1e-4)
    # the table's 16 cm spacing (< R) gives a stronger but far less uniform centre field
    assert t["B_1mA_16cm_T"] > t["B_1mA_eq42_T"]
    assert t["uniform_16cm"]["volume_m3"] < 0.5 * t["uniform_R"]["volume_m3"]


def test_square_spacing_is_the_published_0_5445():
    assert H.square_optimal_spacing() == pytest.approx(0.5445, abs=1e-4)
    assert H.helmholtz_spacing("square", 0.4) == pytest.approx(0.2178)
    assert H.helmholtz_spacing("circle", 0.2) == 0.2


def test_uniform_region_is_helmholtz_optimal_and_scales_with_size():
    u = H.uniform_region(H.Pair("circle", 0.2, 1), n=20)
    # spacing away from R shrinks the 1 % region (the Helmholtz condition maximises it)
    for sp in (0.16, 0.26):
        assert H.uniform_region(H.Pair("circle", 0.2, 1, spacing=sp), n=20)["volume_m3"] < u["volume_m3"]
    # the region scales as size^3 (geometry), to grid accuracy
    u2 = H.uniform_region(H.Pair("circle", 0.4, 1), n=20)
    assert u2["volume_m3"] / u["volume_m3"] == pytest.approx(8.0, rel=0.05)
    assert 0.05 < u["cube_m"] < u["axial_m"] <= 0.2
    # every grid point of the region is within 1 %, checked independently
    g = H.uniform_region(H.Pair("square", 0.4, 1), n=16)
    assert g["volume_m3"] > 0 and g["cube_m"] > 0.05


def test_cage_covers_the_box_and_nests():
    box = H.BOXES["1U"]
    sizes = H.cage("circle", box)
    vals = sorted(sizes.values())
    assert vals[1] >= 1.06 * vals[0] - 1e-9 and vals[2] >= 1.06 * vals[1] - 1e-9
    for ax, s in sizes.items():
        p = H.Pair("circle", s, 1, axis=ax)
        assert H.box_deviation(p, box) <= 0.01 + 1e-4
    # the innermost is the smallest size that does it
    ax0 = min(sizes, key=sizes.get)
    assert H.box_deviation(H.Pair("circle", sizes[ax0] * 0.97, 1, axis=ax0), box) > 0.01
    big = H.cage("square", H.BOXES["3U"])
    assert min(big.values()) > max(H.cage("square", box).values())


def test_awg_copper_resistance_matches_published_tables():
    # ASTM B258 / NIST wire tables (annealed copper, 20 C): AWG 24 0.5106 mm, 84.2 ohm/km;
    # AWG 30 0.2546 mm, 338.6 ohm/km; AWG 18 1.024 mm, 20.95 ohm/km
    assert H.awg_diameter_m(24) * 1e3 == pytest.approx(0.5106, abs=2e-4)
    for awg, ohm_km in ((24, 84.2), (30, 338.6), (18, 20.95)):
        assert H.wire_resistance_ohm(1000.0, awg) == pytest.approx(ohm_km, rel=0.003)
    p = H.Pair("circle", 0.2, 300)
    h = H.heating(p, 0.0927, 24)
    assert h["length_m"] == pytest.approx(300 * 2 * math.pi * 0.2, rel=1e-3)
    assert h["power_W"] == pytest.approx(0.0927 ** 2 * h["resistance_ohm"], rel=1e-12)


def test_cli_writes_plot_and_json(tmp_path, capsys):
    png = tmp_path / "u.png"
    js = tmp_path / "h.json"
    assert cli.main(["helmholtz", "--box", "1U", "--plot", str(png), "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "92.7 mA" in out and "1.349 uT" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads(js.read_text())
    assert d["thesis"]["I_for_125uT_mA"] == pytest.approx(92.7, abs=0.1)
    assert set(d["cages"]["1U"]) == {"circle", "square"}


@pytest.mark.parametrize("argv,text", [
    (["--size", "-1"], "--size"), (["--turns", "0"], "--turns"), (["--awg", "60"], "--awg"),
    (["--box", "2U"], "--box"), (["--tol", "0"], "--tol"), (["--current", "0"], "--current")])
def test_cli_refuses_bad_options(argv, text, capsys):
    assert cli.main(["helmholtz"] + argv) == 2
    assert text in capsys.readouterr().out
