"""The shim exposes exactly ulab 6.5.3's API and reproduces its documented traps
(ulab-on-circuitpython.md §2, §4, §5, §9)."""

import struct

import numpy
import pytest

from ulab import numpy as np
from ulab import scipy as spy
from ulab.scipy import linalg as slinalg
import ulab


def test_version_and_import_idioms():
    import ulab.numpy
    import ulab.numpy.linalg
    import ulab.utils
    assert ulab.__version__ == "6.5.3-2D"
    assert ulab.numpy is np and spy.linalg is slinalg
    assert np.linalg.qr is ulab.numpy.linalg.qr


@pytest.mark.parametrize("expr,name", [
    ("np.hstack", "hstack"), ("np.vstack", "vstack"), ("np.float32", "float32"), ("np.float64", "float64"),
    ("np.int32", "int32"), ("np.matmul", "matmul"), ("np.arccos", "arccos"), ("np.arcsin", "arcsin"),
    ("np.arctan", "arctan"), ("np.outer", "outer"), ("np.zeros_like", "zeros_like"), ("np.isnan", "isnan"),
    ("np.random", "random"), ("np.linalg.solve", "solve"), ("np.linalg.svd", "svd"), ("np.linalg.eigh", "eigh"),
    ("np.linalg.pinv", "pinv"), ("slinalg.solve", "solve"), ("slinalg.cho_factor", "cho_factor"),
    ("spy.integrate", "integrate"), ("ulab.user", "user"),
])
def test_absent_module_names_raise_naming_them(expr, name):
    with pytest.raises(AttributeError, match=r"%s does not exist in ulab 6\.5\.3" % name):
        eval(expr)


@pytest.mark.parametrize("attr", ["sum", "mean", "max", "min", "astype", "fill", "dot", "ndim", "ravel"])
def test_absent_ndarray_methods_raise_naming_them(attr):
    a = np.zeros(3)
    with pytest.raises(AttributeError, match=r"ndarray\.%s does not exist in ulab" % attr):
        getattr(a, attr)


def test_matmul_and_mod_operators_are_absent():
    a = np.eye(2)
    with pytest.raises(TypeError, match=r"'@'.*does not exist in ulab"):
        a @ a
    with pytest.raises(TypeError, match=r"'%'.*does not exist"):
        a % 2


def test_exact_public_names():
    assert "acos" in dir(np) and "arccos" not in dir(np)
    assert sorted(n for n in vars(np.linalg) if not n.startswith("_")) == \
        ["cholesky", "det", "eig", "inv", "norm", "qr"]
    assert sorted(n for n in vars(slinalg) if not n.startswith("_")) == ["cho_solve", "solve_triangular"]


def test_dtypes_are_int_typecodes_and_default_float():
    assert (np.bool, np.uint8, np.int8, np.uint16, np.int16, np.float) == (63, 66, 98, 72, 104, 102)
    a = np.array([1, 2])
    assert a.dtype == np.float and a.itemsize == 4          # numpy would give int64
    assert numpy.asarray(a).dtype == numpy.float32
    assert np.zeros(3, dtype=np.int16).itemsize == 2
    with pytest.raises(TypeError, match="not a ulab dtype"):
        np.zeros(3, dtype=numpy.float64)


def test_at_most_two_dimensions():
    with pytest.raises(ValueError, match="at most 2 dimensions"):
        np.array([[[1.0]]])
    # ulab 6.5.3: the shape-taking constructors raise TypeError, array() and reshape ValueError
    # (tests/twin/test_ulab_device_diff.py checks both against the device interpreter)
    for make in (np.zeros, np.ones, np.empty, lambda s: np.full(s, 1.0)):
        with pytest.raises(TypeError, match="too many dimensions"):
            make((2, 2, 2))
    with pytest.raises(ValueError):
        np.zeros(3).reshape((1, 1, 3))


def test_list_and_float_indices_raise_saying_device_returns_none():
    b = np.array([1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="silently returns None"):
        b[[0, 2]]
    with pytest.raises(TypeError, match="silently returns None"):
        b[[0, 2]] = 5.0
    with pytest.raises(TypeError, match="silently returns None"):
        b[1.0]


def test_boolean_masks_only_1d():
    a = np.array([1.0, -2.0, 3.0])
    assert a[a > 0].tolist() == [1.0, 3.0]
    a[a < 0] = 0.0
    assert a.tolist() == [1.0, 0.0, 3.0]
    m = np.eye(2)
    with pytest.raises(NotImplementedError, match="1D Boolean arrays only"):
        m[m > 0]
    with pytest.raises(NotImplementedError, match="1D Boolean arrays only"):
        a[np.array([0, 1], dtype=np.uint8)]


def test_scalars_are_python_floats_truncated_to_30_bits():
    a = np.array([1.0 + 2.0 ** -23, 1.0 + 2.0 ** -21, 3.0])
    x = a[0]
    assert type(x) is float
    assert x == 1.0                        # float32 keeps 1+2^-23, the 30-bit scalar does not
    assert a[1] == 1.0 + 2.0 ** -21        # spacing 4.77e-7 just above 1.0 survives
    v = np.array([0.1])[0]
    f32 = struct.unpack("<f", struct.pack("<f", 0.1))[0]
    assert v <= f32 and f32 - v < 2 ** -21 * 0.1  # truncated toward zero, < one 30-bit ulp
    assert type(np.dot(a, a)) is float
    assert type(np.linalg.norm(a)) is float
    assert type(np.zeros(3, dtype=np.int16)[0]) is int


def test_integer_true_division_truncates_like_the_device():
    a = np.array([1, 2, 3], dtype=np.int16)
    assert (a / 2).tolist() == [0.0, 1.0, 1.0]
    assert (a / 2.0).tolist() == [0.5, 1.0, 1.5]
    assert (a / 2).dtype == np.float
    n = np.array([-3], dtype=np.int16)
    assert (n / 2).tolist() == [-1.0]      # C division truncates toward zero


def test_integer_overflow_and_upcasting():
    u = np.array([200], dtype=np.uint8)
    assert (u + 100).tolist() == [44]       # uint8 + small int stays uint8 and wraps
    assert (u + 100).dtype == np.uint8
    w = np.array([1], dtype=np.uint16) + np.array([1], dtype=np.int16)
    assert w.dtype == np.float              # ulab: uint16 op int16 -> float
    assert (np.array([1], dtype=np.uint8) + np.array([1], dtype=np.int8)).dtype == np.int16


def test_dot_rules():
    a = np.array([1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="arguments must be ndarrays"):
        np.dot(a, [1.0, 2.0, 3.0])
    assert np.dot(a, a) == 14.0
    M = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    assert np.dot(M, np.array([1.0, 1.0])).tolist() == [3.0, 7.0, 11.0]
    assert np.dot(np.array([1.0, 1.0, 1.0]), M).tolist() == [9.0, 12.0]
    ref = numpy.asarray(M) @ numpy.asarray(M).T
    assert numpy.allclose(numpy.asarray(np.dot(M, M.T)), ref)
    with pytest.raises(ValueError, match="dimensions do not match"):
        np.dot(M, M)


def test_concatenate_rules():
    a, b = np.zeros(2), np.ones(3)
    assert np.concatenate((a, b)).tolist() == [0.0, 0.0, 1.0, 1.0, 1.0]
    with pytest.raises(TypeError, match="must be a tuple"):
        np.concatenate([a, b])
    with pytest.raises(ValueError, match="not compatible"):
        np.concatenate((a, np.ones(3, dtype=np.int16)))
    with pytest.raises(ValueError, match="not compatible"):
        np.concatenate((a, np.ones((1, 3))))
    m = np.concatenate((np.eye(2), np.zeros((2, 1))), axis=1)
    assert m.shape == (2, 3)


def test_cross_1d_length3_only():
    assert np.cross(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])).tolist() == [0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="length 3"):
        np.cross(np.zeros(2), np.zeros(2))
    with pytest.raises(TypeError, match="ndarrays"):
        np.cross([1, 0, 0], [0, 1, 0])


def test_equality_operators_raise_use_np_equal():
    a, b = np.array([1.0, 2.0]), np.array([1.0, 3.0])
    with pytest.raises(TypeError, match="np.equal"):
        a == b
    with pytest.raises(TypeError, match="np.not_equal"):
        a != b
    assert np.equal(a, b).tolist() == [True, False]
    assert np.not_equal(a, b).tolist() == [False, True]
    with pytest.raises(TypeError, match="len\\(a\\) != 0"):
        bool(a > 0)


def test_views_share_memory_and_inplace_ops():
    a = np.zeros((3, 3))
    row = a[1]
    row[:] = 5.0
    col = a[:, 2]
    col += 1.0
    at = a.T
    at[0, 2] = 7.0
    assert a.tolist() == [[0.0, 0.0, 1.0], [5.0, 5.0, 6.0], [7.0, 0.0, 1.0]]   # at[0, 2] is a[2, 0]
    c = a.copy()
    c[0, 0] = 9.0
    assert a[0, 0] == 0.0
    a *= 2.0
    assert a[1, 0] == 10.0
    i = np.zeros(2, dtype=np.int16)
    with pytest.raises(TypeError, match="cannot cast output"):
        i += 0.5
    with pytest.raises(TypeError, match="cannot be cast"):
        i /= 2
    u = np.array([250], dtype=np.uint8)
    u += np.array([10], dtype=np.int8)      # C semantics: stored back into uint8, wraps
    assert u.tolist() == [4] and u.dtype == np.uint8
    with pytest.raises(ValueError, match="broadcast"):
        i += np.ones(3, dtype=np.int16)


def test_broadcasting_and_shape_api():
    m = np.ones((2, 3)) + np.array([1.0, 2.0, 3.0])
    assert m.tolist() == [[2.0, 3.0, 4.0], [2.0, 3.0, 4.0]]
    assert (m - np.array([[1.0], [2.0]])).tolist() == [[1.0, 2.0, 3.0], [0.0, 1.0, 2.0]]
    r = m.reshape((3, 2))
    assert r.shape == (3, 2) and len(r) == 3 and r.size == 6 and r.strides == (8, 4)
    m.shape = (6,)
    assert m.shape == (6,)
    assert m.transpose().shape == (6,)
    assert np.eye(2).flatten().tolist() == [1.0, 0.0, 0.0, 1.0]
    assert list(np.array([1.0, 2.0]).flat) == [1.0, 2.0]
    assert abs(np.array([-1.0, 2.0])).tolist() == [1.0, 2.0]
    assert (-np.array([1.0]))[0] == -1.0
    assert np.array([1.0, 2.0]).tobytes() == struct.pack("<2f", 1.0, 2.0)
    with pytest.raises(ValueError, match="non-dense"):
        v = np.eye(3)[:, 1]
        v.shape = (3, 1)


def test_functions_match_numpy_float32():
    x = np.linspace(-0.9, 0.9, 7)
    xr = numpy.linspace(-0.9, 0.9, 7).astype(numpy.float32)
    for f, g in [(np.acos, numpy.arccos), (np.asin, numpy.arcsin), (np.atan, numpy.arctan),
                 (np.sqrt, lambda v: numpy.sqrt(numpy.abs(v))), (np.exp, numpy.exp)]:
        arg = abs(x) if f is np.sqrt else x
        assert numpy.allclose(numpy.asarray(f(arg)), g(xr), rtol=2e-7, atol=1e-7), f
    assert np.sum(np.array([1.0, 2.0, 3.5])) == 6.5
    assert np.max(np.array([1.0, 5.0, 2.0])) == 5.0 and np.argmax(np.array([1.0, 5.0, 2.0])) == 1
    assert np.mean(np.array([1.0, 2.0])) == 1.5
    assert type(np.sin(0.5)) is float
    out = np.zeros(7)
    assert np.cos(x, out=out) is out
    assert np.arctan2(np.array([1.0]), np.array([1.0]))[0] == pytest.approx(numpy.pi / 4, rel=1e-6)


def test_reductions_follow_ulab_loops():
    x = numpy.random.default_rng(5).standard_normal(200)
    a = np.array(x)
    assert np.mean(a) == pytest.approx(x.mean(), abs=1e-6)
    assert np.std(a) == pytest.approx(x.std(), rel=1e-5)
    assert np.std(a, ddof=1) == pytest.approx(x.std(ddof=1), rel=1e-5)
    assert np.sum(a) == pytest.approx(x.sum(), abs=1e-4)
    # integer sums along an axis accumulate in the array's own dtype and wrap (RUN_SUM)
    u = np.array([[200], [100]], dtype=np.uint8)
    assert np.sum(u, axis=0).tolist() == [44] and np.sum(u, axis=0).dtype == np.uint8
    assert np.sum(np.array([200, 100], dtype=np.uint8)) == 300   # the total goes through a float mean
    m = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert np.sum(m, axis=0).tolist() == [4.0, 6.0] and np.mean(m, axis=1).tolist() == [1.5, 3.5]
