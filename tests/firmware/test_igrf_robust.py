"""The on-board IGRF outside its coefficient table and with a bad coefficient file (issue 15).

* Times outside igrf14.txt (2020.0-2030.0) never raise: secular variation extrapolated
  linearly (forwards past 2030 as IGRF defines, backwards before 2020), held beyond
  EXTRAP_MAX_YEARS, flagged in ``extrapolated`` / ``years_outside``; checked against ppigrf.
* Inside the table the coefficients are bit for bit the old interpolation.
* A malformed coefficient file never raises: fuzzed (hypothesis, and a seeded corpus on
  CPython and under the real MicroPython 1.29 with a test-only array stand-in for ulab).
"""
import datetime as dt
import math
import os
import random

import numpy as onp
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from adcs import frames
from adcs.igrf import EXTRAP_MAX_YEARS, IGRF
from tests.firmware import fuzzcorpus
from tests.twin.mpy import FIRMWARE_LIB, run_micropython
from ulab import numpy as np

ppigrf = pytest.importorskip("ppigrf")

J2000 = dt.datetime(2000, 1, 1, 12)


def t_ns(d):
    delta = d - J2000
    return (delta.days * 86400 + delta.seconds) * 1_000_000_000


_rng = random.Random(5)
PTS = [(6371.2 + _rng.uniform(300, 800), _rng.uniform(5, 175), _rng.uniform(-180, 180)) for _ in range(40)]


def ours(m, d):
    o = np.zeros(3)
    out = []
    for r, th, ph in PTS:
        m.field_spherical(r, math.radians(th), math.radians(ph), t_ns(d), o)
        out.append([float(o[i]) * 1e3 for i in range(3)])
    return onp.array(out)


def pp(d, fn=None):
    r, th, ph = (onp.array(c) for c in zip(*PTS))
    Br, Bt, Bp = ppigrf.igrf_gc(r, th, ph, d, coeff_fn=fn or ppigrf.ppigrf.shc_fn)
    return onp.stack([Br[0], Bt[0], Bp[0]], axis=1)


def angle_deg(a, b):
    c = onp.sum(a * b, axis=1) / onp.linalg.norm(a, axis=1) / onp.linalg.norm(b, axis=1)
    return onp.degrees(onp.arccos(onp.clip(c, -1, 1)))


def test_in_table_coefficients_are_the_old_interpolation_bit_for_bit():
    m = IGRF(degree=13)
    ep = m._ep_ns
    rng = random.Random(1)
    for _ in range(300):
        t = rng.randrange(ep[0], ep[-1] + 1)
        m._t = None
        m.set_time(t)
        i = 0 if t < ep[1] else 1
        w = (t - ep[i]) / (ep[i + 1] - ep[i])
        g = np.zeros(m.n_terms)
        g[:] = m._gE[i + 1]
        g -= m._gE[i]
        g *= w
        g += m._gE[i]
        assert g.tolist() == m.g.tolist() and not m.extrapolated and m.years_outside == 0.0


def test_after_2030_is_the_linear_secular_variation_of_ppigrf():
    """2031-2034: ppigrf holds its 2030 coefficients past the end of its file, so the
    reference is ppigrf's own field continued linearly with its 2025-2030 secular
    variation, B(2025) + w (B(2030) - B(2025)), w = calendar time / 5 years."""
    m = IGRF(degree=13)
    b25, b30 = pp(dt.datetime(2025, 1, 1)), pp(dt.datetime(2030, 1, 1))
    for d in (dt.datetime(2031, 1, 1), dt.datetime(2032, 6, 15), dt.datetime(2033, 3, 1), dt.datetime(2034, 12, 31)):
        a = ours(m, d)
        w = (t_ns(d) - t_ns(dt.datetime(2025, 1, 1))) / (t_ns(dt.datetime(2030, 1, 1)) - t_ns(dt.datetime(2025, 1, 1)))
        ref = b25 + w * (b30 - b25)
        assert onp.abs(a - ref).max() < 0.2, d          # float32 cost (in the table: 0.05 nT)
        assert m.extrapolated and abs(m.years_outside - (d - dt.datetime(2030, 1, 1)).days / 365.25) < 1e-6


def test_extrapolation_accuracy_hindcast_with_igrf13(tmp_path):
    """What the SV extrapolation costs, measured where the answer is known: IGRF-13's
    table (2015, 2020, 2025 = 2020 + 5 y SV; ppigrf's IGRF13.shc) built into the on-board
    format and extrapolated 1.5-4.5 years past 2025, against IGRF-14.  Measured: max
    260 nT (1.5 y) to 433 nT (4.5 y), rms 87-143 nT, i.e. at most ~1 deg of field
    direction in LEO; the same order is expected for IGRF-14 past 2030."""
    from ground import gen_igrf

    path = str(tmp_path / "igrf13.txt")
    gen_igrf.generate(2015, 2025, path, src=os.path.join(os.path.dirname(ppigrf.__file__), "IGRF13.shc"))
    m13 = IGRF(degree=13, path=path)
    assert m13.load_error is None and m13.epochs == [2015.0, 2020.0, 2025.0]
    for y, max_nT, max_deg in ((2026, 300, 0.8), (2027, 360, 0.9), (2028, 420, 1.0), (2029, 480, 1.2)):
        d = dt.datetime(y, 7, 1)
        a, b = ours(m13, d), pp(d)
        e = onp.linalg.norm(a - b, axis=1)
        assert m13.extrapolated and m13.years_outside > 1.0
        assert e.max() < max_nT and angle_deg(a, b).max() < max_deg, (y, e.max(), angle_deg(a, b).max())


def test_before_2020_extrapolates_backwards_better_than_holding():
    """2015-2019 (a mission epoch before the table, issue 15): IGRF-14's 2020-2025 SV
    taken backwards vs the definitive IGRF-14 (DGRF 2015) in ppigrf.  Measured: max 18 nT
    at 0.5 y, 161 nT at 4.5 y, a third of holding the 2020 coefficients (55, 496 nT)."""
    m = IGRF(degree=13)
    hold = ours(IGRF(degree=13), dt.datetime(2020, 1, 1))
    for y, lim in ((2019, 40), (2017, 120), (2015, 220)):
        d = dt.datetime(y, 7, 1)
        a, b = ours(m, d), pp(d)
        e = onp.linalg.norm(a - b, axis=1).max()
        assert e < lim and e < onp.linalg.norm(hold - b, axis=1).max() / 2, (y, e)
        assert m.extrapolated and m.years_outside < -0.4


def test_far_outside_is_held_finite_and_flagged():
    m = IGRF(degree=10)
    o = np.zeros(3)
    r = np.array([6800.0, 0.0, 0.0])
    for when in (frames.year_start_ns(1900), frames.year_start_ns(2500), -(10 ** 30), 10 ** 30):
        m.field_ecef(r, when, o)          # (frames' ECI->ECEF rotation is not defined at 1e30 ns)
        assert all(math.isfinite(float(o[i])) for i in range(3)) and 15 < float(np.linalg.norm(o)) < 70
        assert m.extrapolated and abs(m.years_outside) > EXTRAP_MAX_YEARS
    far = [float(x) for x in m.field_ecef(r, frames.year_start_ns(2500), o)]
    held = [float(x) for x in m.field_ecef(r, frames.year_start_ns(2030) + int((EXTRAP_MAX_YEARS * 365.25 + 1) * 86400e9), o)]
    assert far == pytest.approx(held, abs=1e-3)


def test_the_2015_mission_of_issue_15_no_longer_raises_every_cycle():
    m = IGRF(degree=10)
    o = np.zeros(3)
    r = np.array([6800.0, 100.0, -50.0])
    t0 = t_ns(dt.datetime(2015, 1, 1))
    for k in range(5):
        m.field_eci(r, t0 + k * 3_600_000_000_000, o)
    assert m.extrapolated and -5.1 < m.years_outside < -4.9


# ------------------------------------------------------------------------------ bad files
def _check_model(m):
    assert 1 <= m.degree <= 13
    if m.load_error is None:
        assert m.degree == 13
    o = np.zeros(3)
    m.field_eci(np.array([6800.0, 10.0, 20.0]), frames.year_start_ns(2024), o)
    B = float(np.linalg.norm(o))
    assert math.isfinite(B) and B < 1e3


def test_bad_files_fall_back_to_the_dipole_with_a_reason(tmp_path):
    p = tmp_path / "igrf.txt"
    p.write_bytes(b"\xff\xfe\x00garbage")
    m = IGRF(degree=13, path=str(p))
    assert m.degree == 1 and "unusable" in m.load_error
    o = np.zeros(3)
    m.field_eci(np.array([6800.0, 0.0, 0.0]), frames.year_start_ns(2024), o)
    assert 20 < float(np.linalg.norm(o)) < 60          # a dipole field in LEO
    m = IGRF(degree=13, path=str(tmp_path / "missing.txt"))
    assert m.degree == 1 and "missing.txt" in m.load_error
    real = open(fuzzcorpus.IGRF_FILE).read()
    p.write_text(real.replace("IGRF 14 13 3", "IGRF 14 8 3"))
    m = IGRF(degree=13, path=str(p))
    assert m.degree == 8 and "degree 8 used" in m.load_error
    assert IGRF(degree=13).load_error is None


_SETTINGS = settings(max_examples=500, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
_REAL_LINES = open(fuzzcorpus.IGRF_FILE, "rb").read().split(b"\n")


@_SETTINGS
@given(body=st.binary(max_size=400))
def test_fuzz_random_bytes(tmp_path, body):
    p = tmp_path / "igrf.txt"
    p.write_bytes(body)
    _check_model(IGRF(degree=13, path=str(p)))


@_SETTINGS
@given(edits=st.lists(st.tuples(st.integers(0, len(_REAL_LINES) - 1), st.integers(0, 30),
                                st.sampled_from([b"x", b"nan", b"inf", b"1e400", b"-0", b"", b"99", b"\xff", b"2020.5",
                                                 b"-29403.41", b"14", b"0"])), min_size=1, max_size=4))
def test_fuzz_edited_real_file(tmp_path, edits):
    lines = list(_REAL_LINES)
    for j, k, tok in edits:
        parts = lines[j].split()
        if parts:
            parts[k % len(parts)] = tok
            lines[j] = b" ".join(parts)
    p = tmp_path / "igrf.txt"
    p.write_bytes(b"\n".join(lines))
    _check_model(IGRF(degree=13, path=str(p)))


def _corpus_results_cpython(paths):
    out = []
    for p in paths:
        m = IGRF(degree=13, path=p)
        _check_model(m)
        out.append("%s %d %s" % (os.path.basename(p), m.degree, "ok" if m.load_error is None else "fallback"))
    return out


MPY_PROBE = """
from adcs.igrf import IGRF
n = 0
for p in open(LIST).read().split("\\n"):
    if not p:
        continue
    try:
        m = IGRF(degree=13, path=p)
        print("R", p.rsplit("/", 1)[1], m.degree, "ok" if m.load_error is None else "fallback")
        n += 1
    except Exception as e:
        print("CRASH", p, type(e).__name__, e)
print("TOTAL", n)
"""


def test_seeded_corpus_cpython_and_micropython_agree(tmp_path):
    """300 coefficient files under CPython (twin) and the real MicroPython 1.29 (ulab is a
    test-only array stand-in, tests/firmware/mpy_ulab_arrays, so the parsing and checks are what runs): zero crashes, and both
    interpreters accept or reject the same files at the same degree."""
    corpus = fuzzcorpus.igrf_corpus()
    paths = fuzzcorpus.write(corpus, str(tmp_path / "corpus"))
    cp = _corpus_results_cpython(paths)
    assert sum(1 for x in cp if x.endswith(" ok")) >= 1 and sum(1 for x in cp if x.endswith("fallback")) > 100
    listing = tmp_path / "list.txt"
    listing.write_text("\n".join(os.path.abspath(p) for p in paths) + "\n")
    out = run_micropython("LIST = %r\n" % str(listing) + MPY_PROBE,
                          path=[FIRMWARE_LIB, os.path.join(os.path.dirname(__file__), "mpy_ulab_arrays")], heapsize="8m",
                          timeout=300)
    lines = out.splitlines()
    crashes = [x for x in lines if x.startswith("CRASH")]
    assert not crashes and lines[-1] == "TOTAL %d" % len(corpus), "\n".join(crashes)[:3000]
    assert [x[2:] for x in lines if x.startswith("R ")] == cp
