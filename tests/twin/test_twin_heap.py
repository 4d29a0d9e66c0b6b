"""Device-heap accountant (ulab-on-circuitpython.md §6.1): header 48 B + data rounded to 16 B."""

import gc

import pytest

from boards.twin import heap
from ulab import numpy as np


def test_three_vector_costs_64_bytes():
    with heap.measure() as m:
        v = np.zeros(3)
        assert m.live_bytes == 64            # 48 B header + 12 B data -> 16 B
        assert m.array_peak_bytes == 64
    assert m.peak_bytes == 64 + 16           # plus the transient strides vector
    assert m.live_bytes == 64
    del v


def test_matrix_and_view_costs():
    with heap.measure() as m:
        a = np.zeros((6, 6))
    assert m.live_bytes == 48 + 144
    with heap.measure() as m:
        t = a.T
        row = a[2]
        sl = a[1:3, :]
    assert m.live_bytes == 3 * 48            # views: a header each, no data
    with heap.measure() as m:
        c = t.copy()
    assert m.live_bytes == 48 + 144
    del t, row, sl, c


def test_live_falls_when_arrays_die_and_peak_remembers():
    with heap.measure() as m:
        a = np.zeros(100)                    # 48 + 400
        b = np.zeros(100)
        assert m.live_bytes == 2 * 448
        del a
        assert m.live_bytes == 448
        del b
    assert m.live_bytes == 0
    assert m.array_peak_bytes == 2 * 448


def test_scalar_operand_is_a_transient_one_element_array():
    a = np.zeros(3)
    with heap.measure() as m:
        b = a * 0.5
    assert m.live_bytes == 64                # the result
    assert m.transient_bytes >= 64           # the wrapped 0.5 (48 + 16)
    assert m.peak_bytes >= 64 + 64
    with heap.measure() as m2:
        a *= 0.5                             # in place: no new array, just the wrapped scalar
    assert m2.live_bytes == 0 and m2.array_peak_bytes == 0 and m2.transient_bytes == 64
    del b


def test_qr_charges_the_full_m_by_m_q():
    A = np.ones((66, 33))
    with heap.measure() as m:
        q, r = np.linalg.qr(A)
    assert m.largest_bytes >= 17424          # the 66x66 float32 Q
    assert m.largest_bytes == 48 + 17424
    # Q 66x66 + R 66x33 + reduced q 66x33 + reduced r 33x33, ~39 KB transient
    assert m.array_peak_bytes >= 17424 + 8712 + 8712 + 4356
    br = heap.block_round
    assert m.live_bytes == (48 + br(8712)) + (48 + br(4356))   # only the reduced pair survives
    with heap.measure() as mc:
        Q, R = np.linalg.qr(A, mode="complete")
    assert mc.live_bytes == (48 + 17424) + (48 + br(8712))
    del q, r, Q, R


def test_nested_measures_and_preexisting_arrays_not_counted():
    old = np.zeros(1000)
    with heap.measure() as outer:
        x = np.zeros(10)
        with heap.measure() as inner:
            y = np.zeros(10)
            del old                          # freed inside, but created before: not counted
        del x
    assert inner.live_bytes == 48 + 48 and outer.live_bytes == 96
    assert outer.array_peak_bytes == 192
    del y


def test_heap_limit_raises_memory_error():
    old = heap.set_limit(heap.live_bytes() + 1000)
    try:
        np.zeros(100)                        # 448 B fits
        with pytest.raises(MemoryError, match="memory allocation failed"):
            np.zeros(300)                    # 1248 B does not
    finally:
        heap.set_limit(old)


def test_gc_mem_free_reports_from_the_accountant():
    assert gc.mem_free() == heap.HEAP_BYTES - heap.RESIDENT_BYTES - heap.live_bytes()
    before = gc.mem_free()
    a = np.zeros(250)                        # 48 + 1008 (1000 rounded up to 16)
    assert before - gc.mem_free() == 48 + 1008
    assert gc.mem_alloc() == heap.live_bytes()
    del a
    assert gc.mem_free() == before


def test_copy_deepcopy_pickle_charge_a_new_array():
    import copy
    import pickle
    a = np.array([1.0, 2.0, 3.0])
    with heap.measure() as m:
        b = copy.deepcopy(a)
        c = copy.copy(a)
        d = pickle.loads(pickle.dumps(a))
        assert m.live_bytes == 3 * 64
        del b, c, d
    assert m.live_bytes == 0                  # each copy freed exactly once
    assert d_equal(pickle.loads(pickle.dumps(a)), a)


def d_equal(x, y):
    return x.tolist() == y.tolist() and x.dtype == y.dtype


def test_combined_charges_equal_the_single_calls():
    """The shim's one-call forms (charge_dense = charge + the 16-B strides transient; transients =
    n transients) leave the accountant exactly as the calls they replace, with and without a limit."""
    from boards.twin import heap as H

    def state():
        return (H._live, H._peak, H._seq, H._largest, H._transient)

    for limit in (None, 10 ** 9):
        old = H.set_limit(limit)
        try:
            with H.measure() as m1:
                s0 = state()
                t1 = H.charge(112)
                H.transient(16)
                H.transient(48)
                H.transient(48)
                H.transient(48)
                a = (state(), m1._live, m1._peak, m1._apeak, m1._transient, m1._largest)
                H.free(t1, 112)
            with H.measure() as m2:
                s1 = state()
                t2 = H.charge_dense(112)
                H.transients(48, 3)
                H.transients(48, 0)
                b = (state(), m2._live, m2._peak, m2._apeak, m2._transient, m2._largest)
                H.free(t2, 112)
            # the same increments from the same starting point
            da = tuple(x - y for x, y in zip(a[0], s0))
            db = tuple(x - y for x, y in zip(b[0], s1))
            assert da[0] == db[0] and da[2] == db[2] and da[4] == db[4]
            assert a[1:] == b[1:]
        finally:
            H.set_limit(old)
