"""ulab.scipy.signal (6.5.3): sosfilt only."""

import numpy as _np

from .._core import ndarray as _nd, FLOAT as _F


def sosfilt(sos, x, zi=None):
    s = _np.asarray(sos._a if isinstance(sos, _nd) else sos, dtype=_np.float32)
    if s.ndim != 2 or s.shape[1] != 6:
        raise ValueError("sos array must be of shape (n_section, 6)")
    if not isinstance(x, _nd) or len(x.shape) != 1:
        raise TypeError("input must be a 1-D ndarray")
    y = x._a.astype(_np.float32).copy()
    z = _np.zeros((s.shape[0], 2), dtype=_np.float32) if zi is None else zi._a.astype(_np.float32).copy()
    for k in range(s.shape[0]):
        b0, b1, b2, a0, a1, a2 = s[k]
        for i in range(y.size):
            xi = y[i]
            yi = b0 * xi + z[k, 0]
            z[k, 0] = b1 * xi - a1 * yi + z[k, 1]
            z[k, 1] = b2 * xi - a2 * yi
            y[i] = yi
    out = _nd._wrap(y, _F)
    if zi is None:
        return out
    return out, _nd._wrap(z, _F)
