"""ulab.numpy (6.5.3, CircuitPython 9.2/10): exactly the names the device ships."""

import math as _math

from .._core import ndarray, BOOL as _BOOL, UINT8 as _U8, INT8 as _I8, UINT16 as _U16, INT16 as _I16, \
    FLOAT as _F
from .._numpy_impl import (  # noqa: F401
    acos, acosh, all, any, arange, arctan2, argmax, argmin, argsort, around, array, asarray, asin, asinh,
    atan, atanh, bitwise_and, bitwise_or, bitwise_xor, ceil, clip, compress, concatenate, convolve, cos, cosh,
    cross, degrees, delete, diag, diff, dot, empty, equal, exp, expm1, eye, flip, floor, frombuffer, full,
    get_printoptions, interp, isfinite, isinf, left_shift, linspace, load, loadtxt, log, log10, log2,
    logspace, max, maximum, mean, median, min, minimum, ndinfo, nonzero, not_equal, ones, polyfit, polyval,
    radians, right_shift, roll, save, savetxt, set_printoptions, sin, sinc, sinh, size, sort, sqrt, std, sum,
    tan, tanh, trace, trapz, vectorize, where, zeros)
from . import linalg, fft  # noqa: F401

e = _math.e
pi = _math.pi
inf = float("inf")
nan = float("nan")

bool = _BOOL
uint8 = _U8
int8 = _I8
uint16 = _U16
int16 = _I16
float = _F


def __getattr__(name):
    from .._core import absent
    from .._names import HINTS
    raise absent("ulab.numpy.%s" % name, HINTS.get(name, ""))


def __dir__():
    from .._names import NUMPY
    return sorted(NUMPY)
