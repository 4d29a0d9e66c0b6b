"""ulab.numpy.linalg (6.5.3): cholesky, det, eig, inv, norm, qr — ulab's algorithms in float32."""

from .._linalg import cholesky, det, eig, inv, norm, qr  # noqa: F401


def __getattr__(name):
    from .._core import absent
    from .._names import HINTS
    raise absent("ulab.numpy.linalg.%s" % name, HINTS.get(name, ""))


def __dir__():
    return ["cholesky", "det", "eig", "inv", "norm", "qr"]
