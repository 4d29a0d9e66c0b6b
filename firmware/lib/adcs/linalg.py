# Small helpers shared by the flight code (ulab only): the 3-vector norm on Python scalars and
# input checks for the linear algebra.
#
# Every check raises a clear error that names the offending argument; none of
# them allocates more than a boolean mask of its input.
import math

from ulab import numpy as np


def norm3(v):
    # |v| of a 3-vector, in Python floats (nothing allocated: an ndarray unpacks without the heap,
    # where each index read allocates ~50 B).
    x, y, z = v
    return math.sqrt(x * x + y * y + z * z)


def shape_of(a, name):
    # ``a.shape`` as a tuple; TypeError naming ``name`` if ``a`` is not a ulab ndarray.
    try:
        return a.shape
    except AttributeError:
        raise TypeError("%s must be a ulab ndarray, got %s" % (name, type(a).__name__))


def check_shape(a, shape, name):
    # ValueError unless ``a.shape == shape`` (a tuple).
    s = shape_of(a, name)
    if tuple(s) != tuple(shape):
        raise ValueError("%s must have shape %s, got %s" % (name, tuple(shape), tuple(s)))
    return s


def check_finite(a, name):
    # ValueError if ``a`` holds a NaN or an infinity.
    if not np.all(np.isfinite(a)):
        raise ValueError("%s contains non-finite values (NaN or inf)" % name)


def check_diag(a, name, allow_zero=False):
    # ValueError unless the diagonal of the square ``a`` (or every entry of a 1-D ``a``) is > 0.
    #
    # ``allow_zero=True`` accepts >= 0. A 1-D array is read as the diagonal itself.
    s = shape_of(a, name)
    if len(s) == 1:
        d = np.min(a) if s[0] > 0 else 1.0
        bad = (d < 0.0) if allow_zero else not (d > 0.0)
        if bad:
            raise ValueError("%s has a %s diagonal entry (%g): not a valid square-root factor"
                             % (name, "negative" if allow_zero else "non-positive", d))
        return
    d = np.min(np.diag(a))                  # two ulab calls whatever n
    bad = (d < 0.0) if allow_zero else not (d > 0.0)
    if bad:
        for i in range(s[0]):               # error path only: find the entry
            d = a[i, i]
            if (d < 0.0) if allow_zero else not (d > 0.0):
                raise ValueError("%s[%d, %d] = %g: a square-root factor needs a %s diagonal"
                                 % (name, i, i, d, "non-negative" if allow_zero else "positive"))


def check_upper(a, name):
    # ValueError unless the square ``a`` is upper triangular (exact zeros below the diagonal).
    s = shape_of(a, name)
    for i in range(1, s[0]):
        if np.max(abs(a[i, :i])) > 0.0:
            raise ValueError("%s must be upper triangular (row %d has entries left of the diagonal)"
                             % (name, i))
