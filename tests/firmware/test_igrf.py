"""adcs.igrf (float32, on board) against the official IGRF-14 check values and ppigrf."""
import csv
import datetime as dt
import math
import os
from pathlib import Path

import numpy
import ppigrf
import pytest
from ulab import numpy as np

from adcs import frames as F
from adcs.igrf import IGRF
from boards.twin import heap
from ground import gen_igrf

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "firmware" / "lib" / "adcs" / "igrf14.txt"
RNG = numpy.random.default_rng(14)


def _shared_igrf():
    base = os.environ.get("ADCS_SHARED_DIR")
    cands = [Path(base) / "data"] if base else []
    cands.append(REPO.parent / "shared" / "data")
    for c in cands:
        f = c / "igrf" / "igrf14_test_values.csv"
        if f.is_file():
            return f
    return None


OFFICIAL = _shared_igrf()


def _ppigrf_gc(r_km, colat_deg, elon_deg, when, degree=13):
    br, bt, bp = ppigrf.igrf_gc(r_km, colat_deg, elon_deg, when, max_degree=degree)
    return numpy.array([numpy.ravel(br), numpy.ravel(bt), numpy.ravel(bp)]).T    # (n, 3) nT


def test_committed_file_is_the_generator_output(tmp_path):
    out = gen_igrf.generate(out=str(tmp_path / "igrf14.txt"))
    assert Path(out).read_text() == COMMITTED.read_text(), "regenerate with python -m ground.gen_igrf"
    assert COMMITTED.stat().st_size < 6000


@pytest.mark.shared
@pytest.mark.skipif(OFFICIAL is None, reason="IGRF-14 official test values not found: expected "
                    "../shared/data/igrf/igrf14_test_values.csv beside the repo (or set ADCS_SHARED_DIR)")
def test_official_igrf14_check_values(tmp_path):
    """BGS check values (ciaranbe/pyIGRF tests_igrf14.py, rows 1-12 'current').  Acceptance bar
    of the data README for float64 codes is 0.015 nT; float32 synthesis adds up to ~0.01 nT."""
    path = gen_igrf.generate(1900.0, 2030.0, str(tmp_path / "igrf_full.txt"))
    m = IGRF(13, path=path)
    out = np.zeros(3)
    worst = 0.0
    n = 0
    with open(OFFICIAL) as f:
        for row in csv.DictReader(f):
            if row["status"] != "current":
                continue              # row 13: pre-release coefficients (README: do not use)
            t = F.year_start_ns(int(float(row["date_decimal_year"])))
            m.field_spherical(float(row["radius_km"]), math.radians(float(row["colatitude_deg"])),
                              math.radians(float(row["east_longitude_deg"])), t, out)
            got = numpy.array([-out[1], out[2], -out[0]]) * 1000.0          # X, Y, Z in nT
            exp = numpy.array([float(row[k]) for k in ("X_north_nT", "Y_east_nT", "Z_down_nT")])
            worst = max(worst, float(numpy.max(numpy.abs(got - exp))))
            n += 1
    assert n == 12
    assert worst < 0.03, worst


@pytest.mark.parametrize("degree", [13, 10, 8, 5])
def test_against_ppigrf_random_leo_2020_2030(degree):
    """Same truncation degree as ppigrf: the difference is float32 arithmetic only."""
    m = IGRF(degree)
    out = np.zeros(3)
    worst = 0.0
    for _ in range(4):
        when = dt.datetime(2020, 1, 1) + dt.timedelta(seconds=float(RNG.uniform(0, 10 * 365.25 * 86400)))
        when = when.replace(microsecond=0)
        t = F.t_ns_from_utc(when.year, when.month, when.day, when.hour, when.minute, when.second)
        r = 6371.2 + RNG.uniform(300.0, 900.0, 6)
        th = numpy.degrees(numpy.arccos(RNG.uniform(-1, 1, 6)))
        ph = RNG.uniform(-180.0, 180.0, 6)
        ref = _ppigrf_gc(r, th, ph, when, degree)
        for i in range(6):
            m.field_spherical(float(r[i]), math.radians(th[i]), math.radians(ph[i]), t, out)
            worst = max(worst, float(numpy.max(numpy.abs(numpy.array(out.tolist()) * 1000.0 - ref[i]))))
    assert worst < 0.05, "degree %d: %.4f nT" % (degree, worst)


def test_truncation_error_is_what_lower_degrees_cost():
    """Degree 13 vs lower degrees, both on board: the model truncation is the real price."""
    t = F.t_ns_from_utc(2026, 6, 1)
    full = IGRF(13)
    low = IGRF(5)
    a = np.zeros(3)
    b = np.zeros(3)
    worst = 0.0
    for _ in range(20):
        u = RNG.normal(size=3)
        r = np.array((u / numpy.linalg.norm(u) * 6878.0).tolist())
        full.field_ecef(r, t, a)
        low.field_ecef(r, t, b)
        worst = max(worst, float(numpy.max(numpy.abs(numpy.array(a.tolist()) - numpy.array(b.tolist())))))
    assert 0.05 < worst < 1.0          # uT: tens to hundreds of nT at 500 km


def test_ecef_and_eci_components():
    m = IGRF(13)
    when = dt.datetime(2027, 9, 23, 4, 5, 6)
    t = F.t_ns_from_utc(2027, 9, 23, 4, 5, 6)
    x, y, z = 3000.0, -4500.0, 4200.0
    r = math.sqrt(x * x + y * y + z * z)
    th = math.acos(z / r)
    ph = math.atan2(y, x)
    br, bt, bp = _ppigrf_gc(r, math.degrees(th), math.degrees(ph), when)[0] / 1000.0
    rh = numpy.array([x, y, z]) / r
    thh = numpy.array([math.cos(th) * math.cos(ph), math.cos(th) * math.sin(ph), -math.sin(th)])
    phh = numpy.array([-math.sin(ph), math.cos(ph), 0.0])
    expect = br * rh + bt * thh + bp * phh
    out = np.zeros(3)
    m.field_ecef(np.array([x, y, z]), t, out)
    assert numpy.max(numpy.abs(numpy.array(out.tolist()) - expect)) < 5e-5          # uT = 0.05 nT
    # ECI: rotate position in, field out
    fr = F.Frames()
    mm = numpy.array(fr.matrix(t).tolist())
    r_eci = np.array((mm.T @ numpy.array([x, y, z])).tolist())
    m.field_eci(r_eci, t, out)
    assert numpy.max(numpy.abs(numpy.array(out.tolist()) - mm.T @ expect)) < 2e-4


def test_pole_is_finite_and_continuous():
    m = IGRF(13)
    t = F.t_ns_from_utc(2025, 1, 1)
    at = np.zeros(3)
    near = np.zeros(3)
    m.field_ecef(np.array([0.0, 0.0, 6800.0]), t, at)
    m.field_ecef(np.array([0.01, 0.0, 6800.0]), t, near)        # 10 m off the pole
    a = numpy.array(at.tolist())
    assert numpy.all(numpy.isfinite(a))
    assert numpy.max(numpy.abs(a - numpy.array(near.tolist()))) < 1e-3


def test_secular_variation_and_extrapolation():
    m = IGRF(13)
    out = np.zeros(3)
    r, th, ph = 6800.0, 1.0, 0.5
    m.field_spherical(r, th, ph, F.t_ns_from_utc(2030, 1, 1), out)
    assert not m.extrapolated
    ref = _ppigrf_gc(r, math.degrees(th), math.degrees(ph), dt.datetime(2030, 1, 1))[0]
    assert numpy.max(numpy.abs(numpy.array(out.tolist()) * 1000 - ref)) < 0.05
    m.field_spherical(r, th, ph, F.t_ns_from_utc(2032, 1, 1), out)
    assert m.extrapolated


def test_bad_inputs_raise():
    m = IGRF(8)
    out = np.zeros(3)
    # outside the coefficient table: no longer an error (issue 15), an extrapolation with a flag
    # (tests/firmware/test_igrf_robust.py)
    m.field_ecef(np.array([7000.0, 0, 0]), F.t_ns_from_utc(2019, 6, 1), out)
    assert m.extrapolated and m.years_outside < 0
    m.field_ecef(np.array([7000.0, 0, 0]), F.t_ns_from_utc(2036, 6, 1), out)
    assert m.extrapolated and m.years_outside > 6
    with pytest.raises(ValueError, match="metres"):
        m.field_ecef(np.array([7.0e6, 0, 0]), F.t_ns_from_utc(2026, 6, 1), out)
    with pytest.raises(ValueError, match="> 1000 km"):
        m.field_ecef(np.array([0.0, 0, 0]), F.t_ns_from_utc(2026, 6, 1), out)
    m14 = IGRF(14)                     # more than the file has: its degree, with the reason
    assert m14.degree == 13 and "degree 14 > 13" in m14.load_error
    with pytest.raises(TypeError, match="t_ns must be an int"):
        m.field_ecef(np.array([7000.0, 0, 0]), 8.0e17, out)


def test_device_memory_is_preallocated():
    with heap.measure() as build:
        m = IGRF(13)
    out = np.zeros(3)
    r = np.array([6000.0, 2000.0, 3000.0])
    t = F.t_ns_from_utc(2026, 6, 1)
    m.field_eci(r, t, out)
    with heap.measure() as call:
        m.field_eci(r, t + 10 ** 9, out)
    assert build.live_bytes < 12000            # coefficient + work arrays at degree 13
    assert call.live_bytes == 0                # nothing kept per call
    assert call.peak_bytes < 4096              # only short temporaries


def test_coefficient_file_path_when_frozen_into_the_firmware():
    # a module frozen into CircuitPython has a relative __file__ ("adcs/igrf.py"): the
    # coefficients are then the drive's /lib/adcs/igrf14.txt; a file on disk keeps its folder
    from adcs import igrf
    assert igrf._default_path("adcs/igrf.py") == "/lib/adcs/igrf14.txt"
    assert igrf._default_path("/lib/adcs/igrf.py") == "/lib/adcs/igrf14.txt"
    assert igrf._default_path("/home/u/firmware/lib/adcs/igrf.py") == "/home/u/firmware/lib/adcs/igrf14.txt"
    assert igrf._default_path("C:\\u\\lib\\adcs\\igrf.py") == "C:/u/lib/adcs/igrf14.txt"
    assert os.path.exists(igrf._default_path())         # this checkout: next to igrf.py
