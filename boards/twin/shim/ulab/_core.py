"""Strict CPython stand-in for ulab 6.5.3 ``ndarray`` and ``ulab.numpy`` (CircuitPython 9.2/10, pycubed_v05).

Not a numpy subclass: an ndarray here wraps a numpy array (``_a``) of one of the
device dtypes, so that every method/operator ulab lacks raises an error naming
it.  Behaviour choices (documented in boards/twin/README.md):

* float32 data, default dtype ``float`` (typecode 102); dtypes are the int
  typecodes bool=63, uint8=66, int8=98, uint16=72, int16=104, float=102.
* at most 2 dimensions.
* indexing: ints, slices, tuples of them, and a 1-D boolean ndarray mask on a
  1-D array.  A list/tuple-of-list/float/integer-array index *raises* (the device
  silently returns None, or raises NotImplementedError).
* ``==`` / ``!=`` on an ndarray *raise* TypeError (CircuitPython gives
  "unexpected results"); use ``np.equal`` / ``np.not_equal``.
* ``bool(a)`` raises (the device returns ``len(a) != 0``, not the contents).
* integer-by-integer ``/`` truncates toward zero like ulab's C loop.
* scalars leaving an array (indexing, ``dot`` of vectors, ``norm``, reductions,
  ``tolist``) are Python floats truncated to the device's 30-bit REPR_C
  float (low two bits of the float32 cleared).  Set the environment variable
  ``ADCS_SHIM_SCALAR30=0`` before import to keep full float32 scalars.
"""

import array as _array
import dis as _dis
import os as _os
import struct as _struct
import sys as _sys

import numpy as _np

try:
    from boards.twin import heap as _heap
except ImportError:  # shim used without the repo root on sys.path
    _root = _os.path.dirname(_os.path.dirname(_os.path.dirname(_os.path.dirname(
        _os.path.dirname(_os.path.abspath(__file__))))))
    if _root not in _sys.path:
        _sys.path.append(_root)
    from boards.twin import heap as _heap

ULAB_VERSION = "6.5.3-2D"
MAX_DIMS = 2
LINALG_EPSILON = _np.float32(1.2e-7)
SCALAR30 = _os.environ.get("ADCS_SHIM_SCALAR30", "1") != "0"

# --- dtypes -----------------------------------------------------------------
BOOL, UINT8, INT8, UINT16, INT16, FLOAT = 63, 66, 98, 72, 104, 102
_NP_OF = {BOOL: _np.dtype(_np.bool_), UINT8: _np.dtype(_np.uint8), INT8: _np.dtype(_np.int8),
          UINT16: _np.dtype(_np.uint16), INT16: _np.dtype(_np.int16), FLOAT: _np.dtype(_np.float32)}
_CODE_OF = {v: k for k, v in _NP_OF.items()}
_NAME_OF = {BOOL: "bool", UINT8: "uint8", INT8: "int8", UINT16: "uint16", INT16: "int16", FLOAT: "float"}
_INTS = (UINT8, INT8, UINT16, INT16)

# ulab's binary-operator upcasting table (bool behaves as uint8)
_UP = {}
for _a_, _b_, _r_ in [(UINT8, UINT8, UINT8), (UINT8, INT8, INT16), (UINT8, UINT16, UINT16),
                      (UINT8, INT16, INT16), (INT8, INT8, INT8), (INT8, UINT16, UINT16),
                      (INT8, INT16, INT16), (UINT16, UINT16, UINT16), (UINT16, INT16, FLOAT),
                      (INT16, INT16, INT16)]:
    _UP[(_a_, _b_)] = _r_
    _UP[(_b_, _a_)] = _r_


def _result_code(ca, cb):
    ca = UINT8 if ca == BOOL else ca
    cb = UINT8 if cb == BOOL else cb
    if ca == FLOAT or cb == FLOAT:
        return FLOAT
    return _UP[(ca, cb)]


class UlabAbsentError(AttributeError):
    """A name that exists in NumPy/SciPy but not in ulab 6.5.3 on CircuitPython."""


def absent(what, hint=""):
    msg = "%s does not exist in ulab 6.5.3 (CircuitPython 9.2/10)" % what
    if hint:
        msg += ": " + hint
    return UlabAbsentError(msg)


def check_dtype(dtype):
    if dtype in _NP_OF and not isinstance(dtype, bool):
        return dtype
    raise TypeError("dtype %r is not a ulab dtype: use np.bool, np.uint8, np.int8, np.uint16, "
                    "np.int16 or np.float (int32/float32/float64/complex do not exist)" % (dtype,))


# --- 30-bit scalar floats ---------------------------------------------------
_pack_f = _struct.Struct("<f").pack
_unpack_f = _struct.Struct("<f").unpack
_pack_I = _struct.Struct("<I").pack
_unpack_I = _struct.Struct("<I").unpack


def s30(x):
    """A float32 value as the device's Python float (REPR_C: 2 low bits dropped)."""
    # One float32 buffer seen also as its uint32 bits: the store rounds to float32 (beyond its
    # range: +-inf, as the device holds), the bits lose their 2 low ones unless inf/nan, the load
    # is the Python float.  ~0.6x the time of the struct form (_s30_struct, its reference), and
    # not reentrant across threads: no switch can fall inside (no call, no backward jump), and
    # the twin flies one flight per process (ground.mc_engines).
    _S30_F[0] = x
    if SCALAR30:
        u = _S30_U[0]
        if (u & 0x7F800000) != 0x7F800000:   # inf/nan keep their meaning
            _S30_U[0] = u & 0xFFFFFFFC
    return _S30_F[0]


_S30_F = _array.array("f", [0.0])
_S30_U = memoryview(_S30_F).cast("B").cast("I")


def _s30_struct(x):
    """s30 by struct packing (the reference form of s30; the same values)."""
    try:
        b = _pack_f(x)
    except OverflowError:          # beyond float32 range: the device holds inf
        return float("inf") if x > 0 else float("-inf")
    if not SCALAR30:
        return _unpack_f(b)[0]
    (u,) = _unpack_I(b)
    if (u & 0x7F800000) == 0x7F800000:   # inf/nan keep their meaning
        return _unpack_f(b)[0]
    return _unpack_f(_pack_I(u & 0xFFFFFFFC))[0]


def _scalar_out(v, code):
    if code == FLOAT:
        return s30(v)
    if code == BOOL:
        return bool(v)
    return int(v)


# --- operators ulab 6.5.3 does not reflect ----------------------------------------------
def _unsupported(name, left, right):
    return TypeError("unsupported types for %s: '%s', 'ndarray' (ulab 6.5.3 has no reflected %s: put the "
                     "array on the left)" % (name, type(left).__name__, name))


_CMP_AT = {}            # code object -> {instruction offset: comparison operator}
_CMP_NAME = {"<": "__lt__", "<=": "__le__", ">": "__gt__", ">=": "__ge__"}


def _not_reflected(other, op, mirrored, arr):
    """``other`` unchanged, or TypeError when the comparison being evaluated is the reflection of
    ``scalar OP array`` (Python calls ``array.__gt__(2)`` for ``2 < array``; ulab 6.5.3 does not
    reflect comparisons, so on the device ``2 < array`` raises TypeError).  The two cases are told
    apart by the operator of the COMPARE_OP the caller is executing."""
    if isinstance(other, ndarray):
        return other
    f = _sys._getframe(2)
    code = f.f_code
    ops = _CMP_AT.get(code)
    if ops is None:
        ops = {}
        for ins in _dis.get_instructions(code):
            if ins.opname == "COMPARE_OP":
                ops[ins.offset] = ins.argrepr.replace("bool(", "").rstrip(")")
        _CMP_AT[code] = ops
    src = ops.get(f.f_lasti)
    if src is not None and src != op:
        raise TypeError("unsupported types for %s: '%s', 'ndarray' (ulab 6.5.3 does not reflect comparisons: "
                        "write the array on the left)" % (_CMP_NAME.get(src, mirrored), type(other).__name__))
    return other


# --- ndarray ----------------------------------------------------------------
class ndarray:
    """ulab ndarray stand-in (see module docstring)."""

    __slots__ = ("_a", "_code", "_tok", "_cost", "_base", "__weakref__")

    # construction helper (not part of the ulab API): _wrap(npa, code=None, view=False, base=None),
    # the module-level function below, also reachable as ndarray._wrap

    def __del__(self):
        try:
            _free(self._tok, self._cost)
        except Exception:
            pass

    def __init__(self, *args, **kwargs):
        raise TypeError("create ulab arrays with np.array/zeros/ones/...; ndarray() is not a constructor here")

    # --- absent API -----------------------------------------------------
    def __getattr__(self, name):
        hints = {"sum": "use np.sum(a)", "mean": "use np.mean(a)", "max": "use np.max(a)",
                 "min": "use np.min(a)", "astype": "use np.array(a, dtype=...)",
                 "fill": "use a[:] = value", "dot": "use np.dot(a, b)", "ndim": "use len(a.shape)",
                 "std": "use np.std(a)", "argmax": "use np.argmax(a)", "argmin": "use np.argmin(a)",
                 "any": "use np.any(a)", "all": "use np.all(a)", "clip": "use np.clip(a, lo, hi)",
                 "ravel": "use a.flatten()", "squeeze": "use reshape", "item": "use a[i]",
                 "real": "complex is disabled", "imag": "complex is disabled", "nbytes": "use a.size * a.itemsize",
                 "trace": "use np.trace(a)", "round": "use np.around(a)", "cumsum": "no cumsum in ulab",
                 "prod": "no prod in ulab", "view": "no views by dtype in ulab", "conj": "complex is disabled"}
        if name.startswith("__"):
            raise AttributeError(name)
        raise absent("ndarray.%s" % name, hints.get(name, ""))

    def __matmul__(self, other):
        raise TypeError("'@' (matmul) does not exist in ulab 6.5.3 (ulab issue #277): use np.dot(a, b)")

    __rmatmul__ = __imatmul__ = __matmul__

    def __mod__(self, other):
        raise TypeError("'%' on ndarrays does not exist in ulab 6.5.3 (it arrived in ulab 6.9)")

    __rmod__ = __imod__ = __divmod__ = __rdivmod__ = __mod__

    def __eq__(self, other):
        raise TypeError("'==' on ulab arrays gives unexpected results in CircuitPython (ulab manual): "
                        "use np.equal(a, b), or compare scalars")

    def __ne__(self, other):
        raise TypeError("'!=' on ulab arrays gives unexpected results in CircuitPython (ulab manual): "
                        "use np.not_equal(a, b), or compare scalars")

    __hash__ = object.__hash__

    def __bool__(self):
        raise TypeError("truth value of a ulab ndarray: on the device it is len(a) != 0, not its contents; "
                        "use np.any(a)/np.all(a) or len(a)")

    # copy/deepcopy/pickle make a new, separately charged dense array (never a second owner of a charge)
    def __copy__(self):
        return self.copy()

    def __deepcopy__(self, memo):
        return self.copy()

    def __reduce__(self):
        return (_rebuild, (_np.array(self._a, copy=True, order="C"), self._code))

    def __array__(self, dtype=None, copy=None):   # lets desktop tests hand shim arrays to numpy
        return _np.array(self._a, dtype=dtype, copy=True)

    # --- properties -----------------------------------------------------
    @property
    def shape(self):
        return tuple(self._a.shape)

    @shape.setter
    def shape(self, new):
        if not isinstance(new, tuple):
            raise TypeError("shape must be a tuple")
        if not self._a.flags["C_CONTIGUOUS"]:
            raise ValueError("cannot assign a new shape to a non-dense array (a view): copy() it first")
        n = _np.reshape(self._a, _check_shape(new, self._a.size))
        self._a = n

    @property
    def size(self):
        return int(self._a.size)

    @property
    def itemsize(self):
        return int(self._a.itemsize)

    @property
    def strides(self):
        return tuple(int(s) for s in self._a.strides)

    @property
    def dtype(self):
        # ulab 6.5.3 keeps booleans as uint8 with a flag: .dtype of a boolean array reads uint8
        # (66), even for np.array(..., dtype=np.bool); so `m.dtype == np.bool` is False there too
        return UINT8 if self._code == BOOL else self._code

    @property
    def T(self):
        return self.transpose()

    @property
    def flat(self):
        return _FlatIter(self)

    # --- methods --------------------------------------------------------
    def transpose(self):
        return _wrap(self._a.T, self._code, view=True, base=self)

    def reshape(self, shape):
        if not isinstance(shape, tuple):
            raise TypeError("shape must be a tuple (ulab's reshape takes one tuple argument)")
        shape = _check_shape(shape, self._a.size)
        if self._a.flags["C_CONTIGUOUS"]:
            return _wrap(self._a.reshape(shape), self._code, view=True, base=self)
        return _wrap(_np.ascontiguousarray(self._a).reshape(shape), self._code)

    def copy(self):
        return _wrap(_np.array(self._a, copy=True, order="C"), self._code)

    def flatten(self, order="C"):
        if order not in ("C", "F"):
            raise ValueError("flattening order must be either 'C', or 'F'")
        return _wrap(self._a.flatten(order=order), self._code)

    def tolist(self):
        if self._a.ndim == 1:
            return [_scalar_out(v, self._code) for v in self._a]
        return [[_scalar_out(v, self._code) for v in row] for row in self._a]

    def tobytes(self):
        if not self._a.flags["C_CONTIGUOUS"]:
            raise ValueError("tobytes can be invoked for dense arrays only")
        return bytearray(self._a.tobytes())

    def byteswap(self, inplace=False):
        if inplace:
            self._a.byteswap(inplace=True)
            return self
        return _wrap(self._a.byteswap(inplace=False), self._code)

    def sort(self, axis=-1):
        if axis is None:
            raise TypeError("sort in place needs an axis (ulab)")
        self._a.sort(axis=axis)
        return None

    # --- container protocol -------------------------------------------
    def __len__(self):
        return int(self._a.shape[0])

    def __iter__(self):
        a = self._a
        if a.ndim == 1:
            if self._code == FLOAT:            # element by element, as ulab's iterator reads
                for i in range(a.shape[0]):
                    yield s30(a.item(i))       # (a Python float of the same float32 value)
            else:
                for v in a:
                    yield _scalar_out(v, self._code)
        else:
            for i in range(self._a.shape[0]):
                yield _wrap(self._a[i], self._code, view=True, base=self)

    def __repr__(self):
        body = _np.array2string(self._a, separator=", ", threshold=_PRINT["threshold"],
                                edgeitems=_PRINT["edgeitems"])
        return "array(%s, dtype=%s)" % (body, _NAME_OF[self._code] if self._code != FLOAT else "float32")

    __str__ = __repr__

    def __getitem__(self, key):
        a = self._a
        # fast paths (the same checks and the same result as _index below): a[i] on 1-D, a row
        # a[i] of 2-D, a[i, j], a plain slice a[s] and the 2-D pairs (i, s), (s, i), (s, s)
        tk = type(key)
        if tk is int:
            sh = a.shape
            n = sh[0]
            if -n <= key < n:
                if len(sh) == 1:
                    _transient(_HDR)           # ulab builds a view, then reads the item
                    if self._code == FLOAT:
                        return s30(a.item(key))
                    return _scalar_out(a[key], self._code)
                return _wrap(a[key], self._code, True, self)
        elif tk is slice:
            if _plain_slice(key):
                return _wrap(a[key], self._code, True, self)
        elif tk is tuple and len(key) == 2 and len(a.shape) == 2:
            k0, k1 = key
            t0 = type(k0)
            t1 = type(k1)
            n0, n1 = a.shape
            if t0 is int:
                if -n0 <= k0 < n0:
                    if t1 is int:
                        if -n1 <= k1 < n1:
                            _transient(_HDR)
                            if self._code == FLOAT:
                                return s30(a.item(k0, k1))
                            return _scalar_out(a[key], self._code)
                    elif t1 is slice and _plain_slice(k1):
                        return _wrap(a[key], self._code, True, self)
            elif t0 is slice and _plain_slice(k0):
                if t1 is slice:
                    if _plain_slice(k1):
                        return _wrap(a[key], self._code, True, self)
                elif t1 is int and -n1 <= k1 < n1:
                    return _wrap(a[key], self._code, True, self)
        kind, k = _index(self, key)
        if kind == "mask":
            return _wrap(self._a[k], self._code)
        r = self._a[k]
        if isinstance(r, _np.ndarray) and r.ndim > 0:
            return _wrap(r, self._code, view=True, base=self)
        _transient(_HDR)   # ulab builds a view, then reads the item
        return _scalar_out(r, self._code)

    def __setitem__(self, key, value):
        # fast paths: a float array set from a float32-range number (no cast warning possible) or
        # from a float ndarray, at an index the fast paths of __getitem__ take
        if self._code == FLOAT:
            tv = type(value)
            if tv is ndarray:
                if value._code == FLOAT and _fast_key(self._a, key):
                    self._a[key] = value._a
                    return
            elif (tv is float or tv is int) and -3.0e38 < value < 3.0e38:
                a = self._a
                tk = type(key)
                if tk is int:
                    n = a.shape[0]
                    if -n <= key < n:
                        a[key] = value
                        return
                elif tk is tuple and len(key) == 2 and len(a.shape) == 2 and type(key[0]) is int \
                        and type(key[1]) is int:
                    n0, n1 = a.shape
                    if -n0 <= key[0] < n0 and -n1 <= key[1] < n1:
                        a[key] = value
                        return
                elif _fast_key(a, key):
                    a[key] = value
                    return
            elif tv is tuple or tv is list:
                # v[0:3] = (x, y, z) of float32-range floats: numpy casts each double to float32
                # as the float64 array of the path below does (no cast warning possible)
                if _fast_key(self._a, key):
                    for x in value:
                        if type(x) is not float or not -3.0e38 < x < 3.0e38:
                            break
                    else:
                        self._a[key] = value
                        return
        kind, k = _index(self, key)
        if isinstance(value, ndarray):
            v = value._a
        elif isinstance(value, (list, tuple)):
            v = _np.asarray(value, dtype=_np.float64)
        elif isinstance(value, (int, float)):
            v = value
        else:
            raise TypeError("cannot assign %s to an ndarray element/slice" % type(value).__name__)
        with _np.errstate(all="ignore"):
            self._a[k] = v

    # --- arithmetic -----------------------------------------------------
    def _binop(self, other, op, reflected=False):
        # (add, sub, mul and truediv try the float fast paths of _fast_binop below first)
        x, cx = self._a, self._code
        y, cy = _operand(other, cx)
        if reflected:
            x, cx, y, cy = y, cy, x, cx
        return _apply(op, x, cx, y, cy)

    def __add__(self, o): return self._binop(o, "add")
    def __radd__(self, o): return self._binop(o, "add", True)
    def __sub__(self, o): return self._binop(o, "sub")
    def __rsub__(self, o): return self._binop(o, "sub", True)
    def __mul__(self, o): return self._binop(o, "mul")
    def __rmul__(self, o): return self._binop(o, "mul", True)
    def __truediv__(self, o): return self._binop(o, "div")
    def __rtruediv__(self, o): return self._binop(o, "div", True)
    def __floordiv__(self, o): return self._binop(o, "fdiv")
    # ulab 6.5.3 implements only the reflected + - * / ** (REVERSE_* in ndarray_binary_op):
    # `2 // a`, `2 & a`, `2 | a`, `2 ^ a` raise TypeError on the device
    def __rfloordiv__(self, o): raise _unsupported("__floordiv__", o, self)
    def __pow__(self, o): return self._binop(o, "pow")
    def __rpow__(self, o): return self._binop(o, "pow", True)
    def __lt__(self, o): return self._binop(_not_reflected(o, "<", "__gt__", self), "lt")
    def __le__(self, o): return self._binop(_not_reflected(o, "<=", "__ge__", self), "le")
    def __gt__(self, o): return self._binop(_not_reflected(o, ">", "__lt__", self), "gt")
    def __ge__(self, o): return self._binop(_not_reflected(o, ">=", "__le__", self), "ge")
    def __and__(self, o): return self._binop(o, "and")
    def __rand__(self, o): raise _unsupported("__and__", o, self)
    def __or__(self, o): return self._binop(o, "or")
    def __ror__(self, o): raise _unsupported("__or__", o, self)
    def __xor__(self, o): return self._binop(o, "xor")
    def __rxor__(self, o): raise _unsupported("__xor__", o, self)
    def __lshift__(self, o): raise TypeError("'<<' on ndarrays does not exist in ulab 6.5.3: use np.left_shift(a, b)")
    def __rshift__(self, o): raise TypeError("'>>' on ndarrays does not exist in ulab 6.5.3: use np.right_shift(a, b)")
    __rlshift__ = __lshift__
    __rrshift__ = __rshift__

    def _inplace(self, other, op):
        if self._code == FLOAT:
            f = _FAST.get(op)
            if f is not None:
                # fast path (the same result and charges as below) for a float array operand (a
                # float / small-int scalar took _fast_inplace's path before reaching here)
                if type(other) is ndarray:
                    if other._code == FLOAT:
                        y = other._a
                        try:
                            f(self._a, y, out=self._a)
                        except ValueError:
                            raise ValueError("operands could not be broadcast together (in-place %s of %r by %r)"
                                             % (op, self._a.shape, y.shape)) from None
                        finally:
                            if _PENDING:
                                _release()
                        return self
        y, cy = _operand(other, self._code)
        if self._code == FLOAT and cy == FLOAT and op in _FAST:
            try:
                with _np.errstate(all="ignore"):
                    _FAST[op](self._a, y, out=self._a)
            except ValueError:
                raise ValueError("operands could not be broadcast together (in-place %s of %r by %r)"
                                 % (op, self._a.shape, y.shape)) from None
            finally:
                _release()
            return self
        try:
            if self._code != FLOAT:
                if op == "div":
                    raise TypeError("results cannot be cast to specified type ('/=' on an integer array)")
                if cy == FLOAT:
                    raise TypeError("cannot cast output with casting rule (in-place %s of an integer array "
                                    "with a float)" % op)
            try:
                _np.broadcast_to(y, self._a.shape)
            except ValueError:
                raise ValueError("operands could not be broadcast together (in-place %s of %r by %r)"
                                 % (op, self._a.shape, y.shape)) from None
            with _np.errstate(all="ignore"):
                if self._code == FLOAT:
                    res = _apply(op, self._a, FLOAT, y, cy, wrap=False)
                else:   # C: lhs op= rhs, stored back into the lhs type (wraps)
                    xl = self._a.astype(_np.int64)
                    yl = y.astype(_np.int64)
                    if op == "pow":
                        res = _np.power(xl.astype(_np.float64), yl.astype(_np.float64)).astype(_np.int64)
                    else:
                        res = {"add": _np.add, "sub": _np.subtract, "mul": _np.multiply}[op](xl, yl)
                    res = res.astype(self._a.dtype) if self._code != BOOL else (res != 0)
                self._a[...] = res
        finally:
            _release()
        return self

    def __iadd__(self, o): return self._inplace(o, "add")
    def __isub__(self, o): return self._inplace(o, "sub")
    def __imul__(self, o): return self._inplace(o, "mul")
    def __itruediv__(self, o): return self._inplace(o, "div")
    def __ipow__(self, o): return self._inplace(o, "pow")

    def __ifloordiv__(self, o):
        raise absent("in-place '//='", "write a = a // b")

    def __neg__(self):
        return _wrap(-self._a, self._code) if self._code != BOOL else \
            _wrap(-(self._a.astype(_np.uint8)), UINT8)

    def __pos__(self):
        return self.copy()

    def __abs__(self):
        if self._code in (UINT8, UINT16, BOOL):
            return self.copy()
        return _wrap(_np.abs(self._a), self._code)

    def __invert__(self):
        if self._code == FLOAT:
            raise ValueError("operation is not supported for given type ('~' on a float array)")
        if self._code == BOOL:
            return _wrap(~self._a, BOOL)
        return _wrap(~self._a, self._code)


_new_object = object.__new__
_charge = _heap.charge
_charge_dense = _heap.charge_dense
_free = _heap.free
_transient = _heap.transient
_HDR = _heap.HEADER_BYTES


def _wrap(npa, code=None, view=False, base=None):
    """Wrap the numpy array ``npa`` as a shim ndarray, charged its device cost (heap.array_cost):
    a view its 48-B header, a dense array header + data in 16-B blocks and the 16-B strides
    vector ulab makes for it (a transient)."""
    nd = npa.ndim
    if nd > MAX_DIMS:
        raise ValueError("ulab on the PyCubed supports at most 2 dimensions (ULAB_MAX_DIMS=2), got shape %r"
                         % (npa.shape,))
    if nd == 0:
        npa = npa.reshape(1)
    if code is None:
        code = _CODE_OF[npa.dtype]
    self = _new_object(ndarray)
    self._a = npa
    self._code = code
    self._base = base
    if _heap._limit is not None:            # a heap limit: charge, then the transient (either may raise)
        cost = _heap.array_cost(npa.itemsize, npa.size, view=view)
        self._cost = cost
        self._tok = _charge(cost)
        if not view:
            _transient(16)
        return self
    if view:
        self._cost = _HDR
        self._tok = _charge(_HDR)
    else:
        nb = npa.nbytes
        cost = _HDR + ((nb + 15) // 16 * 16 if nb > 0 else 0)
        self._cost = cost
        self._tok = _charge_dense(cost)
    return self


ndarray._wrap = staticmethod(_wrap)
_f32 = _np.float32
_SCALAR_BYTES = _heap.array_cost(4, 1)    # a scalar operand as a 1-element array: 64 B


def s30_array(x):
    """s30 of every element of a float32 numpy array, as float64 (the same values, vectorised)."""
    x = _np.ascontiguousarray(x, dtype=_np.float32)
    if not SCALAR30:
        return x.astype(_np.float64)
    from . import _kernels
    return _kernels.s30_bits(x.view(_np.uint32)).view(_np.float32).astype(_np.float64)


def desktop_floats(a):
    """``np.array([float(a[i]) for i in range(len(a))])`` for a 1-D float shim array, in one call,
    with the same heap transients (a 48-B view per element read); None for anything else."""
    if type(a) is not ndarray or a._code != FLOAT or a._a.ndim != 1:
        return None
    _heap.transients(_HDR, a._a.shape[0])
    return s30_array(a._a)


def desktop_floats_many(arrays):
    """``[desktop_floats(a) for a in arrays]`` in one s30 pass (the same values and transients);
    None when any of them is not a 1-D float shim array."""
    parts = []
    for a in arrays:
        if type(a) is not ndarray or a._code != FLOAT or a._a.ndim != 1:
            return None
        parts.append(a._a)
    n = 0
    for x in parts:
        n += x.shape[0]
    _heap.transients(_HDR, n)
    flat = s30_array(_np.concatenate(parts))
    out = []
    i = 0
    for x in parts:
        j = i + x.shape[0]
        out.append(flat[i:j])
        i = j
    return out


def _rebuild(data, code):
    return _wrap(data, code)


class _FlatIter:
    __slots__ = ("_arr",)

    def __init__(self, arr):
        self._arr = arr

    def __iter__(self):
        code = self._arr._code
        for v in self._arr._a.flat:
            yield _scalar_out(v, code)

    def __getattr__(self, name):
        raise absent("ndarray.flat.%s" % name, "ulab's flatiter only iterates")


_PRINT = {"threshold": 10, "edgeitems": 3}


def _check_shape(shape, size):
    if len(shape) == 0 or len(shape) > MAX_DIMS:
        raise ValueError("ulab on the PyCubed supports 1 or 2 dimensions (ULAB_MAX_DIMS=2), got shape %r" % (shape,))
    for s in shape:
        if not isinstance(s, int) or isinstance(s, bool):
            raise TypeError("shape entries must be ints, got %r" % (shape,))
    neg = [s for s in shape if s < 0]
    if neg:
        if len(neg) > 1 or neg[0] != -1:
            raise ValueError("bad shape %r" % (shape,))
        known = 1
        for s in shape:
            if s >= 0:
                known *= s
        if known == 0 or size % known:
            raise ValueError("cannot reshape array of size %d into shape %r" % (size, shape))
        shape = tuple(size // known if s < 0 else s for s in shape)
    n = 1
    for s in shape:
        n *= s
    if n != size:
        raise ValueError("cannot reshape array of size %d into shape %r" % (size, shape))
    return shape


_SILENT = ("on the device (ulab 6.5.3) a %s index silently returns None (and assignment through it is "
           "silently ignored): index with ints, slices or a 1-D boolean ndarray")


def _plain_slice(p):
    """A slice whose start, stop and step are ints or None (what _index accepts as is)."""
    a, b, c = p.start, p.stop, p.step
    return ((a is None or type(a) is int) and (b is None or type(b) is int)
            and (c is None or type(c) is int))


def _fast_key(a, key):
    """True when ``key`` is an index of the numpy array ``a`` that _index would pass unchanged:
    an int in range, a plain slice, or on a 2-D array a pair of them (ints in range)."""
    tk = type(key)
    if tk is int:
        n = a.shape[0]
        return -n <= key < n
    if tk is slice:
        return _plain_slice(key)
    if tk is tuple and len(key) == 2 and len(a.shape) == 2:
        for p, n in zip(key, a.shape):
            tp = type(p)
            if tp is int:
                if not -n <= p < n:
                    return False
            elif tp is not slice or not _plain_slice(p):
                return False
        return True
    return False


def _index(arr, key):
    """Validate an index the way ulab understands it; returns (kind, numpy_key)."""
    if type(key) is int:
        n = arr._a.shape[0]
        if not -n <= key < n:
            raise IndexError("index %d is out of bounds for axis 0 with size %d" % (key, n))
        return "basic", key
    if isinstance(key, ndarray):
        if key._code != BOOL:
            raise NotImplementedError("operation is implemented for 1D Boolean arrays only "
                                      "(integer-array indexing does not exist in ulab)")
        if key._a.ndim != 1 or arr._a.ndim != 1:
            raise NotImplementedError("operation is implemented for 1D Boolean arrays only "
                                      "(mask and array must both be 1-D)")
        if key._a.shape[0] != arr._a.shape[0]:
            raise ValueError("array and index length must be equal")
        return "mask", key._a
    parts = key if isinstance(key, tuple) else (key,)
    if isinstance(key, tuple) and len(key) > arr._a.ndim:
        raise IndexError("too many indices for a %d-D array" % arr._a.ndim)
    for p in parts:
        tp = type(p)
        if tp is int:
            continue
        if tp is slice:
            if ((p.start is None or type(p.start) is int) and (p.stop is None or type(p.stop) is int)
                    and (p.step is None or type(p.step) is int)):
                continue
        if isinstance(p, bool) or isinstance(p, (int, _np.integer)):
            continue
        if isinstance(p, slice):
            for f in (p.start, p.stop, p.step):
                if f is not None and not isinstance(f, int):
                    raise TypeError("slice indices must be ints, got %r" % (p,))
            continue
        if isinstance(p, list):
            raise TypeError(_SILENT % "list")
        if isinstance(p, float):
            raise TypeError(_SILENT % "float")
        if p is None or p is Ellipsis:
            raise IndexError("None/newaxis and ... indexing do not exist in ulab")
        if isinstance(p, ndarray):
            raise NotImplementedError("operation is implemented for 1D Boolean arrays only "
                                      "(an ndarray inside a tuple index is not supported)")
        raise TypeError(_SILENT % type(p).__name__)
    for axis, p in enumerate(parts):
        if not isinstance(p, slice):
            n = arr._a.shape[axis]
            if not -n <= int(p) < n:
                raise IndexError("index %d is out of bounds for axis %d with size %d" % (int(p), axis, n))
    return "basic", key


def _int_scalar_code(v, other):
    if other in (INT8, INT16):
        if 0 <= v <= 127:
            return INT8
        if 128 <= v <= 32767:
            return INT16
    else:
        if 0 <= v <= 255:
            return UINT8
        if 256 <= v <= 32767:
            return UINT16
    if -127 <= v <= -1:
        return INT8
    if -32767 <= v <= -128:
        return INT16
    return FLOAT


_PENDING = []   # charges of scalar operands wrapped as 1-element arrays, alive until the op ends


def _release():
    """Free the wrapped scalar operands of the operation that just finished."""
    while _PENDING:
        tok, n = _PENDING.pop()
        _heap.free(tok, n, transient=True)


def _hold(nbytes):
    _PENDING.append((_heap.charge(nbytes, transient=True), nbytes))


def _operand(other, other_code):
    """Turn the second operand into (numpy array, code) as ulab does (scalars become 1-element
    arrays, charged until the operation ends: call _release())."""
    if isinstance(other, ndarray):
        return other._a, other._code
    if isinstance(other, bool):
        other = int(other)
    if isinstance(other, int):
        code = _int_scalar_code(other, other_code)
        _hold(_heap.array_cost(_NP_OF[code].itemsize, 1))
        return _np.array([other], dtype=_NP_OF[code]), code
    if isinstance(other, float):
        _hold(_heap.array_cost(4, 1))
        return _np.array([other], dtype=_np.float32), FLOAT
    if isinstance(other, (_np.floating, _np.integer)):
        raise TypeError("numpy scalar %r in a ulab expression: the device has no numpy; use a Python float/int"
                        % (other,))
    raise TypeError("unsupported operand type for a ulab ndarray operation: %s (wrap lists with np.array)"
                    % type(other).__name__)


_CMP = {"lt": _np.less, "le": _np.less_equal, "gt": _np.greater, "ge": _np.greater_equal,
        "eq": _np.equal, "ne": _np.not_equal}


def _apply(op, x, cx, y, cy, wrap=True):
    try:
        return _apply1(op, x, cx, y, cy, wrap)
    finally:
        if wrap:
            _release()


_FAST = {"add": _np.add, "sub": _np.subtract, "mul": _np.multiply, "div": _np.divide}


def _apply1(op, x, cx, y, cy, wrap):
    if cx == FLOAT and cy == FLOAT and op in _FAST and (x.shape == y.shape or y.size == 1 or x.size == 1):
        with _np.errstate(all="ignore"):
            res = _FAST[op](x, y, order="C")
        if not wrap:
            return res
        return _wrap(res, FLOAT)
    try:
        _np.broadcast_shapes(x.shape, y.shape)
    except ValueError:
        raise ValueError("operands could not be broadcast together with shapes %r %r" % (x.shape, y.shape)) from None
    xb = x.astype(_np.uint8) if cx == BOOL else x
    yb = y.astype(_np.uint8) if cy == BOOL else y
    with _np.errstate(all="ignore"):
        if op in _CMP:
            rc = FLOAT if FLOAT in (cx, cy) else None
            if rc == FLOAT:
                res = _CMP[op](xb.astype(_np.float32), yb.astype(_np.float32))
            else:
                res = _CMP[op](xb.astype(_np.int32), yb.astype(_np.int32))
            code = BOOL
        elif op in ("and", "or", "xor"):
            if FLOAT in (cx, cy):
                raise TypeError("bitwise operation '%s' is not supported for float arrays" % op)
            code = _result_code(cx, cy)
            if cx == BOOL and cy == BOOL:
                code = BOOL
                xb, yb = x, y
            dt = _NP_OF[code]
            f = {"and": _np.bitwise_and, "or": _np.bitwise_or, "xor": _np.bitwise_xor}[op]
            res = f(xb.astype(dt), yb.astype(dt))
        else:
            code = _result_code(cx, cy)
            dt = _NP_OF[code]
            if op == "div":
                if code != FLOAT:
                    if _np.any(yb == 0):
                        raise ZeroDivisionError("integer division by zero in a ulab array expression")
                    q = _np.trunc(xb.astype(_np.float64) / yb.astype(_np.float64))
                    res = q.astype(_np.float32)
                else:
                    res = _np.divide(xb.astype(_np.float32), yb.astype(_np.float32))
                code = FLOAT
            elif op == "fdiv":
                if code != FLOAT:
                    if _np.any(yb == 0):
                        raise ZeroDivisionError("integer division by zero in a ulab array expression")
                    res = _np.trunc(xb.astype(_np.float64) / yb.astype(_np.float64)).astype(dt)
                else:
                    res = _np.floor(_np.divide(xb.astype(_np.float32), yb.astype(_np.float32)))
            elif op == "pow":
                if code == FLOAT:
                    res = _np.power(xb.astype(_np.float32), yb.astype(_np.float32))
                else:
                    res = _np.power(xb.astype(_np.float64), yb.astype(_np.float64)).astype(_np.int64).astype(dt)
            else:
                f = {"add": _np.add, "sub": _np.subtract, "mul": _np.multiply}[op]
                res = f(xb.astype(dt), yb.astype(dt))
    if not wrap:
        return res
    return _wrap(_np.ascontiguousarray(res), code)


# --- the arithmetic operators, specialised per operator ----------------------------------
# The same fast paths as ndarray._binop / ndarray._inplace (float arrays with a float array of
# the same shape, one element, or a float / small-int scalar), without the extra call and the
# operator lookup; everything else goes through _binop / _inplace as before.
def _fast_binop(op, reflected):
    f = _FAST[op]

    def method(self, other):
        if self._code == FLOAT:
            to = type(other)
            if to is ndarray:
                if other._code == FLOAT:
                    x = self._a
                    y = other._a
                    if x.shape == y.shape or y.size == 1 or x.size == 1:
                        r = _wrap(f(y, x, order="C") if reflected else f(x, y, order="C"), FLOAT)
                        if _PENDING:
                            _release()
                        return r
            elif to is float or (to is int and -32768 < other < 32768):
                tok = _charge(_SCALAR_BYTES, True)
                try:
                    y = _f32(other)
                    r = _wrap(f(y, self._a, order="C") if reflected else f(self._a, y, order="C"), FLOAT)
                finally:
                    _free(tok, _SCALAR_BYTES, True)
                    if _PENDING:
                        _release()
                return r
        return self._binop(other, op, reflected)

    method.__name__ = "__%s%s__" % ("r" if reflected else "", {"div": "truediv"}.get(op, op))
    return method


def _fast_inplace(op):
    f = _FAST[op]

    def method(self, other):
        if self._code == FLOAT:
            to = type(other)
            if to is float or (to is int and -32768 < other < 32768):
                tok = _charge(_SCALAR_BYTES, True)
                try:
                    f(self._a, _f32(other), out=self._a)
                finally:
                    _free(tok, _SCALAR_BYTES, True)
                    if _PENDING:
                        _release()
                return self
        return self._inplace(other, op)

    method.__name__ = "__i%s__" % {"div": "truediv"}.get(op, op)
    return method


for _op_ in ("add", "sub", "mul", "div"):
    _nm_ = {"div": "truediv"}.get(_op_, _op_)
    setattr(ndarray, "__%s__" % _nm_, _fast_binop(_op_, False))
    setattr(ndarray, "__r%s__" % _nm_, _fast_binop(_op_, True))
    setattr(ndarray, "__i%s__" % _nm_, _fast_inplace(_op_))
del _op_, _nm_
