"""numba kernels for the shim's element-by-element float32 recurrences.

ulab reduces with running means (``RUN_MEAN`` / Welford), one element at a
time, in float32; the shim reproduces that order exactly, which as numpy-scalar
Python loops cost ~1 us per element (a 33x33 ``np.sum`` took 3 ms). These
kernels are the same loops compiled: every operation is a float32 operation
rounded on its own (numba's default ``fastmath=False``: no fused multiply-add),
so the results are bit-identical to the reference loops in ``_numpy_impl`` and
``_linalg`` (``tests/twin/test_twin_functions.py`` compares them).
"""
import numpy as _np
from numba import njit


@njit(cache=True)
def run_mean_sq(v):
    """ulab norm: dot += (v*v - dot) / count over the 1-D float32 ``v``; returns dot (float32)."""
    dot = _np.float32(0.0)
    for k in range(v.shape[0]):
        x = v[k]
        dot = dot + (x * x - dot) / _np.float32(k + 1)
    return dot


@njit(cache=True)
def welford_rows(x, std):
    """Running mean (and Welford S when std) down axis 0 of the 2-D float32 ``x`` -> (M, S)."""
    n, m = x.shape
    M = _np.zeros(m, _np.float32)
    S = _np.zeros(m, _np.float32)
    for i in range(n):
        d = _np.float32(i + 1)
        for j in range(m):
            v = x[i, j]
            mj = M[j]
            mm = mj + (v - mj) / d
            if std:
                S[j] = S[j] + (v - mj) * (v - mm)
            M[j] = mm
    return M, S
