"""ulab.numpy.fft (6.5.3, complex disabled): fft/ifft take and return (real, imag) pairs."""

import numpy as _np

from .._core import ndarray as _nd, FLOAT as _F


def _in(x, name):
    if not isinstance(x, _nd) or len(x.shape) != 1:
        raise TypeError("%s: arguments must be 1-D ndarrays" % name)
    n = x.size
    if n & (n - 1) or n == 0:
        raise ValueError("input array length must be power of 2")
    return x._a.astype(_np.float64)


def fft(re, im=None):
    r = _in(re, "fft")
    z = r + 1j * (_in(im, "fft") if im is not None else 0.0)
    out = _np.fft.fft(z)
    return (_nd._wrap(out.real.astype(_np.float32), _F), _nd._wrap(out.imag.astype(_np.float32), _F))


def ifft(re, im=None):
    r = _in(re, "ifft")
    z = r + 1j * (_in(im, "ifft") if im is not None else 0.0)
    out = _np.fft.ifft(z)
    return (_nd._wrap(out.real.astype(_np.float32), _F), _nd._wrap(out.imag.astype(_np.float32), _F))


def __getattr__(name):
    from .._core import absent
    raise absent("ulab.numpy.fft.%s" % name)
