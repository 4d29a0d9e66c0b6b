"""Implementations of the ulab 6.5.3 ``numpy`` functions for the strict shim.

Only the names re-exported by ``ulab/numpy/__init__.py`` are public.
"""

import builtins as _b

import numpy as _np

from ._core import (_release, ndarray, BOOL, UINT8, INT16, UINT16, FLOAT, _NP_OF, _CODE_OF, _NAME_OF,
                    check_dtype, s30, _scalar_out, _operand, _apply, _PRINT, MAX_DIMS)
from boards.twin import heap as _heap
from . import _kernels

_W = ndarray._wrap


# --- helpers -------------------------------------------------------------------
def _nested(obj):
    """A list/tuple/range/iterable (≤ 2 levels) as a float64 numpy array; validates.
    (Desktop convenience: a numpy array is accepted too, so tests can hand reference data in.)"""
    if isinstance(obj, _np.ndarray):
        if obj.ndim > MAX_DIMS or obj.ndim == 0:
            raise ValueError("ulab on the PyCubed supports 1 or 2 dimensions (ULAB_MAX_DIMS=2), got shape %r"
                             % (obj.shape,))
        if obj.dtype.kind not in "biuf":
            raise TypeError("cannot make a ulab array from a numpy %s array" % obj.dtype)
        return obj.astype(_np.float64)
    if isinstance(obj, (str, bytes, dict, set)):
        raise TypeError("cannot make an ndarray from %s" % type(obj).__name__)
    try:
        items = list(obj)
    except TypeError:
        raise TypeError("wrong input type: %s is not iterable" % type(obj).__name__) from None
    if items and _b.all(not isinstance(i, (int, float, bool)) for i in items) and \
            _b.all(hasattr(i, "__iter__") for i in items):
        for r in items:
            if isinstance(r, ndarray) and len(r.shape) != 1:
                raise ValueError("ulab on the PyCubed supports at most 2 dimensions (ULAB_MAX_DIMS=2)")
        rows = [list(r._a) if isinstance(r, ndarray) else list(r) for r in items]
        n = len(rows[0])
        for r in rows:
            if len(r) != n:
                raise ValueError("iterables are not of the same length")
            for v in r:
                if hasattr(v, "__iter__") or isinstance(v, ndarray):
                    raise ValueError("ulab on the PyCubed supports at most 2 dimensions (ULAB_MAX_DIMS=2)")
                _check_num(v)
        return _np.array(rows, dtype=_np.float64).reshape(len(rows), n)
    for v in items:
        if isinstance(v, ndarray):
            raise ValueError("cannot mix ndarrays and scalars in one array() argument")
        if hasattr(v, "__iter__"):
            raise ValueError("iterables are not of the same length / nesting")
        _check_num(v)
    return _np.array(items, dtype=_np.float64)


def _check_num(v):
    if not isinstance(v, (int, float, bool, _np.integer, _np.floating)):
        raise TypeError("array elements must be numbers, got %s" % type(v).__name__)


def _cast(a64, code):
    dt = _NP_OF[code]
    with _np.errstate(all="ignore"):
        if code == BOOL:
            return a64 != 0
        if code == FLOAT:
            return a64.astype(_np.float32)
        return a64.astype(_np.int64).astype(dt)


def _arr(x, name):
    """Require an ndarray argument (ulab functions mostly take ndarrays)."""
    if isinstance(x, ndarray):
        return x
    raise TypeError("%s: argument must be an ndarray, got %s" % (name, type(x).__name__))


def _float_in(x, name):
    """Input of a universal function: ndarray, scalar or iterable -> (float64 data, was_scalar)."""
    if isinstance(x, ndarray):
        return x._a.astype(_np.float64), False
    if isinstance(x, bool):
        x = int(x)
    if isinstance(x, (int, float)):
        return _np.array([x], dtype=_np.float64), True
    if isinstance(x, (_np.floating, _np.integer)):
        raise TypeError("%s: numpy scalar %r given; the device has no numpy" % (name, x))
    return _nested(x), False


def _out(res, out, name):
    if out is None:
        return _W(_np.ascontiguousarray(res.astype(_np.float32)), FLOAT)
    if not isinstance(out, ndarray) or out._code != FLOAT:
        raise TypeError("%s: out must be a float ndarray" % name)
    if out.shape != res.shape:
        raise ValueError("%s: out has shape %r, result has shape %r" % (name, out.shape, res.shape))
    out._a[...] = res
    return out


def _ufunc(npf, name):
    def f(x, out=None):
        d, scalar = _float_in(x, name)
        with _np.errstate(all="ignore"):
            r = npf(d.astype(_np.float32))
        if scalar and out is None:
            return s30(r[0])
        return _out(r, out, name)
    f.__name__ = name
    f.__doc__ = "ulab numpy.%s (float result; accepts ndarray, scalar or iterable; out=)" % name
    return f


acos = _ufunc(_np.arccos, "acos")
acosh = _ufunc(_np.arccosh, "acosh")
asin = _ufunc(_np.arcsin, "asin")
asinh = _ufunc(_np.arcsinh, "asinh")
atan = _ufunc(_np.arctan, "atan")
atanh = _ufunc(_np.arctanh, "atanh")
ceil = _ufunc(_np.ceil, "ceil")
cos = _ufunc(_np.cos, "cos")
cosh = _ufunc(_np.cosh, "cosh")
degrees = _ufunc(_np.degrees, "degrees")
exp = _ufunc(_np.exp, "exp")
expm1 = _ufunc(_np.expm1, "expm1")
floor = _ufunc(_np.floor, "floor")
log = _ufunc(_np.log, "log")
log10 = _ufunc(_np.log10, "log10")
log2 = _ufunc(_np.log2, "log2")
radians = _ufunc(_np.radians, "radians")
sin = _ufunc(_np.sin, "sin")
sinc = _ufunc(lambda v: _np.sinc(v).astype(_np.float32), "sinc")
sinh = _ufunc(_np.sinh, "sinh")
sqrt = _ufunc(_np.sqrt, "sqrt")
tan = _ufunc(_np.tan, "tan")
tanh = _ufunc(_np.tanh, "tanh")


# --- creation --------------------------------------------------------------------
def array(obj, dtype=FLOAT):
    """ulab array(iterable or ndarray, dtype=float)."""
    check_dtype(dtype)
    if isinstance(obj, ndarray):
        src = obj._a
        if obj._code == FLOAT and dtype != FLOAT:
            return _W(_np.ascontiguousarray(_cast(src.astype(_np.float64), dtype)), dtype)
        return _W(_np.array(src, dtype=_NP_OF[dtype], copy=True, order="C"), dtype)
    if isinstance(obj, (int, float, bool)):
        raise TypeError("wrong input type: array() needs an iterable or an ndarray, got %s" % type(obj).__name__)
    return _W(_np.ascontiguousarray(_cast(_nested(obj), dtype)), dtype)


def asarray(obj, dtype=None):
    if isinstance(obj, ndarray) and (dtype is None or dtype == obj._code):
        return obj
    return array(obj, dtype=FLOAT if dtype is None else dtype)


def _shape_arg(shape):
    if isinstance(shape, bool):
        raise TypeError("shape must be an int or a tuple of ints")
    if isinstance(shape, int):
        shape = (shape,)
    if not isinstance(shape, tuple):
        raise TypeError("shape must be an int or a tuple of ints, got %s" % type(shape).__name__)
    if len(shape) > MAX_DIMS:      # ulab 6.5.3: TypeError from zeros/ones/empty/full (array() and reshape: ValueError)
        raise TypeError("too many dimensions: ulab on the PyCubed supports 1 or 2 (ULAB_MAX_DIMS=2), got shape %r"
                        % (shape,))
    if len(shape) == 0:
        raise ValueError("ulab on the PyCubed supports 1 or 2 dimensions (ULAB_MAX_DIMS=2), got shape %r" % (shape,))
    for s in shape:
        if not isinstance(s, int) or isinstance(s, bool) or s < 0:
            raise ValueError("bad shape %r" % (shape,))
    return shape


def zeros(shape, dtype=FLOAT):
    check_dtype(dtype)
    return _W(_np.zeros(_shape_arg(shape), dtype=_NP_OF[dtype]), dtype)


def empty(shape, dtype=FLOAT):
    return zeros(shape, dtype)


def ones(shape, dtype=FLOAT):
    check_dtype(dtype)
    return _W(_np.ones(_shape_arg(shape), dtype=_NP_OF[dtype]), dtype)


def full(shape, fill_value, dtype=FLOAT):
    check_dtype(dtype)
    if not isinstance(fill_value, (int, float, bool)):
        raise TypeError("fill_value must be a number")
    return _W(_cast(_np.full(_shape_arg(shape), fill_value, dtype=_np.float64), dtype), dtype)


def eye(N, *, M=None, k=0, dtype=FLOAT):      # ulab 6.5.3: M and k are keyword-only
    check_dtype(dtype)
    for v in (N, M if M is not None else 0, k):
        if not isinstance(v, int) or isinstance(v, bool):
            raise TypeError("eye: N, M and k must be ints")
    return _W(_np.eye(N, M, k, dtype=_NP_OF[dtype]), dtype)


def arange(*args, dtype=None):
    if not 1 <= len(args) <= 3:
        raise TypeError("arange takes 1 to 3 positional arguments")
    for a in args:
        if not isinstance(a, (int, float)) or isinstance(a, bool):
            raise TypeError("arange arguments must be numbers")
    if dtype is None:
        dtype = FLOAT if _b.any(isinstance(a, float) for a in args) else INT16
    check_dtype(dtype)
    r = _np.arange(*args, dtype=_np.float64)
    if r.size == 0:
        raise ValueError("arange: empty range (zero-length arrays are best avoided on ulab)")
    return _W(_cast(r, dtype), dtype)


def linspace(start, stop, num=50, endpoint=True, retstep=False, dtype=FLOAT):
    check_dtype(dtype)
    if not isinstance(num, int) or num < 2:
        raise ValueError("number of points must be at least 2")
    r, step = _np.linspace(start, stop, num, endpoint=endpoint, retstep=True, dtype=_np.float64)
    out = _W(_cast(r, dtype), dtype)
    return (out, s30(step)) if retstep else out


def logspace(start, stop, num=50, endpoint=True, base=10.0, dtype=FLOAT):
    check_dtype(dtype)
    if not isinstance(num, int) or num < 2:
        raise ValueError("number of points must be at least 2")
    r = _np.logspace(start, stop, num, endpoint=endpoint, base=base, dtype=_np.float64)
    return _W(_cast(r, dtype), dtype)


def frombuffer(buffer, dtype=FLOAT, *, count=-1, offset=0):
    """Shares memory with ``buffer`` like ulab (charged as a view header).  As ulab 6.5.3
    (numpy/create.c): ``count`` and ``offset`` are keyword-only, and the bytes after ``offset``
    must be a whole number of elements even when ``count`` asks for fewer."""
    check_dtype(dtype)
    if not isinstance(buffer, (bytes, bytearray, memoryview)):
        raise TypeError("frombuffer needs a bytes-like object")
    n = len(buffer) if not isinstance(buffer, memoryview) else buffer.nbytes
    sz = _np.dtype(_NP_OF[dtype]).itemsize
    if not (0 <= offset <= n):
        raise ValueError("offset must be non-negative and no greater than buffer length")
    if (n - offset) % sz:
        raise ValueError("buffer size must be a multiple of element size (ulab checks the whole "
                         "buffer after offset, whatever count is: use an exact-size memoryview)")
    if count >= 0 and count > (n - offset) // sz:
        raise ValueError("buffer is smaller than requested size")
    a = _np.frombuffer(buffer, dtype=_NP_OF[dtype], count=count, offset=offset)
    return _W(a, dtype, view=True)


# --- dot / cross / concatenate -------------------------------------------------
def _seqdot(x, y):
    """float32 matrix product accumulated in order (as ulab's C loop); compiled
    (_kernels.seqdot), _seqdot_ref is the reference it equals bit for bit."""
    m, k = x.shape
    n = y.shape[1]
    if m * k * n <= 2_000_000 and k > 0:
        return _kernels.seqdot(x.astype(_np.float32, copy=False), y.astype(_np.float32, copy=False))
    return _seqdot_ref(x, y)


def _seqdot_ref(x, y):
    """The numpy reference of _seqdot: products in float32, summed in order by a float32 cumsum."""
    x = x.astype(_np.float32)
    y = y.astype(_np.float32)
    m, k = x.shape
    n = y.shape[1]
    if m * k * n <= 2_000_000:
        prod = x[:, :, None] * y[None, :, :]
        return _np.cumsum(prod, axis=1, dtype=_np.float32)[:, -1, :]
    return (x @ y).astype(_np.float32)


def dot(a, b):
    """ulab dot: ndarrays only; 1-D·1-D returns a Python float."""
    if not isinstance(a, ndarray) or not isinstance(b, ndarray):
        raise TypeError("arguments must be ndarrays (ulab's dot rejects %s)" %
                        (type(a).__name__ if not isinstance(a, ndarray) else type(b).__name__))
    x, y = a._a, b._a
    if x.ndim == 1 and y.ndim == 1:
        if x.shape[0] != y.shape[0]:
            raise ValueError("dimensions do not match")
        _heap.transient(_heap.array_cost(4, 1))   # ulab builds a 1-element result, then returns its float
        return s30(_seqdot(x[None, :], y[:, None])[0, 0])
    if x.ndim == 2 and y.ndim == 2:
        if x.shape[1] != y.shape[0]:
            raise ValueError("dimensions do not match")
        return _W(_np.ascontiguousarray(_seqdot(x, y)), FLOAT)    # dense, as ulab's (reshape is a view)
    if x.ndim == 2:
        if x.shape[1] != y.shape[0]:
            raise ValueError("dimensions do not match")
        return _W(_np.ascontiguousarray(_seqdot(x, y[:, None])[:, 0]), FLOAT)
    if x.shape[0] != y.shape[0]:
        raise ValueError("dimensions do not match")
    return _W(_np.ascontiguousarray(_seqdot(x[None, :], y)[0]), FLOAT)


def cross(a, b):
    if not isinstance(a, ndarray) or not isinstance(b, ndarray):
        raise TypeError("arguments must be ndarrays")
    if a._a.ndim != 1 or b._a.ndim != 1 or a.size != 3 or b.size != 3:
        raise ValueError("cross is defined for 1D arrays of length 3 only")
    x = a._a.astype(_np.float32)
    y = b._a.astype(_np.float32)
    r = _np.array([x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]],
                  dtype=_np.float32)
    code = FLOAT if FLOAT in (a._code, b._code) or a._code != b._code else a._code
    return _W(r if code == FLOAT else r.astype(_NP_OF[code]), code)


def concatenate(arrays, axis=0):
    if not isinstance(arrays, tuple):
        raise TypeError("first argument must be a tuple of ndarrays (got %s)" % type(arrays).__name__)
    if not arrays:
        raise ValueError("need at least one array to concatenate")
    for x in arrays:
        if not isinstance(x, ndarray):
            raise TypeError("first argument must be a tuple of ndarrays (found %s)" % type(x).__name__)
    c0, d0 = arrays[0]._code, arrays[0]._a.ndim
    for x in arrays:
        if x._code != c0 or x._a.ndim != d0:
            raise ValueError("input arrays are not compatible (ulab needs the same dtype and ndim: %s)"
                             % ", ".join("%s %dD" % (_NAME_OF[y._code], y._a.ndim) for y in arrays))
    if not isinstance(axis, int) or not -d0 <= axis < d0:
        raise ValueError("wrong axis index")
    try:
        r = _np.concatenate([x._a for x in arrays], axis=axis)
    except ValueError:
        raise ValueError("input arrays are not compatible (shapes %s along axis %d)"
                         % ([x.shape for x in arrays], axis)) from None
    return _W(r, c0)


# --- reductions --------------------------------------------------------------------
def _axis(a, axis):
    if axis is None:
        return None
    if not isinstance(axis, int) or not -a._a.ndim <= axis < a._a.ndim:
        raise ValueError("wrong axis index")
    return axis


def _red_in(a, name):
    if isinstance(a, ndarray):
        return a
    if isinstance(a, (list, tuple, range)):
        return array(a)
    raise TypeError("%s: input must be an ndarray or an iterable" % name)


def _reduced_first(a, ax):
    """float32 data with the reduced axis first (axis None: the row-major flattening) -> (x, n)."""
    x = a._a.astype(_np.float32)
    if ax is None:
        x = x.reshape(-1, 1)
        ax = 0
    x = _np.moveaxis(x, ax, 0)
    return x, x.shape[0]


def _welford(a, ax, std=False, ddof=0):
    """ulab's RUN_MEAN_STD: running mean (and Welford S) in float32, element by element.
    Returns (M, S, n) with the reduced axis removed (axis None: over the row-major flattening).
    Compiled (_kernels.welford_rows); _welford_loop is the reference it must equal bit for bit."""
    x, n = _reduced_first(a, ax)
    rest = x.shape[1:]
    M, S = _kernels.welford_rows(_np.ascontiguousarray(x.reshape(n, -1)), bool(std))
    return M.reshape(rest), S.reshape(rest), n


def _welford_loop(a, ax, std=False, ddof=0):
    """The numpy-scalar reference of _welford (same order, same float32 rounding)."""
    x, n = _reduced_first(a, ax)
    M = _np.zeros(x.shape[1:], dtype=_np.float32)
    S = _np.zeros(x.shape[1:], dtype=_np.float32)
    with _np.errstate(all="ignore"):
        for i in range(n):
            v = x[i]
            m = M + (v - M) / _np.float32(i + 1)
            if std:
                S = S + (v - M) * (v - m)
            M = m
    return M, S, n


def sum(a, axis=None):
    """ulab sum: floats via the running mean times n; integer sums along an axis wrap in the dtype;
    the total of an integer array is round(mean * n) (float32)."""
    a = _red_in(a, "sum")
    ax = _axis(a, axis)
    if ax is None:
        M, _, n = _welford(a, None)
        if a._code == FLOAT:
            return s30(M[0] * _np.float32(n))
        return int(_np.round(M[0] * _np.float32(n)))
    if a._code == FLOAT:
        M, _, n = _welford(a, ax)
        return _W(_np.ascontiguousarray(M * _np.float32(n)), FLOAT)
    code = a._code if a._code != BOOL else UINT8
    with _np.errstate(all="ignore"):
        r = _np.sum(a._a.astype(_NP_OF[code]), axis=ax, dtype=_NP_OF[code])
    return _W(_np.ascontiguousarray(r), code)


def mean(a, axis=None):
    a = _red_in(a, "mean")
    ax = _axis(a, axis)
    M, _, n = _welford(a, ax)
    return s30(M[0]) if ax is None else _W(_np.ascontiguousarray(M), FLOAT)


def std(a, axis=None, ddof=0):
    a = _red_in(a, "std")
    ax = _axis(a, axis)
    if not isinstance(ddof, int) or ddof < 0:
        raise ValueError("ddof must be a non-negative int")
    M, S, n = _welford(a, ax, std=True)
    if ax is None and ddof >= n:
        raise ValueError("ddof must be smaller than the length of the data set")
    if ax is not None and n <= ddof:
        return _W(_np.zeros(M.shape, dtype=_np.float32), FLOAT)
    with _np.errstate(all="ignore"):
        r = _np.sqrt(S / _np.float32(n - ddof))
    return s30(r[0]) if ax is None else _W(_np.ascontiguousarray(r.astype(_np.float32)), FLOAT)


def median(a, axis=None):
    a = _red_in(a, "median")
    ax = _axis(a, axis)
    r = _np.median(a._a.astype(_np.float32), axis=ax)
    return s30(r) if ax is None else _W(_np.ascontiguousarray(r.astype(_np.float32)), FLOAT)


def _mm(npf, name):
    def f(a, axis=None):
        a = _red_in(a, name)
        ax = _axis(a, axis)
        r = npf(a._a, axis=ax)
        if ax is None:
            return _scalar_out(r, a._code)
        return _W(_np.ascontiguousarray(r), a._code)
    f.__name__ = name
    return f


max = _mm(_np.max, "max")
min = _mm(_np.min, "min")


def _argmm(npf, name):
    def f(a, axis=None):
        a = _arr(a, name)
        ax = _axis(a, axis)
        r = npf(a._a, axis=ax)
        if ax is None:
            return int(r)
        return _W(_np.ascontiguousarray(r.astype(_np.uint16)), UINT16)
    f.__name__ = name
    return f


argmax = _argmm(_np.argmax, "argmax")
argmin = _argmm(_np.argmin, "argmin")


def argsort(a, axis=None):
    a = _arr(a, "argsort")
    if axis is None:      # ulab 6.5.3's default: np.argsort(v) raises, np.argsort(v, axis=0) works
        raise NotImplementedError("argsort is not implemented for flattened arrays: pass axis=")
    ax = _axis(a, axis)
    return _W(_np.argsort(a._a, axis=ax, kind="stable").astype(_np.uint16), UINT16)


def sort(a, axis=-1):
    a = _arr(a, "sort")
    if axis is None:
        return _W(_np.sort(a._a, axis=None), a._code)
    return _W(_np.sort(a._a, axis=_axis(a, axis)), a._code)


def all(a, axis=None):
    a = _red_in(a, "all")
    ax = _axis(a, axis)
    r = _np.all(a._a != 0, axis=ax)
    return bool(r) if ax is None else _W(_np.ascontiguousarray(r), BOOL)


def any(a, axis=None):
    a = _red_in(a, "any")
    ax = _axis(a, axis)
    r = _np.any(a._a != 0, axis=ax)
    return bool(r) if ax is None else _W(_np.ascontiguousarray(r), BOOL)


def size(a, axis=None):
    a = _arr(a, "size")
    if axis is None:
        return a.size
    return int(a._a.shape[_axis(a, axis)])


def trace(a):
    a = _arr(a, "trace")
    if a._a.ndim != 2 or a._a.shape[0] != a._a.shape[1]:
        raise ValueError("input must be a square matrix")
    d = _np.diagonal(a._a)
    if a._code == FLOAT:
        return s30(_np.cumsum(d, dtype=_np.float32)[-1])
    return int(_np.sum(d.astype(_np.int64)))


# --- elementwise two-argument -----------------------------------------------------
def _binary_fn(op, name):
    def f(x, y):
        # ulab's compare_function: ndarray_from_mp_obj on both sides (scalars -> 1-element arrays)
        if not isinstance(x, ndarray):
            cy0 = y._code if isinstance(y, ndarray) else FLOAT
            xa, cx = _operand(x, cy0)
            ya, cy = (y._a, y._code) if isinstance(y, ndarray) else _operand(y, cx)
            return _apply(op, xa, cx, ya, cy)
        ya, cy = _operand(y, x._code)
        return _apply(op, x._a, x._code, ya, cy)
    f.__name__ = name
    return f


equal = _binary_fn("eq", "equal")
not_equal = _binary_fn("ne", "not_equal")


def _minmax2(npf, name):
    from ._core import _result_code

    def f(x, y):
        xa, cx = (x._a, x._code) if isinstance(x, ndarray) else _operand(
            x, y._code if isinstance(y, ndarray) else FLOAT)
        ya, cy = (y._a, y._code) if isinstance(y, ndarray) else _operand(y, cx)
        code = _result_code(cx, cy)
        dt = _NP_OF[code]
        try:       # (astype without a copy: npf makes the new array)
            return _W(_np.ascontiguousarray(npf(xa.astype(dt, copy=False), ya.astype(dt, copy=False))), code)
        finally:
            _release()
    f.__name__ = name
    return f


maximum = _minmax2(_np.maximum, "maximum")
minimum = _minmax2(_np.minimum, "minimum")


def _bitwise(npf, name):
    def f(x, y):
        for v in (x, y):
            if not isinstance(v, ndarray):
                raise TypeError("%s: arguments must be ndarrays" % name)
            if v._code == FLOAT:
                raise TypeError("%s: not supported for float arrays" % name)
        from ._core import _result_code
        code = _result_code(x._code, y._code)
        if code == FLOAT:
            raise TypeError("%s: dtype combination gives float, not supported" % name)
        dt = _NP_OF[code]
        return _W(_np.ascontiguousarray(npf(x._a.astype(dt), y._a.astype(dt))), code)
    f.__name__ = name
    return f


bitwise_and = _bitwise(_np.bitwise_and, "bitwise_and")
bitwise_or = _bitwise(_np.bitwise_or, "bitwise_or")
bitwise_xor = _bitwise(_np.bitwise_xor, "bitwise_xor")
left_shift = _bitwise(_np.left_shift, "left_shift")
right_shift = _bitwise(_np.right_shift, "right_shift")


def arctan2(y, x):
    yd, ys = _float_in(y, "arctan2")
    xd, xs = _float_in(x, "arctan2")
    r = _np.arctan2(yd.astype(_np.float32), xd.astype(_np.float32))
    if ys and xs:
        return s30(r[0])
    return _W(_np.ascontiguousarray(r), FLOAT)


def around(a, decimals=0):
    a = _arr(a, "around")
    return _W(_np.ascontiguousarray(_np.around(a._a.astype(_np.float32), decimals)), FLOAT)


def clip(a, a_min, a_max):
    if not isinstance(a, ndarray):
        if isinstance(a, (int, float)):
            return a_min if a < a_min else (a_max if a > a_max else a)
        raise TypeError("clip: argument must be an ndarray or a scalar")
    lo = maximum(a, a_min)
    return minimum(lo, a_max)


def isfinite(x):
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return bool(_np.isfinite(x))
    x = _arr(x, "isfinite")
    return _W(_np.ascontiguousarray(_np.isfinite(x._a)), BOOL)


def isinf(x):
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return bool(_np.isinf(x))
    x = _arr(x, "isinf")
    return _W(_np.ascontiguousarray(_np.isinf(x._a)), BOOL)


def where(condition, x, y):
    c = _arr(condition, "where")
    xa, cx = (x._a, x._code) if isinstance(x, ndarray) else _operand(x, FLOAT)
    ya, cy = (y._a, y._code) if isinstance(y, ndarray) else _operand(y, cx)
    from ._core import _result_code
    code = _result_code(cx, cy)
    try:
        return _W(_np.ascontiguousarray(_np.where(c._a != 0, xa.astype(_NP_OF[code]), ya.astype(_NP_OF[code]))),
                  code)
    finally:
        _release()


def compress(condition, a, axis=None):
    a = _arr(a, "compress")
    cond = _nested(condition) if not isinstance(condition, ndarray) else condition._a
    r = _np.compress(_np.asarray(cond) != 0, a._a, axis=_axis(a, axis))
    return _W(_np.ascontiguousarray(r), a._code)


def delete(a, indices, axis=None):
    a = _arr(a, "delete")
    if isinstance(indices, ndarray):
        idx = indices._a.astype(_np.int64)
    elif isinstance(indices, (int, list, tuple)):
        idx = indices
    else:
        raise TypeError("delete: indices must be an int or an iterable of ints")
    return _W(_np.ascontiguousarray(_np.delete(a._a, idx, axis=_axis(a, axis))), a._code)


def diag(a, k=0):
    a = _arr(a, "diag")
    return _W(_np.ascontiguousarray(_np.diag(a._a, k)), a._code)


def diff(a, n=1, axis=-1):
    a = _arr(a, "diff")
    if not isinstance(n, int) or n < 0 or n > 9:
        raise ValueError("order must be a non-negative integer below 10")
    r = _np.diff(a._a.astype(_np.float32) if a._code == FLOAT else a._a, n=n, axis=_axis(a, axis))
    return _W(_np.ascontiguousarray(r), a._code)


def flip(a, axis=None):
    a = _arr(a, "flip")
    return _W(_np.ascontiguousarray(_np.flip(a._a, axis=_axis(a, axis))), a._code)


def roll(a, shift, axis=None):
    a = _arr(a, "roll")
    return _W(_np.ascontiguousarray(_np.roll(a._a, shift, axis=_axis(a, axis))), a._code)


def nonzero(a):
    a = _arr(a, "nonzero")
    return tuple(_W(_np.ascontiguousarray(i.astype(_np.uint16)), UINT16) for i in _np.nonzero(a._a))


def convolve(a, v):
    a = _arr(a, "convolve")
    v = _arr(v, "convolve")
    if a._a.ndim != 1 or v._a.ndim != 1:
        raise ValueError("convolve: arguments must be 1D arrays")
    return _W(_np.convolve(a._a.astype(_np.float32), v._a.astype(_np.float32)).astype(_np.float32), FLOAT)


def _from_mp_obj(v, name):
    """ulab's ndarray_from_mp_obj: an ndarray, or a scalar as a 1-element array (lists are rejected)."""
    if isinstance(v, ndarray):
        return v._a
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return _np.array([v], dtype=_np.float32)
    raise TypeError("%s: wrong operand type %s (ndarray or scalar)" % (name, type(v).__name__))


def interp(x, xp, fp, left=None, right=None):
    xa, xpa, fpa = (_from_mp_obj(v, "interp") for v in (x, xp, fp))
    if xpa.ndim != 1 or fpa.ndim != 1 or xpa.size < 2 or fpa.size < 2 or xpa.size != fpa.size:
        raise ValueError("interp is defined for 1D iterables of equal length")
    r = _np.interp(xa.astype(_np.float32).ravel(), xpa.astype(_np.float32), fpa.astype(_np.float32),
                   left=left, right=right)
    return _W(r.astype(_np.float32), FLOAT)


def polyfit(*args):
    if len(args) == 2:
        y, deg = args
        x = arange(len(y), dtype=FLOAT)
    elif len(args) == 3:
        x, y, deg = args
    else:
        raise TypeError("polyfit takes 2 or 3 arguments")
    xd = x._a if isinstance(x, ndarray) else _nested(x)
    yd = y._a if isinstance(y, ndarray) else _nested(y)
    if len(xd) != len(yd):
        raise ValueError("x and y must have the same length")
    if not isinstance(deg, int) or deg >= len(xd):
        raise ValueError("more degrees of freedom than data points")
    return _W(_np.polyfit(xd.astype(_np.float64), yd.astype(_np.float64), deg).astype(_np.float32), FLOAT)


def polyval(p, x):
    pd = p._a if isinstance(p, ndarray) else _nested(p)
    if isinstance(x, (int, float)):
        return s30(_np.polyval(pd.astype(_np.float32), _np.float32(x)))
    xd = x._a if isinstance(x, ndarray) else _nested(x)
    return _W(_np.ascontiguousarray(_np.polyval(pd.astype(_np.float32), xd.astype(_np.float32))
                                    .astype(_np.float32)), FLOAT)


def trapz(y, x=None, dx=1.0):
    y = _arr(y, "trapz")
    if x is not None:
        x = _arr(x, "trapz")
        return s30(_np.trapezoid(y._a.astype(_np.float32), x._a.astype(_np.float32))
                   if hasattr(_np, "trapezoid") else _np.trapz(y._a, x._a))
    f = _np.trapezoid if hasattr(_np, "trapezoid") else _np.trapz
    return s30(f(y._a.astype(_np.float32), dx=dx))


class _Vectorized:
    def __init__(self, f, otypes):
        self._f = f
        self._o = FLOAT if otypes is None else check_dtype(otypes)

    def __call__(self, x):
        if isinstance(x, (int, float)):
            return self._f(x)
        src = x if isinstance(x, ndarray) else array(x)
        vals = [self._f(v) for v in src._a.flat]
        return _W(_cast(_np.array(vals, dtype=_np.float64).reshape(src._a.shape), self._o), self._o)


def vectorize(f, otypes=None):
    if not callable(f):
        raise TypeError("vectorize: first argument must be callable")
    return _Vectorized(f, otypes)


def get_printoptions():
    return dict(_PRINT)


def set_printoptions(threshold=None, edgeitems=None):
    if threshold is not None:
        _PRINT["threshold"] = int(threshold)
    if edgeitems is not None:
        _PRINT["edgeitems"] = int(edgeitems)


def ndinfo(a):
    a = _arr(a, "ndinfo")
    print("class: ndarray")
    print("shape: %r" % (a.shape,))
    print("strides: %r" % (a.strides,))
    print("itemsize: %d" % a.itemsize)
    print("data pointer: 0x%x" % a._a.ctypes.data)
    print("type: %s" % _NAME_OF[a._code])


def save(fname, a):
    a = _arr(a, "save")
    with open(fname, "wb") as f:
        _np.save(f, _np.ascontiguousarray(a._a))


def load(fname):
    with open(fname, "rb") as f:
        d = _np.load(f, allow_pickle=False)
    if d.dtype not in _CODE_OF:
        raise TypeError("load: dtype %s does not exist in ulab" % d.dtype)
    return _W(_np.ascontiguousarray(d), _CODE_OF[d.dtype])


def savetxt(fname, a, fmt="%.8e", delimiter=" ", newline="\n", header="", footer="", comments="# "):
    a = _arr(a, "savetxt")
    _np.savetxt(fname, a._a, delimiter=delimiter, newline=newline, header=header, footer=footer,
                comments=comments)


def loadtxt(fname, dtype=FLOAT, comments="#", delimiter=None, max_rows=None, usecols=None, skiprows=0):
    check_dtype(dtype)
    d = _np.loadtxt(fname, dtype=_np.float64, comments=comments, delimiter=delimiter, max_rows=max_rows,
                    usecols=usecols, skiprows=skiprows, ndmin=1)
    return _W(_np.ascontiguousarray(_cast(d, dtype)), dtype)
