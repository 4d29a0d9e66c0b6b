"""The SIL run's speed paths (issue 16 item 2) change no number.

boards.twin.mission.FlightCollector (what the flight's gc.collect() walks on the twin): the same
mission, reset included, with the collector and with the old rule (freeze once before the first
boot) gives the same summary, arrays and flight log; and it still finds cyclic garbage, new at
the next flight collection, old at the next deep one.  The summary's grouped Sun-vector solve
equals the row-by-row one; the simulator's truth_state() and integer sample index equal truth()
and the numpy index.  The shim's float32-buffer s30 equals the struct form bit for bit."""
import gc
import json

import numpy as np


def _fly(tmp_path, name, collector):
    from boards.twin.faults import Fault, FaultBoard
    from boards.twin.mission import run_mission
    from ground.cmd_faults import _seed_store

    r = run_mission("pycubed_1u", seed=2, duration_s=240,
                    config={"status_every": 0, "start_mode": "DIODE_CAL"},
                    board_wrapper=lambda board, cfg: FaultBoard(board, Fault("reset", t_s=120, seed=1)),
                    drive_init=_seed_store("diodecal"), out_dir=str(tmp_path / name), collector=collector)
    s = dict(r["summary"])
    s.pop("wall_s")
    return s, r["arrays"], [str(x) for x in r["log"]]


def test_collector_changes_no_number_through_a_reset(tmp_path):
    from boards.twin.mission import FlightCollector

    new = FlightCollector(deep_every=100)          # deep collections in both boots
    s1, a1, l1 = _fly(tmp_path, "new", new)
    s0, a0, l0 = _fly(tmp_path, "old", FlightCollector(refreeze=False))
    assert s1["resets"] == 1 and s1["ended"] == "duration"
    assert new.deep_collections >= 3
    assert json.dumps(s1, sort_keys=True, default=str) == json.dumps(s0, sort_keys=True, default=str)
    assert sorted(a1) == sorted(a0)
    for k in a0:
        assert np.array_equal(a1[k], a0[k], equal_nan=True), k
    assert l1 == l0
    assert not gc.isenabled() or gc.get_freeze_count() == 0       # the run left nothing frozen


class _Node:
    def __init__(self):
        self.me = self          # a reference cycle: only the cyclic collector frees it


def test_collector_finds_cyclic_garbage():
    from boards.twin.mission import FlightCollector
    import weakref

    c = FlightCollector(deep_every=10)
    c.start()
    try:
        old = _Node()
        c.deep()                               # `old` now frozen (as at a cycle's end)
        w_old = weakref.ref(old)
        del old
        young = _Node()
        w_young = weakref.ref(young)
        del young
        gc.collect()                           # the flight's collection: walks only the young
        assert w_young() is None
        assert w_old() is not None             # older than the freeze: waits for the deep one
        for _ in range(10):
            c.cycle()
        assert w_old() is None and c.deep_collections == 2
    finally:
        c.stop()
    assert gc.get_freeze_count() == 0


def test_grouped_ls_sun_vectors_equal_row_by_row():
    from boards.twin.mission import NOMINAL_ALPHA, NOMINAL_EPS, diode_normals, ls_sun_vectors, ls_sun_vectors_rowwise

    rng = np.random.default_rng(5)
    N = diode_normals(NOMINAL_ALPHA + rng.normal(0, 0.05, 6), NOMINAL_EPS + rng.normal(0, 0.05, 6))
    I = rng.uniform(-0.1, 1.3, (4000, 6))
    I[::7, 2] = np.nan                       # a dead reading
    I[::11, :4] = 0.0                        # too few lit
    I[5] = [1e308, 1e308, 1e308, 0, 0, 0]    # overflowing solve
    C = rng.uniform(0.8, 1.2, 6)
    a, b = ls_sun_vectors(I, C, N), ls_sun_vectors_rowwise(I, C, N)
    assert np.isnan(a).any() and not np.isnan(a).all()
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
    assert np.array_equal(np.isnan(a), np.isnan(b))


def test_simulator_fast_paths_match_the_general_ones():
    from sim import Simulator, load_scenario

    sim = Simulator(load_scenario("pycubed_1u"), seed=3)
    for _ in range(40):
        sim.step(0.3, [0.01, -0.02, 0.005])
        for kind in ("gyro", "mag", "sun", "pos"):
            assert sim._sample_index_now(kind) == int(sim._sample_index(kind, [sim._k])[0])
        sim.read_sensors()
        a, b = sim.truth_state(), sim.truth()
        for k in ("t_ns", "q", "omega_rad_s", "gyro_bias_rad_s", "B_body_uT", "sun_body", "lit_fraction",
                  "albedo", "dipole_Am2"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), k


def test_s30_buffer_form_equals_the_struct_form():
    """ulab._core.s30 (one float32 buffer seen as its uint32 bits) returns what the struct form
    returns for every kind of input: float32 and float64 values over the whole exponent range,
    subnormals, +-0, +-inf, nan, values beyond float32's range (+-inf on the device), ints and
    numpy scalars; sign bits and the 2 dropped low bits included."""
    import math

    from ulab import _core as C

    rng = np.random.default_rng(4)
    x = rng.standard_normal(40000) * np.exp(rng.uniform(-110.0, 110.0, 40000))
    vals = list(x) + [float(v) for v in x[:5000].astype(np.float32)]
    vals += [math.inf, -math.inf, math.nan, 0.0, -0.0, 1e-40, -1e-39, 1e-46, -1e-46, 5e-324, 3.4028235e38,
             3.40282356e38, 3.4028236e38, 1e39, -1e39, 1e300, -1e300, 3, -7, 2 ** 40, True,
             np.float32(1.1), np.float64(-2.2), np.float32(np.inf)]

    def bits(v):
        return np.float64(v).tobytes() if not math.isnan(v) else b"nan"

    assert all(bits(C.s30(v)) == bits(C._s30_struct(v)) for v in vals)
    # the rounding really happens: 2 low bits dropped from the float32 pattern, magnitude down
    v = float(np.float32(1.0) + np.float32(2.0 ** -23) * 3)
    assert C.s30(v) == 1.0 and C.s30(-v) == -1.0


def test_tuple_slice_assignment_fast_path_equals_the_general_path():
    """v[s] = (x, y, z) of floats takes the shim's fast path: the same float32 values as the
    general path (float64 array, then the cast), and the general path still gets ints, nan,
    values beyond float32 and bad shapes (its errors unchanged)."""
    import pytest
    from ulab import _core as C
    from ulab import numpy as unp

    rng = np.random.default_rng(8)
    vals = tuple(float(x) for x in rng.standard_normal(3) * 1e3) + (1e-40, 3.3e38)
    a = unp.zeros(5)
    a[0:5] = vals
    ref = np.asarray(vals, dtype=np.float64).astype(np.float32)
    assert a._a.tobytes() == ref.tobytes()
    m = unp.zeros((2, 3))
    m[1, 0:3] = [0.1, 0.2, 0.3]
    assert m._a[1].tobytes() == np.asarray([0.1, 0.2, 0.3]).astype(np.float32).tobytes()
    b = unp.zeros(3)
    b[0:3] = (1, 2.5, float("nan"))                 # int and nan: the general path
    assert b._a[0] == 1.0 and b._a[1] == 2.5 and np.isnan(b._a[2])
    b[0:3] = (1e39, -1e39, 0.0)                     # beyond float32: inf, as the general path
    assert np.isinf(b._a[0]) and np.isinf(b._a[1])
    with pytest.raises(ValueError):
        b[0:3] = (1.0, 2.0)
    assert C.ndarray is type(b)
