"""ulab.utils (6.5.3): buffer converters and spectrogram."""

import numpy as _np

from ._core import ndarray as _nd, FLOAT as _F


def _conv(buffer, count, offset, npdt):
    if not isinstance(buffer, (bytes, bytearray, memoryview)):
        raise TypeError("first argument must be a bytes-like object")
    a = _np.frombuffer(buffer, dtype=npdt, count=count, offset=offset)
    return _nd._wrap(a.astype(_np.float32), _F)


def from_int16_buffer(buffer, count=-1, offset=0, out=None, byteswap=False):
    return _conv(buffer, count, offset, ">i2" if byteswap else "<i2")


def from_uint16_buffer(buffer, count=-1, offset=0, out=None, byteswap=False):
    return _conv(buffer, count, offset, ">u2" if byteswap else "<u2")


def from_int32_buffer(buffer, count=-1, offset=0, out=None, byteswap=False):
    return _conv(buffer, count, offset, ">i4" if byteswap else "<i4")


def from_uint32_buffer(buffer, count=-1, offset=0, out=None, byteswap=False):
    return _conv(buffer, count, offset, ">u4" if byteswap else "<u4")


def spectrogram(re, im=None):
    if not isinstance(re, _nd) or len(re.shape) != 1:
        raise TypeError("spectrogram: argument must be a 1-D ndarray")
    z = re._a.astype(_np.float64) + 1j * (im._a.astype(_np.float64) if im is not None else 0.0)
    return _nd._wrap(_np.abs(_np.fft.fft(z)).astype(_np.float32), _F)


def __getattr__(name):
    from ._core import absent
    raise absent("ulab.utils.%s" % name)
